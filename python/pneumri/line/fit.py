"""Fit of a first-order-plus-delay model to a normalised step response.

The model is the normalised step response of (g s + p)/(s + p) · e^{−τ s}, the
form of the paper's eq. (5):

    y(t) = 0                              for t < τ,
    y(t) = 1 − (1 − g) e^{−p (t − τ)}     for t ≥ τ,

with τ the delay (s), p the pole (rad/s) and g the high-frequency gain (the
jump at t = τ).  The response must be normalised (0 before the step, 1 at the
end).  The fit is a least-squares one (scipy.optimize.least_squares) started
from a scan over τ; the standard uncertainties are the square roots of the
diagonal of s² (JᵀJ)⁻¹, J the Jacobian at the optimum and s² the residual
variance with n − 3 degrees of freedom.  The jump at τ is not differentiable in
τ, so J carries τ's information only through the exponential tail: the stated
uncertainty of τ is reliable when the samples are dense compared with 1/p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from pneumri.errors import InputError

__all__ = ["FoptdFit", "foptd_step", "fit_foptd"]


@dataclass(frozen=True)
class FoptdFit:
    """A fitted (g s + p)/(s + p) e^{−τ s} with standard uncertainties."""

    delay_s: float
    pole_rad_s: float
    hf_gain: float
    delay_std_s: float
    pole_std_rad_s: float
    hf_gain_std: float
    rms_residual: float


def foptd_step(t_s, delay_s: float, pole_rad_s: float, hf_gain: float) -> np.ndarray:
    """The model's normalised step response at the times `t_s`."""
    t = np.asarray(t_s, dtype=float)
    tt = t - delay_s
    return np.where(tt >= 0.0, 1.0 - (1.0 - hf_gain) * np.exp(-pole_rad_s * np.maximum(tt, 0.0)), 0.0)


def _jacobian(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    tau, p, g = x
    tt = t - tau
    on = tt >= 0.0
    e = np.where(on, np.exp(-p * np.maximum(tt, 0.0)), 0.0)
    j = np.empty((t.size, 3))
    j[:, 0] = -(1.0 - g) * p * e
    j[:, 1] = (1.0 - g) * np.where(on, tt, 0.0) * e
    j[:, 2] = e
    return j


def fit_foptd(t_s, response) -> FoptdFit:
    """Fits the model to a normalised step response sampled at `t_s`."""
    t = np.asarray(t_s, dtype=float).ravel()
    y = np.asarray(response, dtype=float).ravel()
    if t.size != y.size:
        raise InputError(f"response: got {y.size} samples for {t.size} times; allowed: one sample per time")
    if t.size < 6:
        raise InputError(f"t_s: got {t.size} samples; allowed: at least 6")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise InputError("t_s/response: got a non-finite value; allowed: finite numbers")
    if np.any(np.diff(t) <= 0):
        raise InputError("t_s: got times that do not increase; allowed: strictly increasing times")

    span = t[-1] - t[0]

    def residual(x):
        return foptd_step(t, *x) - y

    # scan the delay; for each τ the best (p, g) follows from a short 2-parameter fit
    best = None
    for tau in np.linspace(t[0], t[0] + 0.8 * span, 81):
        after = t >= tau
        if after.sum() < 3:
            continue
        tail = 1.0 - y[after]
        g0 = float(np.clip(y[after][0], 0.0, 0.99))
        # initial pole from the area under the tail: ∫(1 − y) = (1 − g)/p
        area = float(np.trapezoid(np.clip(tail, 0.0, None), t[after])) if hasattr(np, "trapezoid") else float(np.trapz(np.clip(tail, 0.0, None), t[after]))
        p0 = (1.0 - g0) / area if area > 0 else 10.0 / span
        x0 = np.array([tau, max(p0, 1e-3 / span), g0])
        cost = 0.5 * float(np.sum(residual(x0) ** 2))
        if best is None or cost < best[0]:
            best = (cost, x0)
    assert best is not None

    lower = np.array([t[0] - span, 1e-9, -10.0])
    upper = np.array([t[-1], np.inf, 0.9999])
    x_start = np.clip(best[1], lower + 1e-12, upper - 1e-12)
    sol = optimize.least_squares(residual, x_start, jac=lambda x: _jacobian(t, x), bounds=(lower, upper), method="trf", x_scale="jac")
    # polish: a few more starts around the optimum's delay (the cost jumps at samples)
    for dtau in (-2, -1, 1, 2):
        i = np.searchsorted(t, sol.x[0])
        j = int(np.clip(i + dtau, 0, t.size - 1))
        x1 = np.clip(np.array([t[j], sol.x[1], sol.x[2]]), lower + 1e-12, upper - 1e-12)
        other = optimize.least_squares(residual, x1, jac=lambda x: _jacobian(t, x), bounds=(lower, upper), method="trf", x_scale="jac")
        if other.cost < sol.cost:
            sol = other

    tau, p, g = (float(v) for v in sol.x)
    r = residual(sol.x)
    dof = max(t.size - 3, 1)
    s2 = float(np.sum(r * r)) / dof
    jac = _jacobian(t, sol.x)
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        std = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        std = np.full(3, np.inf)
    return FoptdFit(
        delay_s=tau,
        pole_rad_s=p,
        hf_gain=g,
        delay_std_s=float(std[0]),
        pole_std_rad_s=float(std[1]),
        hf_gain_std=float(std[2]),
        rms_residual=float(np.sqrt(np.mean(r * r))),
    )
