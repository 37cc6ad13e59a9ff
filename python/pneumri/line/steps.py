"""Step responses of a rig's valve and line models (Fig. 2 of the paper): the
valve of eq. (1), the line of eq. (5) or both in series from the core, and the
valve into the distributed (finite-volume) line."""

from __future__ import annotations

import numpy as np

from pneumri.errors import FieldError
from pneumri.line.linear import Gas

#: the valve/line combinations of `valve_line_step`, with the paper's equations
COMPONENTS = {"valve": "eq. 1", "line": "eq. 5", "valve+line": "eqs. 1 + 5"}


def gas_of(rig) -> Gas:
    """The rig's air properties, for the linear line theory."""
    return Gas(gas_constant_j_kg_k=rig["air.gas_constant_j_kg_k"], heat_capacity_ratio=rig["air.gamma"],
               viscosity_pa_s=rig["air.viscosity_pa_s"], temperature_k=rig["air.temperature_k"],
               prandtl_number=rig["air.prandtl_number"])


def nominal_abs_pa(rig) -> float:
    """The rig's nominal chamber pressure Pn as an absolute pressure [Pa]."""
    return rig["supply.nominal_pa"] + (rig["supply.atmospheric_pa"] if rig["supply.pressure_reference"] == "gauge" else 0.0)


def valve_line_step(rig, component: str, duration_s: float, dt_s: float):
    """The normalized unit-step response of the rig's `component` (valve, line or
    valve+line, see `COMPONENTS`) with the paper's models: (t [s], response)."""
    from pneumri import _core

    if component not in COMPONENTS:
        raise FieldError("component", component, "one of " + ", ".join(COMPONENTS))
    t, y = _core.step_response(rig._rig, component, duration_s, dt_s)
    return np.asarray(t), np.asarray(y)


def distributed_valve_line_step(rig, duration_s: float, dt_s: float):
    """The rig's valve (eq. 1) and distributed line into the cap-side chamber at
    mid-stroke, at the nominal pressure: (t, normalized response)."""
    from pneumri import _core

    volume = rig["cylinder.cap_dead_volume_m3"] + rig["cylinder.cap_area_m2"] * 0.5 * rig["cylinder.stroke_m"]
    t, y = _core.line_step_response(rig._rig, rig["line.length_m"], rig["line.inner_diameter_m"], nominal_abs_pa(rig), volume,
                                     1e3, duration_s, sample_dt_s=dt_s, with_valve=True)
    return np.asarray(t), np.asarray(y)
