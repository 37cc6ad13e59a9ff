"""The real-time runner: `run` a controller on a rig backend (mock, virtual
rig, Comedi DAQ) under the safety supervisor, and read its MCAP logs
(`read_log`, `summary`). See docs/rt.md."""

from pneumri.rt.log import read_log, summary
from pneumri.rt.runner import run, run_report, start_virtual_rig, stop_virtual_rig

__all__ = ["read_log", "run", "run_report", "start_virtual_rig", "stop_virtual_rig", "summary"]
