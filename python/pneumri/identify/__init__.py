"""Identification of a rig from measured records: the paper's valve (eq. 1) and
line (eq. 5) models, friction (eq. 9 with its position map) and the moving
mass, each value with a standard error (docs/identify.md).

The fits take arrays in SI units, whether they came from a CSV file or an MCAP
log (`pneumri.read_log`); `pneumri identify fit` is the command line."""

from pneumri.identify.friction import Breakaway, MotionRun, breakaway, classify, fit_friction
from pneumri.identify.pressure import cascade_response, fit_line, fit_valve, fit_valve_line
from pneumri.identify.result import Estimate, Fit

__all__ = [
    "Breakaway",
    "Estimate",
    "Fit",
    "MotionRun",
    "breakaway",
    "cascade_response",
    "classify",
    "fit_friction",
    "fit_line",
    "fit_valve",
    "fit_valve_line",
]
