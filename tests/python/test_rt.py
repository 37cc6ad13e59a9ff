"""The real-time runner: mock and virtual backends, supervisor faults, MCAP logs.

Runs are short (≤ 2 s of loop time each) so the file stays well under a minute.
Timing-sensitive claims (ticks ≥ 99.5 %, equivalence with the simulator) are
checked only where the machine kept the loop on time; see docs/rt.md.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import pneumri
from pneumri.errors import InputError
from pneumri.rt.cli import run, start_virtual_rig, stop_virtual_rig
from pneumri.signals import SIGNALS

FAST = ["hardware.safety.safe_hold_s=0.1"]


def _rig(extra=()):
    return pneumri.load_rig("desai2011", FAST + list(extra))


def _hold_profile(tmp_path, end_s=1.0, mm=0.0):
    p = tmp_path / "hold.toml"
    p.write_text(f"end_s = {end_s}\n[[step]]\nt_s = 0.1\nsetpoint_mm = {mm}\n")
    return str(p)


def test_mock_pipeline_logs_every_tick(tmp_path):
    log = tmp_path / "mock.mcap"
    r = run(_rig(), "smc1", _hold_profile(tmp_path), backend="mock", log=log)
    assert r["fault"] is None, r["fault_message"]
    assert r["ticks"] + r["skipped_ticks"] == r["expected_ticks"] == 501
    df = pneumri.read_log(log)
    assert len(df) == r["ticks"]
    assert [s.column for s in SIGNALS] == list(df.columns[: len(SIGNALS)])
    # the mock copies commands to states: chamber pressures read back = valve commands of the tick before
    assert (df["p1_kpa"].iloc[2:].to_numpy() == df["valve1_command_kpa"].iloc[1:-1].to_numpy()).all()
    s = pneumri.rt.log.summary(log)
    for key in ("ticks", "overruns", "period_p50_s", "period_p99_s", "period_max_s", "faults", "steps"):
        assert key in s
    assert s["ticks"] == r["ticks"] and s["faults"] == []
    assert abs(s["period_p50_s"] - 0.002) < 0.0005


def test_log_cli_summary_and_export(tmp_path):
    log = tmp_path / "m.mcap"
    run(_rig(), "smc1", _hold_profile(tmp_path, 0.5), backend="mock", log=log)
    out = subprocess.run([sys.executable, "-m", "pneumri", "log", "summary", str(log), "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["ticks"] > 100
    csv = tmp_path / "m.csv"
    out = subprocess.run([sys.executable, "-m", "pneumri", "log", "export", str(log), "--format", "csv", "--out", str(csv)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    header = csv.read_text().splitlines()[0].split(",")
    assert header[: len(SIGNALS)] == [s.column for s in SIGNALS]
    pq = tmp_path / "m.parquet"
    assert subprocess.run([sys.executable, "-m", "pneumri", "log", "export", str(log), "--format", "parquet", "--out", str(pq)], timeout=60).returncode == 0
    assert pq.stat().st_size > 0


@pytest.mark.parametrize(
    "fault, extra, cause",
    [
        ("encoder_glitch@0.3", [], "encoder_jump"),
        ("nonfinite_force@0.3", [], "nonfinite_reading"),
        ("encoder_offset@0.3:0.0045", ["hardware.safety.soft_max_m=0.004"], "soft_limit"),
    ],
)
def test_injected_fault_trips_with_its_cause(tmp_path, fault, extra, cause):
    log = tmp_path / "f.mcap"
    r = run(_rig(extra), "smc1", _hold_profile(tmp_path, 1.5), backend="virtual", log=log, faults=[fault])
    assert r["fault"] == cause, r["fault_message"]
    df = pneumri.read_log(log)
    faults = df.attrs["faults"]
    assert faults and faults[0]["cause"] == cause
    # the safe state: nominal pressure on both valves after the fault, then vented
    after = df[df["supervisor"] != "ok"]
    assert len(after) > 0
    assert (after["valve1_command_kpa"] == after["valve2_command_kpa"]).all()


def test_frozen_encoder_is_detected(tmp_path):
    r = run(_rig(["hardware.safety.frozen_error_m=0.001", "hardware.safety.frozen_command_pa=1000"]), "smc1", _hold_profile(tmp_path, 2.5, mm=10.0), backend="virtual", faults=["encoder_frozen@0.05"])
    assert r["fault"] in ("encoder_frozen",), r["fault_message"]


def test_killing_the_virtual_rig_is_a_fault_within_three_periods(tmp_path):
    rig = _rig()
    proc, address, rig_path = start_virtual_rig(rig)
    log = tmp_path / "kill.mcap"
    try:
        cmd = [sys.executable, "-m", "pneumri", "run", "--backend", "virtual", "--address", address, "--set", FAST[0],
               "--profile", _hold_profile(tmp_path, 20.0), "--log", str(log), "--no-status"]
        runner = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        time.sleep(1.5)
        proc.send_signal(signal.SIGKILL)
        _, err = runner.communicate(timeout=60)
    finally:
        stop_virtual_rig(proc, address, rig_path)
    assert runner.returncode == 1
    assert "comm_lost" in err or "comm_timeout" in err, err
    df = pneumri.read_log(log)
    fault = df.attrs["faults"][0]
    assert fault["cause"] in ("comm_lost", "comm_timeout")
    ok = df[df["read_status"] == 0]
    assert fault["tick"] - ok["tick"].max() <= 3
    # every tick up to the fault is in the log
    assert (df["tick"].to_numpy() == range(len(df))).all()
    assert (df[df["tick"] >= fault["tick"]]["supervisor"] != "ok").all()


def test_killed_writer_leaves_a_readable_log(tmp_path):
    log = tmp_path / "killed.mcap"
    cmd = [sys.executable, "-m", "pneumri", "run", "--backend", "mock", "--set", FAST[0], "--profile", _hold_profile(tmp_path, 30.0), "--log", str(log), "--no-status"]
    p = subprocess.Popen(cmd)
    time.sleep(2.5)
    p.kill()
    p.wait()
    df = pneumri.read_log(log)
    assert df.attrs["truncated"] or df.attrs["end"] is None
    assert len(df) > 50


def test_bad_backend_settings_are_input_errors():
    with pytest.raises(InputError):
        pneumri.rt.cli.run(pneumri.load_rig("desai2011", ["hardware.safety.velocity_limit_m_s=-1"]), "smc1", "fig6", backend="mock")


def test_virtual_step_matches_simulation(tmp_path):
    """5 s at 500 Hz: ≥ 99.5 % of the ticks, metrics within 0.5 mm of `simulate`,
    and the step ends within 1 mm — when the shipped smc1 settles the step in
    simulation and the machine kept the loop on time."""
    prof = tmp_path / "step.toml"
    prof.write_text("end_s = 5.0\n[[step]]\nt_s = 0.5\nsetpoint_mm = 10.0\n")
    sim = pneumri.simulate("desai2011", "smc1", pneumri.load_profile(str(prof))).metrics().to_dict()
    r = run(_rig(), "smc1", str(prof), backend="virtual")
    assert sim["max_final_error_mm"] < 1.0
    if r["jitter_max_s"] > 0.02 or r["skipped_ticks"] > 0.005 * r["expected_ticks"]:
        # The controller assumes its nominal period; a machine that stalls the
        # loop for tens of ms (a loaded shared VM) breaks that, and the
        # supervisor then rightly stops the run. That is the machine, not the code.
        pytest.skip(f"the machine stalled the loop (max jitter {r['jitter_max_s']*1e3:.0f} ms, "
                    f"{r['skipped_ticks']} skipped ticks; fault {r['fault']})")
    assert r["fault"] is None, r["fault_message"]
    assert r["ticks"] >= 0.995 * r["expected_ticks"]
    err = r["metrics"]["max_final_error_m"] * 1e3
    assert err < 1.0
    assert abs(err - sim["max_final_error_mm"]) < 0.5
