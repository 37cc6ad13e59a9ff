"""The real-time runner: `run` a controller on a rig backend (mock, virtual
rig, Comedi DAQ) under the safety supervisor, and read its MCAP logs
(`read_log`, `summary`). See docs/rt.md."""

from pneumri.rt.log import read_log, summary

__all__ = ["read_log", "summary"]
