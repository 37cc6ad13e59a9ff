"""What every identification fit returns: estimates with standard errors, and
the measured and modelled signals for the Fig. 2-style figure."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from pneumri.errors import InputError


@dataclass(frozen=True)
class Estimate:
    """One identified value."""

    key: str
    """rig-file key (``valve.pole_rad_s``) or a descriptive name (``line.delay_s``)"""
    value: float
    """SI value"""
    std: float
    """standard error, same unit"""
    unit: str
    note: str = ""
    """how it was found (shown in fit.toml and report.md)"""


@dataclass
class Fit:
    """A fitted component: its estimates and what the figure shows."""

    component: str
    estimates: list[Estimate]
    t_s: np.ndarray
    """time of the plotted samples [s]"""
    measured: np.ndarray
    model: np.ndarray
    signal_label: str
    """axis label of `measured` / `model` (display units)"""
    display_scale: float = 1.0
    """display value = SI value * display_scale, for the figure"""
    notes: list[str] = field(default_factory=list)
    rig_fragment: dict[str, object] = field(default_factory=dict)
    """extra rig keys that are not single estimates (e.g. the friction map arrays)"""

    def __getitem__(self, key: str) -> Estimate:
        for e in self.estimates:
            if e.key == key:
                return e
        raise KeyError(key)

    @property
    def rms_residual(self) -> float:
        r = self.measured - self.model
        r = r[np.isfinite(r)]
        return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


def covariance(jac: np.ndarray, residual: np.ndarray, names: list[str], what: str) -> np.ndarray:
    """s² (JᵀJ)⁻¹ of a least-squares fit, s² = |r|² / (n − k).

    Refuses (InputError) a singular or nearly singular design, naming the
    parameter that the data cannot separate from the others.
    """
    n, k = jac.shape
    if n <= k:
        raise InputError(f"{what}: got {n} samples for {k} parameters ({', '.join(names)}); allowed: more samples than parameters")
    s2 = float(residual @ residual) / (n - k)
    # scale the columns so that the condition number measures the design, not the units
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0.0) or not np.all(np.isfinite(jac)):
        bad = names[int(np.argmin(norms))] if np.all(np.isfinite(norms)) else names[0]
        raise InputError(f"{what}: singular design: the data do not depend on {bad}; allowed: data that excite every parameter")
    js = jac / norms
    u, sv, vt = np.linalg.svd(js, full_matrices=False)
    if sv[-1] < 1e-8 * sv[0]:
        bad = names[int(np.argmax(np.abs(vt[-1])))]
        raise InputError(f"{what}: singular design: {bad} cannot be separated from the other parameters by these data; allowed: data that excite every parameter")
    inv = (vt.T / sv**2) @ vt
    return s2 * correlation_inflation(residual) * inv / np.outer(norms, norms)


def correlation_inflation(residual: np.ndarray) -> float:
    """(1 + ρ)/(1 − ρ), ρ the lag-one autocorrelation of the residuals (≥ 0).

    s² (JᵀJ)⁻¹ assumes independent residuals.  Residuals that drift together
    (a model error, a slow disturbance) carry fewer independent samples than
    their count; for AR(1) residuals the variance of a mean grows by this
    factor, which is applied to the whole covariance (1 for white noise)."""
    r = residual - np.mean(residual)
    den = float(r @ r)
    if den <= 0.0 or r.size < 3:
        return 1.0
    rho = min(max(float(r[1:] @ r[:-1]) / den, 0.0), 0.999)
    return (1.0 + rho) / (1.0 - rho)


def least_squares(residual, x0, names: list[str], what: str, bounds=(-np.inf, np.inf), return_jac: bool = False):
    """scipy least squares with the standard errors of `covariance`: (x, cov, r[, J])."""
    sol = optimize.least_squares(residual, np.asarray(x0, dtype=float), bounds=bounds, x_scale="jac", method="trf")
    r = residual(sol.x)
    jac = np.asarray(sol.jac)
    cov = covariance(jac, r, names, what)
    return (sol.x, cov, r, jac) if return_jac else (sol.x, cov, r)
