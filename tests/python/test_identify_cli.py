"""`pneumri identify fit`: outputs, and every refusal with exit code 2 and nothing written."""

from __future__ import annotations

import tomllib

import numpy as np
import pandas as pd
import pytest

import pneumri
from refusals import assert_refused
from pneumri.identify.experiments import ForceRamp, ForceStep, MultiSine, run_open_loop

TRUTH = {"valve.pole_rad_s": 35.0, "valve.hf_gain": 0.7, "line.pole_rad_s": 20.0, "line.hf_gain": 0.35, "line.delay_s": 0.04,
         # a uniform map, so that two ramp positions describe it
         "friction.position_m": [0.0, 0.1524], "friction.scale": [1.0, 1.0]}


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("records")
    rig = pneumri.load_rig("desai2011", overrides=TRUTH)
    df = run_open_loop(rig, MultiSine(20e3), 3.0)
    df[["t_s", "valve1_command_kpa", "p1_kpa"]].to_csv(d / "valve_line.csv", index=False)
    t = df["t_s"].to_numpy()
    u = df["valve1_command_kpa"].to_numpy()
    out = {"dir": d, "valve_line": d / "valve_line.csv", "t": t, "u": u, "y": df["p1_kpa"].to_numpy()}
    motion = []
    for x0 in (0.04, 0.1):
        for direction in (1.0, -1.0):
            p = d / f"ramp_{x0}_{direction:+.0f}.csv"
            run_open_loop(rig, ForceRamp(rig, 0.5 * direction), 6.0, x0).to_csv(p, index=False)
            motion.append(p)
    for x0, direction in ((0.01, 1.0), (0.142, -1.0)):
        for force in (2.2, 2.8, 3.5):
            p = d / f"step_{x0}_{force}.csv"
            run_open_loop(rig, ForceStep(rig, force * direction), 1.5, x0).to_csv(p, index=False)
            motion.append(p)
    out["motion"] = motion
    return out


def _csv(path, **columns):
    pd.DataFrame(columns).to_csv(path, index=False)
    return path


def test_fit_writes_a_rig_fragment_report_and_figure(cli, records, tmp_path):
    out = tmp_path / "vl"
    # the chain alone has two valve/line splits (docs/identify.md): the valve is given, from a valve fit
    assert cli("identify", "fit", records["valve_line"], "--component", "valve+line", "--valve-pole-rad-s", "35",
               "--valve-hf-gain", "0.7", "--out", out) == 0
    text = (out / "fit.toml").read_text()
    fragment = tomllib.loads(text)
    assert set(fragment) == {"line"}
    assert abs(fragment["line"]["delay_s"] / 0.04 - 1.0) < 0.05
    assert abs(fragment["line"]["pole_rad_s"] / 20.0 - 1.0) < 0.15
    assert "# ±" in text  # every value carries its standard error
    # the fragment is a valid part of a rig file
    overrides = {f"{s}.{k}": v for s, body in fragment.items() for k, v in body.items()}
    rig = pneumri.load_rig("desai2011", overrides=overrides)
    assert rig["line.delay_s"] == fragment["line"]["delay_s"]
    report = (out / "report.md").read_text()
    assert "line.delay_s" in report and "fit.png" in report
    assert (out / "fit.png").stat().st_size > 10_000


def test_friction_from_csv_traces_writes_the_map(cli, records, tmp_path):
    out = tmp_path / "fr"
    assert cli("identify", "fit", *records["motion"], "--component", "friction", "--out", out) == 0
    fragment = tomllib.loads((out / "fit.toml").read_text())
    assert len(fragment["friction"]["position_m"]) == len(fragment["friction"]["scale"]) == 2
    assert fragment["friction"]["scale"][0] == 1.0
    # a second truth: the paper's eq. (9) and mass, a uniform map
    assert abs(fragment["friction"]["scale"][1] - 1.0) < 0.15
    assert abs(fragment["friction"]["coulomb_n"] / 1.1 - 1.0) < 0.15
    assert abs(fragment["friction"]["stribeck_n"] / 0.5 - 1.0) < 0.15
    assert abs(fragment["piston"]["mass_kg"] / 0.675 - 1.0) < 0.15
    report = (out / "report.md").read_text()
    for point in ("40.0mm", "100.0mm"):  # the breakaway levels, 1.1 + 0.5 N
        row = next(line for line in report.splitlines() if f"breakaway_n@{point}" in line)
        assert abs(float(row.split("|")[2]) / 1.6 - 1.0) < 0.15
    overrides = {f"{s}.{k}": v for s, body in fragment.items() for k, v in body.items()}
    pneumri.load_rig("desai2011", overrides=overrides)


def test_position_only_records_use_the_rigs_pressure_model(cli, records, tmp_path):
    """Without chamber pressures the force comes from the commands through eq. (1) and (5)."""
    stripped = []
    for p in records["motion"]:
        df = pd.read_csv(p)
        q = tmp_path / p.name
        df[["t_s", "position_mm", "valve1_command_kpa", "valve2_command_kpa"]].to_csv(q, index=False)
        stripped.append(q)
    rig_file = tmp_path / "start.toml"
    rig_file.write_text(pneumri.load_rig("desai2011", overrides=TRUTH).to_toml())
    with_p = tmp_path / "with"
    without = tmp_path / "without"
    assert cli("identify", "fit", *records["motion"], "--component", "friction", "--out", with_p) == 0
    assert cli("identify", "fit", *stripped, "--component", "friction", "--rig", rig_file, "--out", without) == 0
    a = tomllib.loads((with_p / "fit.toml").read_text())
    b = tomllib.loads((without / "fit.toml").read_text())
    assert abs(b["friction"]["coulomb_n"] / a["friction"]["coulomb_n"] - 1.0) < 0.02
    assert abs(b["piston"]["mass_kg"] / a["piston"]["mass_kg"] - 1.0) < 0.02


def _refused(cli, capsys, tmp_path, args, *reason):
    return assert_refused(capsys, tmp_path / "refused", ["identify", "fit", *args], *reason)


def test_constant_input_is_no_excitation(cli, capsys, tmp_path, records):
    n = 500
    f = _csv(tmp_path / "flat.csv", t_s=np.arange(n) * 2e-3, input_kpa=np.full(n, 275.8), output_kpa=275.8 + np.random.default_rng(0).normal(0, 0.1, n))
    _refused(cli, capsys, tmp_path, [f, "--component", "valve"], "input_kpa", "constant input", "excitation")


def test_missing_columns_are_named(cli, capsys, tmp_path, records):
    f = _csv(tmp_path / "half.csv", t_s=records["t"], input_kpa=records["u"])
    _refused(cli, capsys, tmp_path, [f, "--component", "line"], "lacks the line output pressure column", "output_kpa")
    g = _csv(tmp_path / "no_t.csv", time=records["t"], input_kpa=records["u"], output_kpa=records["y"])
    _refused(cli, capsys, tmp_path, [g, "--component", "valve"], "lacks column t_s")
    _refused(cli, capsys, tmp_path, [tmp_path / "nothing.csv", "--component", "valve"], "nothing.csv", "existing CSV")


def test_delay_shorter_than_the_sample_period(cli, capsys, tmp_path, records):
    """A line fit to data with no delay (the valve's own response): the delay cannot be resolved."""
    rig = pneumri.load_rig("desai2011", overrides={"valve.pole_rad_s": 35.0, "valve.hf_gain": 0.7, "line.hf_gain": 1.0, "line.delay_s": 0.0})
    df = run_open_loop(rig, MultiSine(20e3), 2.0)
    f = _csv(tmp_path / "valve_only.csv", t_s=df["t_s"], input_kpa=df["valve1_command_kpa"], output_kpa=df["p1_kpa"])
    _refused(cli, capsys, tmp_path, [f, "--component", "line"], "shorter than the sample period", "2 ms")


def test_singular_design(cli, capsys, tmp_path, records):
    """An output that copies the input (g = 1): the pole leaves no trace in the data."""
    f = _csv(tmp_path / "copy.csv", t_s=records["t"], input_kpa=records["u"], output_kpa=records["u"])
    _refused(cli, capsys, tmp_path, [f, "--component", "valve"], "singular design", "valve.pole_rad_s")


def test_too_few_points(cli, capsys, tmp_path, records):
    f = _csv(tmp_path / "short.csv", t_s=records["t"][:12], input_kpa=records["u"][:12], output_kpa=records["y"][:12])
    _refused(cli, capsys, tmp_path, [f, "--component", "valve"], "got 12 samples", "at least 20")


def test_wrong_sign(cli, capsys, tmp_path, records):
    inverted = 2 * records["y"][0] - records["y"]
    f = _csv(tmp_path / "inverted.csv", t_s=records["t"], input_kpa=records["u"], output_kpa=inverted)
    _refused(cli, capsys, tmp_path, [f, "--component", "valve+line"], "wrong sign", "output_kpa")


def test_a_step_cut_short_does_not_determine_the_mass(cli, capsys, tmp_path, records):
    """A step record that ends a few millimetres after breakaway cannot separate mass from friction."""
    step = [p for p in records["motion"] if p.name == "step_0.01_2.2.csv"][0]
    df = pd.read_csv(step)
    moved = df.index[df["position_mm"] > df["position_mm"].iloc[0] + 0.3][0]
    short = tmp_path / "short.csv"
    df.iloc[: moved + 15].to_csv(short, index=False)
    err = _refused(cli, capsys, tmp_path, [short, "--component", "mass"])
    assert "do not determine" in err or "singular design" in err, err


def test_no_motion_and_no_ramps(cli, capsys, tmp_path, records):
    rig = pneumri.load_rig("desai2011")
    still = tmp_path / "still.csv"
    run_open_loop(rig, ForceStep(rig, 0.5), 1.0, 0.05).to_csv(still, index=False)  # below breakaway
    _refused(cli, capsys, tmp_path, [still, "--component", "mass"], "never moved", "no excitation")
    steps = [p for p in records["motion"] if p.name.startswith("step")]
    _refused(cli, capsys, tmp_path, [*steps, "--component", "friction"], "none of the runs is a breakaway ramp")


def test_a_log_without_the_valve_pressure_channel(cli, capsys, tmp_path):
    """An MCAP log (mock backend) of a rig without valve outlet pressure sensors."""
    from pneumri.rt.runner import run

    profile = tmp_path / "hold.toml"
    profile.write_text("end_s = 0.3\n[[step]]\nt_s = 0.1\nsetpoint_mm = 1.0\n")
    log = tmp_path / "run.mcap"
    run(pneumri.load_rig("desai2011", ["hardware.safety.safe_hold_s=0.1"]), "smc1", str(profile), backend="mock", log=log)
    _refused(cli, capsys, tmp_path, [log, "--component", "valve"], "lacks the valve output pressure column", "valve1_pressure_kpa")


def test_bad_flags(cli, capsys, tmp_path, records):
    _refused(cli, capsys, tmp_path, [records["valve_line"], "--component", "line", "--max-delay-ms", "-3"], "--max-delay-ms", "-3")
    _refused(cli, capsys, tmp_path, [records["valve_line"], "--component", "valve+line", "--valve-pole-rad-s", "30"], "only one")
    _refused(cli, capsys, tmp_path, [records["valve_line"], "--component", "valve+line", "--valve-pole-rad-s", "30", "--valve-hf-gain", "1.5"],
             "--valve-hf-gain", "1.5", "[0, 1]")


def test_a_chain_without_a_known_valve_is_refused(cli, capsys, tmp_path, records):
    """The multi-sine through valve and line, no valve given: the data cannot split the chain."""
    err = _refused(cli, capsys, tmp_path, [records["valve_line"], "--component", "valve+line"], "valve+line fit", "--valve-pole-rad-s")
    assert "two valve/line splits" in err or "do not determine" in err, err
