"""Fit of a first-order-plus-delay model to a normalised step response.

The model is the normalised step response of (g s + p)/(s + p) · e^{−τ s}, the
form of the paper's eq. (5):

    y(t) = 0                              for t < τ,
    y(t) = 1 − (1 − g) e^{−p (t − τ)}     for t ≥ τ,

with τ the delay (s), p the pole (rad/s) and g the high-frequency gain (the
jump at t = τ).  The response must be normalised (0 before the step, 1 at the
end).  See `fit_foptd` for how the sampled jump is handled and what the
standard uncertainties mean.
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


def _tail_fit(t: np.ndarray, y: np.ndarray, t_ref: float, p_lo: float, p_hi: float) -> tuple[float, float, float]:
    """Best (p, B) of 1 − B e^{−p (t − t_ref)} on the samples given; returns (cost, p, B)."""
    tt = t - t_ref
    one_minus = 1.0 - y

    def profile(log_p: float) -> tuple[float, float]:
        e = np.exp(-np.exp(log_p) * tt)
        b = float(e @ one_minus) / float(e @ e)
        r = one_minus - b * e
        return float(r @ r), b

    res = optimize.minimize_scalar(lambda lp: profile(lp)[0], bounds=(np.log(p_lo), np.log(p_hi)), method="bounded", options={"xatol": 1e-6})
    cost, b = profile(float(res.x))
    return cost, float(np.exp(res.x)), b


def fit_foptd(t_s, response, delay_threshold: float | None = None) -> FoptdFit:
    """Fits the model to a normalised step response sampled at `t_s`.

    With ``delay_threshold`` (e.g. 0.01) the delay is instead the arrival of
    the front: the first time the response reaches that fraction of the step
    (linear interpolation), as the paper takes τ = L/c; pole and gain are then
    fitted by least squares on the samples after it. On a dispersive line the
    least-squares delay sits later than the front (the model has no way to
    show the smeared front), so the two answers differ by design.

    With point samples the jump only tells in which sampling interval
    (t_{j−1}, t_j] the delay lies, and within that interval τ and g trade off
    exactly (the tail depends on (1 − g) e^{p τ} only).  The fit therefore scans
    the interval j, fits the tail 1 − B e^{−p (t − t_j)} on t ≥ t_j by least
    squares (scipy.optimize.least_squares, analytic Jacobian), takes the samples
    before t_j as predicted 0, and keeps the best j.  It reports τ at the
    interval's midpoint with the standard uncertainty Δ/√12 of a uniform position
    in it; p and B carry the Jacobian uncertainties s² (JᵀJ)⁻¹ (s² the residual
    variance over all samples, n − 3 degrees of freedom); g = 1 − B e^{−p (t_j − τ)}
    combines both by linear propagation.
    """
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
    _check_is_step(y)

    if delay_threshold is not None:
        return _check_fit(_fit_with_front_delay(t, y, float(delay_threshold)), y)

    span = float(t[-1] - t[0])
    p_lo, p_hi = 1e-3 / span, 1e3 / float(np.min(np.diff(t)))
    pre_cost = np.concatenate([[0.0], np.cumsum(y * y)])  # Σ y² of the samples before j
    best = None
    for j in range(1, t.size - 3):
        cost, p, b = _tail_fit(t[j:], y[j:], t[j], p_lo, p_hi)
        total = cost + pre_cost[j]
        if best is None or total < best[0]:
            best = (total, j, p, b)
    assert best is not None
    _, j, p0, b0 = best

    tt = t[j:] - t[j]
    yt = y[j:]

    def residual(x):
        return 1.0 - x[1] * np.exp(-x[0] * tt) - yt

    def jacobian(x):
        e = np.exp(-x[0] * tt)
        return np.column_stack([x[1] * tt * e, -e])

    sol = optimize.least_squares(residual, np.array([p0, b0]), jac=jacobian, method="lm")
    p, b = (float(v) for v in sol.x)
    r_all = np.concatenate([y[:j], residual(sol.x)])
    dof = max(t.size - 3, 1)
    s2 = float(r_all @ r_all) / dof
    jac = jacobian(sol.x)
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.inf)

    width = float(t[j] - t[j - 1])
    tau = float(t[j] - 0.5 * width)
    tau_std = width / np.sqrt(12.0)
    h = t[j] - tau
    eh = np.exp(-p * h)
    g = 1.0 - b * eh
    dg = np.array([b * h * eh, -eh])  # ∂g/∂p, ∂g/∂B
    g_var = float(dg @ cov @ dg) + (b * p * eh * tau_std) ** 2
    return _check_fit(FoptdFit(
        delay_s=tau,
        pole_rad_s=p,
        hf_gain=float(g),
        delay_std_s=float(tau_std),
        pole_std_rad_s=float(np.sqrt(abs(cov[0, 0]))),
        hf_gain_std=float(np.sqrt(abs(g_var))),
        rms_residual=float(np.sqrt(np.mean(r_all * r_all))),
    ), y)


#: a normalised step response starts at 0 and ends at 1; a measured one within
#: this much of the step (noise, a slightly early sample, a small drift)
STEP_LEVEL_TOLERANCE = 0.2
#: the fitted model must explain at least this fraction of the data's variance
#: about its mean: a ringing distributed line still gets ~0.6 (its reflections
#: are what eq. (5) leaves out), noise around a level gets ~0
MIN_EXPLAINED_VARIANCE = 0.25


def _check_is_step(y: np.ndarray) -> None:
    """Refuses data that is not a normalised step response: no step, the wrong
    sign, or not starting at 0 / ending at 1 -- the reason in the message."""
    tail = y[-max(3, y.size // 10):]
    start, end = float(y[0]), float(np.median(tail))
    allowed = "a step response normalised to the step: 0 before it, 1 at the end"
    if abs(end - start) < STEP_LEVEL_TOLERANCE:
        raise InputError(f"response: got no step (it starts at {start:.3g} and ends at {end:.3g}); allowed: {allowed}")
    if end < start:
        raise InputError(f"response: got a falling response ({start:.3g} -> {end:.3g}), a step of the wrong sign; allowed: {allowed} "
                         "(divide a negative step's response by the step)")
    if abs(start) > STEP_LEVEL_TOLERANCE or abs(end - 1.0) > STEP_LEVEL_TOLERANCE:
        raise InputError(f"response: got a response from {start:.3g} to {end:.3g}; allowed: {allowed} "
                         f"(within {STEP_LEVEL_TOLERANCE:g}; subtract the initial value and divide by the step)")


def _check_fit(fit: FoptdFit, y: np.ndarray) -> FoptdFit:
    if not (np.isfinite(fit.pole_rad_s) and fit.pole_rad_s > 0.0):
        raise InputError(f"response: the fitted pole is {fit.pole_rad_s:.3g} rad/s, not a stable first-order rise; allowed: {_STEP}")
    total = float(np.mean((y - y.mean()) ** 2))
    explained = 1.0 - fit.rms_residual**2 / total if total > 0 else 0.0
    if not explained >= MIN_EXPLAINED_VARIANCE:
        raise InputError(f"response: the model (g s + p)/(s + p) e^(-tau s) explains {explained:.2f} of the data's variance "
                         f"(allowed: >= {MIN_EXPLAINED_VARIANCE:g}); the data is not a first-order-plus-delay step response (noise?)")
    return fit


_STEP = "a step response normalised to the step: 0 before it, 1 at the end"


def _fit_with_front_delay(t: np.ndarray, y: np.ndarray, level: float) -> FoptdFit:
    if not (np.isfinite(level) and 0.0 < level < 0.5):
        raise InputError(f"delay_threshold: got {level}; allowed: a fraction of the step in (0, 0.5)")
    above = np.nonzero(y >= level)[0]
    if above.size == 0 or above[0] == 0:
        raise InputError(f"response: never crosses {level} of the step after t = {t[0]} s; allowed: a normalised step response starting at 0")
    i = int(above[0])
    tau = float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))
    tau_std = float(t[i] - t[i - 1]) / np.sqrt(12.0)
    tt = t[i:] - tau
    yt = y[i:]

    def residual(x):
        return 1.0 - (1.0 - x[1]) * np.exp(-x[0] * tt) - yt

    def jacobian(x):
        e = np.exp(-x[0] * tt)
        return np.column_stack([(1.0 - x[1]) * tt * e, e])

    span = float(t[-1] - t[0])
    sol = optimize.least_squares(residual, np.array([10.0 / span, 0.0]), jac=jacobian,
                                 bounds=([1e-3 / span, -10.0], [1e3 / float(np.min(np.diff(t))), 10.0]))
    p, g = (float(v) for v in sol.x)
    r_all = np.concatenate([y[:i], residual(sol.x)])
    s2 = float(r_all @ r_all) / max(t.size - 3, 1)
    jac = jacobian(sol.x)
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.inf)
    return FoptdFit(delay_s=tau, pole_rad_s=p, hf_gain=g, delay_std_s=tau_std,
                    pole_std_rad_s=float(np.sqrt(abs(cov[0, 0]))), hf_gain_std=float(np.sqrt(abs(cov[1, 1]))),
                    rms_residual=float(np.sqrt(np.mean(r_all * r_all))))
