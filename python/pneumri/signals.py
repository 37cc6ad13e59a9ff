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


SIGNALS: tuple[Signal, ...] = (
    Signal("t", "s", "t_s", 1.0, "time [s]"),
    Signal("setpoint", "m", "setpoint_mm", 1e3, "setpoint [mm]"),
    Signal("position", "m", "position_mm", 1e3, "position (encoder) [mm]"),
    Signal("position_true", "m", "position_true_mm", 1e3, "true position [mm]"),
    Signal("velocity", "m/s", "velocity_mm_s", 1e3, "velocity estimate [mm/s]"),
    Signal("velocity_true", "m/s", "velocity_true_mm_s", 1e3, "true velocity [mm/s]"),
    Signal("command", "Pa", "command_kpa", 1e-3, "pressure command u [kPa]"),
    Signal("valve1_command", "Pa", "valve1_command_kpa", 1e-3, "valve 1 command [kPa gauge]"),
    Signal("valve2_command", "Pa", "valve2_command_kpa", 1e-3, "valve 2 command [kPa gauge]"),
    Signal("valve1_volts", "V", "valve1_v", 1.0, "valve 1 voltage [V]"),
    Signal("valve2_volts", "V", "valve2_v", 1.0, "valve 2 voltage [V]"),
    Signal("p1", "Pa", "p1_kpa", 1e-3, "chamber 1 pressure [kPa gauge]"),
    Signal("p2", "Pa", "p2_kpa", 1e-3, "chamber 2 pressure [kPa gauge]"),
    Signal("friction", "N", "friction_n", 1.0, "friction [N]"),
    Signal("force_external", "N", "force_external_n", 1.0, "external force [N]"),
    Signal("force_measured", "N", "force_measured_n", 1.0, "measured force [N]"),
    Signal("force_raw", "N", "force_raw_n", 1.0, "force sensor reading, uncompensated [N]"),
)

BY_NAME: dict[str, Signal] = {s.name: s for s in SIGNALS}
BY_COLUMN: dict[str, Signal] = {s.column: s for s in SIGNALS}
