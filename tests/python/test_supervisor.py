"""The supervisor on the real virtual rig (real time): a frozen encoder and a
stuck valve trip with their named cause within 0.5 s, safe state first, for
every built-in controller; an operator stop from the first tick; a
self-started rig that dies with its parent; one controller per rig.

Each run is a short step (0 -> 10 mm at 0.5 s). The comm timeout is raised to
0.1 s (a stalled VM deschedules the rig process for 50-100 ms) and enters the
detection windows (docs/rt.md), which stay under 0.2 s with it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

import pneumri
from pneumri.rt.cli import run, start_virtual_rig, stop_virtual_rig

CONTROLLERS = ["smc1", "smc2", "smc3", "pid"]
SETTINGS = ["hardware.safety.safe_hold_s=0.1", "hardware.safety.comm_timeout_s=0.1",
            "hardware.safety.max_consecutive_overruns=100000"]
STEP_S = 0.5
# the machine got in the way, not the fault under test: retry once
MACHINE = ("comm_timeout", "overruns")


def _step_profile(tmp_path, end_s=2.5):
    p = tmp_path / "step.toml"
    p.write_text(f"end_s = {end_s}\n[[step]]\nt_s = {STEP_S}\nsetpoint_mm = 10.0\n")
    return str(p)


def _run_with_fault(tmp_path, controller, fault):
    rig = pneumri.load_rig("desai2011", SETTINGS)
    for attempt in range(2):
        log = tmp_path / f"{controller}-{attempt}.mcap"
        r = run(rig, controller, _step_profile(tmp_path), backend="virtual", log=log, faults=[fault])
        if r["fault"] not in MACHINE:
            break
    return rig, r, pneumri.read_log(log)


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize(
    "fault, cause, counted_from_s",
    [
        # during the move: within 0.5 s of the fault
        ("encoder_frozen@0.55", "encoder_frozen", 0.55),
        ("valve_stuck@0.6", "valve_stuck", 0.6),
        # at rest: nothing to notice until the setpoint steps; within 0.5 s of the step
        ("encoder_frozen@0.2", "encoder_frozen", STEP_S),
        ("valve_stuck@0.2", "valve_stuck", STEP_S),
    ],
)
def test_frozen_encoder_and_stuck_valve_trip_with_their_cause(tmp_path, controller, fault, cause, counted_from_s):
    rig, r, df = _run_with_fault(tmp_path, controller, fault)
    assert r["fault"] == cause, r["fault_message"]
    f = df.attrs["faults"][0]
    assert f["cause"] == cause
    fault_at = float(fault.split("@")[1])
    assert fault_at <= f["t"] <= counted_from_s + 0.5, f"{f['message']}: {f['t'] - counted_from_s:.3f} s after {counted_from_s} s"
    # safe state first: from the fault's tick on every command is the force-neutral hold point
    # (P1 A1 = P2 A2), then vented
    after = df[df["tick"] >= f["tick"]]
    assert len(after) > 0 and (after["supervisor"] != "ok").all()
    a1, a2 = rig["cylinder.cap_area_m2"], rig["cylinder.rod_side_area_m2"]
    held = after[after["supervisor"] == "safe_hold"]
    assert len(held) > 0
    assert ((held["valve1_command_kpa"] * a1 - held["valve2_command_kpa"] * a2).abs() * 1e3 < 0.05).all()
    vented = after[after["supervisor"] == "vented"]
    assert ((vented["valve1_command_kpa"] == 0) & (vented["valve2_command_kpa"] == 0)).all()
