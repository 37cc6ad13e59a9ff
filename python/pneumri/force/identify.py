"""Identification of Prandtl–Ishlinskii models from input/output data.

Thresholds are fixed on a uniform grid over the input range; the weights (and
an output offset) follow from a linear least-squares problem, since the model
is linear in them.  The bounds keep the model invertible: with the partial
sums ``W_i = w_0 + ... + w_i`` as unknowns, ``y = c + sum_i W_i (z_i - z_{i+1})``
and invertibility is simply ``W_i >= eps > 0`` (or, with ``nonnegative=True``,
the stricter ``w_0 >= eps, w_i >= 0``).  The number of operators is chosen by
the error on a held-out final part of the record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from pneumri.force import _reference as ref
from pneumri.force.model import PrandtlIshlinskii, _core, input_error

#: operator counts tried by ``operators="auto"`` (those leaving too few samples are skipped)
AUTO_CANDIDATES = (1, 2, 3, 4, 6, 8, 10, 12, 16, 20, 25, 32, 40, 50)

#: ``auto`` picks the fewest operators whose held-out RMSE is within this factor of the best
AUTO_TOLERANCE = 1.02

#: smallest number of samples per fitted parameter in the fitting part
MIN_SAMPLES_PER_PARAMETER = 5


def threshold_grid(x: np.ndarray, n: int) -> np.ndarray:
    """``n`` thresholds ``r_i = i * (max(x) - min(x)) / (2 n)``, ``i = 0 .. n-1``.

    Half the input range is the largest travel a play operator can take up
    before it moves, so the grid spans all operators that can show hysteresis.
    """
    span = float(np.max(x) - np.min(x))
    return np.arange(n) * (span / (2.0 * n))


def play_outputs(x: np.ndarray, thresholds: np.ndarray, initial_state: np.ndarray) -> np.ndarray:
    """The operator outputs (regressors), from the core if built."""
    core = _core()
    if core is not None:
        return np.asarray(core.play_outputs(np.ascontiguousarray(x, float), list(map(float, thresholds)),
                                            list(map(float, initial_state))))
    return ref.play_outputs(x, thresholds, initial_state)


@dataclass
class Candidate:
    """Errors of one operator count tried."""

    operators: int
    fit_rmse: float
    holdout_rmse: float

    def to_dict(self) -> dict:
        return {"operators": self.operators, "fit_rmse": self.fit_rmse, "holdout_rmse": self.holdout_rmse}


@dataclass
class FitResult:
    """A fitted model and its errors.

    Attributes
    ----------
    model : PrandtlIshlinskii
        Fitted on the first ``n_fit`` samples, initial state ``"first"`` (at
        rest at the first input sample).
    operators : int
        Number of play operators.
    fit_rmse, holdout_rmse : float
        Root-mean-square output error on the fitting part and on the held-out
        part (NaN if there is none); same unit as the output.
    fit_max_error, holdout_max_error : float
        Largest absolute errors.
    n_fit, n_holdout : int
        Samples in each part.
    candidates : list of Candidate
        Every operator count tried (one entry unless ``operators="auto"``).
    """

    model: PrandtlIshlinskii
    operators: int
    fit_rmse: float
    holdout_rmse: float
    fit_max_error: float
    holdout_max_error: float
    n_fit: int
    n_holdout: int
    nonnegative: bool
    candidates: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain data (the model as `PrandtlIshlinskii.to_dict`)."""
        return {
            "model": self.model.to_dict(),
            "operators": self.operators,
            "fit_rmse": self.fit_rmse,
            "holdout_rmse": self.holdout_rmse,
            "fit_max_error": self.fit_max_error,
            "holdout_max_error": self.holdout_max_error,
            "n_fit": self.n_fit,
            "n_holdout": self.n_holdout,
            "nonnegative": self.nonnegative,
            "candidates": [c.to_dict() for c in self.candidates],
        }


def _check_data(x: Any, y: Any, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    arrays = []
    for values, name in zip((x, y), names):
        a = np.asarray(values, dtype=float).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise input_error(f"{name}[{bad[0]}]", a[bad[0]], "a finite number")
        arrays.append(a)
    x, y = arrays
    if x.size != y.size:
        raise input_error(names[1], f"{y.size} samples", f"as many samples as {names[0]} ({x.size})")
    return x, y


def _solve(z: np.ndarray, y: np.ndarray, nonnegative: bool) -> tuple[np.ndarray, float]:
    """Weights and offset minimising ``|y - c - z w|`` with the invertibility bounds."""
    from scipy.optimize import lsq_linear

    m = z.shape[1]
    scale = float(np.std(y)) / max(float(np.std(z[:, 0])), 1e-300)
    eps = 1e-9 * max(scale, 1e-12)
    if nonnegative:
        a = z
        lb = np.r_[eps, np.zeros(m - 1)]
    else:
        # unknowns W_i (partial sums): y = sum_i W_i (z_i - z_{i+1}), z_m = 0
        a = z - np.c_[z[:, 1:], np.zeros(len(z))]
        lb = np.full(m, eps)
    # centre the columns so the offset is well separated from the weights
    a_mean = a.mean(axis=0)
    y_mean = float(y.mean())
    col = np.linalg.norm(a - a_mean, axis=0)
    col[col == 0] = 1.0
    sol = lsq_linear((a - a_mean) / col, y - y_mean, bounds=(lb * col, np.inf), method="bvls")
    p = sol.x / col
    w = p if nonnegative else np.diff(np.r_[0.0, p])
    offset = y_mean - float(a_mean @ p)
    return w, offset


def _errors(e: np.ndarray) -> tuple[float, float]:
    if e.size == 0:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e)))


def fit_pi(x: Any, y: Any, operators: int | str = "auto", *, thresholds: Sequence[float] | None = None,
           holdout: float = 0.3, nonnegative: bool = False,
           names: tuple[str, str] = ("input", "output")) -> FitResult:
    """Fits ``y = PI[x]`` (weights and offset) by constrained least squares.

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Input and measured output, in time order.  The model starts at rest
        at ``x[0]``.
    operators : int or "auto", optional
        Number of play operators on the grid `threshold_grid`; ``"auto"``
        tries `AUTO_CANDIDATES` and keeps the fewest operators whose held-out
        RMSE is within `AUTO_TOLERANCE` of the best.
    thresholds : sequence of float, optional
        Explicit thresholds (``0 = r_0 < r_1 < ...``) instead of the grid.
    holdout : float, optional
        Fraction of samples at the end held out for validation, in ``[0, 0.9]``;
        ``"auto"`` requires it to be > 0.
    nonnegative : bool, optional
        Constrain every weight to ``>= 0`` instead of only the partial sums.
    names : (str, str), optional
        Names of `x` and `y` in error messages (e.g. the CSV columns).

    Returns
    -------
    FitResult

    Raises
    ------
    pneumri.errors.InputError
        For non-finite or mismatched data, a constant input, too few samples,
        or invalid `operators` / `holdout` / `thresholds`.
    """
    x, y = _check_data(x, y, names)
    if not (isinstance(holdout, (int, float)) and 0.0 <= holdout <= 0.9):
        raise input_error("holdout", holdout, "a fraction in [0, 0.9]")
    n_fit = int(round(x.size * (1.0 - holdout)))
    n_hold = x.size - n_fit
    if n_fit < 2 or np.ptp(x[:n_fit]) == 0:
        raise input_error(names[0], f"{n_fit} fitting samples spanning {np.ptp(x[:n_fit]) if n_fit else 0}",
                          "at least 2 samples of a varying input")

    def n_params(m: int) -> int:
        return m + 1

    if thresholds is not None:
        grids = [np.asarray(thresholds, dtype=float)]
        PrandtlIshlinskii(grids[0], np.r_[1.0, np.zeros(grids[0].size - 1)])  # validates thresholds
    elif operators == "auto":
        if n_hold == 0:
            raise input_error("holdout", holdout, 'a fraction > 0 with operators="auto"')
        counts = [m for m in AUTO_CANDIDATES if n_params(m) * MIN_SAMPLES_PER_PARAMETER <= n_fit]
        if not counts:
            raise input_error(names[0], f"{n_fit} fitting samples",
                              f"at least {n_params(1) * MIN_SAMPLES_PER_PARAMETER}")
        grids = [threshold_grid(x[:n_fit], m) for m in counts]
    else:
        if isinstance(operators, bool) or not isinstance(operators, (int, np.integer)) or operators < 1:
            raise input_error("operators", operators, 'an integer >= 1 or "auto"')
        if n_params(int(operators)) * MIN_SAMPLES_PER_PARAMETER > n_fit:
            raise input_error("operators", operators,
                              f"at most {n_fit // MIN_SAMPLES_PER_PARAMETER - 1} for {n_fit} fitting samples")
        grids = [threshold_grid(x[:n_fit], int(operators))]

    results = []
    for r in grids:
        z = play_outputs(x, r, np.full(r.size, x[0]))
        w, c = _solve(z[:n_fit], y[:n_fit], nonnegative)
        pred = c + z @ w
        fit_rmse, fit_max = _errors(y[:n_fit] - pred[:n_fit])
        hold_rmse, hold_max = _errors(y[n_fit:] - pred[n_fit:])
        results.append((r, w, c, fit_rmse, fit_max, hold_rmse, hold_max))

    if len(results) > 1:
        best = min(res[5] for res in results)
        chosen = next(res for res in results if res[5] <= AUTO_TOLERANCE * best)
    else:
        chosen = results[0]
    r, w, c, fit_rmse, fit_max, hold_rmse, hold_max = chosen
    model = PrandtlIshlinskii(r, w, "first", c)
    return FitResult(
        model=model, operators=int(r.size), fit_rmse=fit_rmse, holdout_rmse=hold_rmse,
        fit_max_error=fit_max, holdout_max_error=hold_max, n_fit=n_fit, n_holdout=n_hold,
        nonnegative=nonnegative,
        candidates=[Candidate(int(res[0].size), res[3], res[5]) for res in results],
    )
