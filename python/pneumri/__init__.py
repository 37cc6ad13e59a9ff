"""pneumri: MRI-compatible pneumatic robots with long transmission lines.

The top-level functions are imported lazily so that sub-packages that do not
need the compiled core (for example `pneumri.mri`) import quickly.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "load_rig",
    "load_controller",
    "load_profile",
    "simulate",
    "simulate_batch",
    "Rig",
    "Trace",
    "read_log",
    "InputError",
]

_LAZY = {
    "load_rig": "pneumri.rig",
    "Rig": "pneumri.rig",
    "load_controller": "pneumri.controllers",
    "load_profile": "pneumri.profiles",
    "simulate": "pneumri.simulation",
    "simulate_batch": "pneumri.simulation",
    "Trace": "pneumri.trace",
    "read_log": "pneumri.rt.log",
    "InputError": "pneumri.errors",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'pneumri' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(__all__)
