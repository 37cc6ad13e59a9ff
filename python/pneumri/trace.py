"""Results of a run: a `Trace` of named signals and its `Metrics`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneumri.signals import BY_NAME, SIGNALS


def _mm(x: float | None) -> float | None:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return None
    return x * 1e3


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step of a profile (SI units); see `pneumri-core` metrics.rs."""

    t_start_s: float
    from_m: float
    to_m: float
    final_error_m: float
    overshoot_m: float
    p2p_oscillation_m: float
    settling_time_s: float | None
    settling_time_fine_s: float | None
    settled: bool

    def to_dict(self) -> dict[str, Any]:
        """The JSON form, lengths in mm (NaN becomes null)."""
        return {
            "t_start_s": self.t_start_s,
            "from_mm": _mm(self.from_m),
            "to_mm": _mm(self.to_m),
            "final_error_mm": _mm(self.final_error_m),
            "overshoot_mm": _mm(self.overshoot_m),
            "p2p_oscillation_mm": _mm(self.p2p_oscillation_m),
            "settling_time_s": self.settling_time_s,
            "settling_time_0p1mm_s": self.settling_time_fine_s,
            "settled": self.settled,
        }


@dataclass(frozen=True)
class Metrics:
    """Metrics of a run: per step and over the run (SI units)."""

    steps: list[StepMetrics]
    max_final_error_m: float
    max_p2p_oscillation_m: float
    all_settled: bool
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_core(cls, d: dict[str, Any], **extra: Any) -> "Metrics":
        return cls(
            steps=[StepMetrics(**s) for s in d["steps"]],
            max_final_error_m=d["max_final_error_m"],
            max_p2p_oscillation_m=d["max_p2p_oscillation_m"],
            all_settled=d["all_settled"],
            extra=dict(extra),
        )

    def to_dict(self) -> dict[str, Any]:
        """The `metrics.json` form: lengths in mm, the run's identity first."""
        out: dict[str, Any] = dict(self.extra)
        out["max_final_error_mm"] = _mm(self.max_final_error_m)
        out["max_p2p_oscillation_mm"] = _mm(self.max_p2p_oscillation_m)
        out["all_settled"] = self.all_settled
        out["steps"] = [s.to_dict() for s in self.steps]
        return out

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame([s.to_dict() for s in self.steps])


class Trace:
    """Named signals of a run, sampled at the control rate, SI units.

    ``trace["position"]`` is a numpy array (m); ``trace.units["position"]`` its
    unit. `to_pandas` gives the display columns of ``trace.csv``
    (``position_mm`` ...), `plot` a Fig. 6-style figure.
    """

    def __init__(self, signals: dict[str, np.ndarray], metrics: Metrics, *, controller: str, rig: str, profile: Any, simulated_time_s: float, wall_time_s: float):
        self.signals = {k: np.asarray(v) for k, v in signals.items()}
        self.units = {k: BY_NAME[k].unit for k in self.signals if k in BY_NAME}
        self._metrics = metrics
        self.controller = controller
        self.rig = rig
        self.profile = profile
        self.simulated_time_s = simulated_time_s
        self.wall_time_s = wall_time_s

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __len__(self) -> int:
        return len(self.signals.get("t", ()))

    def metrics(self) -> Metrics:
        return self._metrics

    def to_pandas(self):
        """One row per control tick; columns as in ``trace.csv`` (display units)."""
        import pandas as pd

        cols = {s.column: self.signals[s.name] * s.scale for s in SIGNALS if s.name in self.signals}
        return pd.DataFrame(cols)

    def to_csv(self, path) -> None:
        self.to_pandas().to_csv(path, index=False, float_format="%.9g")

    def plot(self, path=None, *, title: str | None = None, ax=None):
        """Position and setpoint against time, with a zoomed inset of the 1 mm step."""
        from pneumri.plots import plot_tracking

        return plot_tracking([self], path=path, title=title, ax=ax)

    def __repr__(self) -> str:
        return f"Trace(controller={self.controller!r}, rig={self.rig!r}, samples={len(self)}, simulated_time_s={self.simulated_time_s})"
