"""Force sensing: Prandtl–Ishlinskii hysteresis models, their identification,
and the calibration of the 3-axis fiber-optic force sensor.

See `docs/force.md`.  Heavy modules (scipy, pandas) load only when used.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "PrandtlIshlinskii",
    "ModifiedPrandtlIshlinskii",
    "backend",
    "fit_pi",
    "FitResult",
    "threshold_grid",
    "SensorModel",
    "calibrate",
    "calibrate_csv",
    "load_sensor",
    "save_sensor",
]

_LAZY = {
    "PrandtlIshlinskii": "pneumri.force.model",
    "ModifiedPrandtlIshlinskii": "pneumri.force.model",
    "backend": "pneumri.force.model",
    "fit_pi": "pneumri.force.identify",
    "FitResult": "pneumri.force.identify",
    "threshold_grid": "pneumri.force.identify",
    "SensorModel": "pneumri.force.sensor",
    "calibrate": "pneumri.force.sensor",
    "calibrate_csv": "pneumri.force.sensor",
    "load_sensor": "pneumri.force.sensor",
    "save_sensor": "pneumri.force.sensor",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'pneumri.force' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(__all__)
