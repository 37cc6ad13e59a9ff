"""Signal names shared by traces, logs, CSV files and plots.

Inside, every signal is SI (`position` in m, `p1` in Pa gauge). At the edges
(CSV columns, plots) each has a display name that carries its unit:
`position_mm`, `p1_kpa`. `trace.csv` and `pneumri log export` use the same
columns.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Signal:
    name: str
    """SI name, as in `Trace.signals`."""
    unit: str
    """SI unit."""
    column: str
    """display (CSV) column name, with its unit."""
    scale: float
    """display value = SI value * scale."""
    label: str
    """axis label for plots."""


#: how each signal shows at the edges: name -> (display column, display scale, plot label).
#: The names, their order and SI units are the core's (`_core.SIGNALS`, from its signal registry).
DISPLAY: dict[str, tuple[str, float, str]] = {
    "t": ("t_s", 1.0, "time [s]"),
    "setpoint": ("setpoint_mm", 1e3, "setpoint [mm]"),
    "position": ("position_mm", 1e3, "position (encoder) [mm]"),
    "position_true": ("position_true_mm", 1e3, "true position [mm]"),
    "velocity": ("velocity_mm_s", 1e3, "velocity estimate [mm/s]"),
    "velocity_true": ("velocity_true_mm_s", 1e3, "true velocity [mm/s]"),
    "command": ("command_kpa", 1e-3, "pressure command u [kPa]"),
    "valve1_command": ("valve1_command_kpa", 1e-3, "valve 1 command [kPa gauge]"),
    "valve2_command": ("valve2_command_kpa", 1e-3, "valve 2 command [kPa gauge]"),
    "valve1_volts": ("valve1_v", 1.0, "valve 1 voltage [V]"),
    "valve2_volts": ("valve2_v", 1.0, "valve 2 voltage [V]"),
    "p1": ("p1_kpa", 1e-3, "chamber 1 pressure [kPa gauge]"),
    "p2": ("p2_kpa", 1e-3, "chamber 2 pressure [kPa gauge]"),
    "friction": ("friction_n", 1.0, "friction [N]"),
    "force_external": ("force_external_n", 1.0, "external force [N]"),
    "force_measured": ("force_measured_n", 1.0, "measured force [N]"),
    "force_raw": ("force_raw_n", 1.0, "force sensor reading, uncompensated [N]"),
}


def _signals() -> tuple[Signal, ...]:
    from pneumri import _core

    out = []
    for name, unit in _core.SIGNALS:
        # a signal the core has and this table not yet: shown under its SI name
        column, scale, label = DISPLAY.get(name, (name, 1.0, f"{name} [{unit}]"))
        out.append(Signal(name, unit, column, scale, label))
    return tuple(out)


SIGNALS: tuple[Signal, ...] = _signals()

BY_NAME: dict[str, Signal] = {s.name: s for s in SIGNALS}
BY_COLUMN: dict[str, Signal] = {s.column: s for s in SIGNALS}
