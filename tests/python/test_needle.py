"""Needle insertion in the simulator: tissue force, force sensor, feed-forward, CLI."""

import json

import numpy as np
import pytest

import pneumri
from pneumri import InputError
from pneumri.insertion import compensated_force, insertion_metrics, insertion_window


@pytest.fixture(scope="module")
def rig():
    return pneumri.load_rig("desai2011")


@pytest.fixture(scope="module")
def runs(rig):
    """SMC I over the insertion profile with and without force feed-forward."""
    ff = pneumri.simulate(rig, "smc1", "insertion")
    no_ff = pneumri.simulate(rig, pneumri.load_controller("smc1", {"force_feedforward": False}), "insertion")
    return ff, no_ff


def test_the_insertion_profile_meets_the_phantom_and_fig6_does_not(rig, runs):
    ff, _ = runs
    f = ff["force_external"]
    assert np.all(np.isfinite(ff["force_measured"])) and np.all(np.isfinite(ff["force_raw"]))
    surface = rig["piston.initial_position_m"] + rig["tissue.surface_distance_m"]
    assert surface == pytest.approx(0.065)
    # no force in front of the phantom; the tissue resists insertion (F_L < 0 along +x)
    assert np.all(f[ff["position_true"] < surface - 1e-4] == 0.0)
    inserting = (ff["position_true"] > surface + 1e-3) & (ff["t"] < 18.5)
    advancing = inserting & (ff["velocity_true"] > 1e-4)
    # while the needle advances the tissue resists (F_L < 0), except over the shaft
    # friction's presliding travel after a stop: its σ goes from +1 to −1 over 2 δf
    last_stop = np.maximum.accumulate(np.where(ff["velocity_true"] <= 0.0, np.arange(len(f)), 0))
    travel = ff["position_true"] - ff["position_true"][last_stop]
    presliding = travel <= 2.0 * rig["tissue.friction_presliding_m"]
    assert advancing.any() and np.all((f[advancing] < 0.0) | presliding[advancing])
    assert np.mean(f[inserting]) < -0.1
    # a stick-slip step back inside the gel only reverses the (presliding) shaft
    # friction: along +x at most the full friction of the inserted length,
    # L (c + b |v|), never a cutting or stiffness force
    depth = np.clip(ff["position_true"] - surface, 0.0, rig["tissue.thickness_m"])
    reversal = depth * (rig["tissue.friction_n_per_m"] + rig["tissue.viscous_friction_n_s_per_m2"] * np.abs(ff["velocity_true"]))
    assert np.all(f[inserting] <= reversal[inserting] + 1e-12)
    # fig6 by default runs without tissue: no sensor reading at all
    fig6 = pneumri.simulate(rig, "smc1", "fig6")
    assert np.all(np.isnan(fig6["force_measured"])) and np.all(fig6["force_external"] == 0.0)


def test_the_force_drops_at_puncture(rig, runs):
    ff, _ = runs
    f = -ff["force_external"]
    k1, k2 = rig["tissue.stiffness_n_per_m"], rig["tissue.stiffness_quadratic_n_per_m2"]
    fp, fc = rig["tissue.puncture_force_n"], rig["tissue.cutting_force_n"]
    surface = rig["tissue.surface_distance_m"]
    d = ff["position_true"] - surface
    # the puncture: the first sample-to-sample drop of more than 0.1 N
    i_drop = int(np.argmax(np.diff(f) < -0.1)) + 1
    assert i_drop > 1
    # before it the force is the surface stiffness k1 d + k2 d^2
    pre = slice(0, i_drop)
    touching = d[pre] > 0
    assert touching.sum() > 100
    assert np.allclose(f[pre][touching], k1 * d[pre][touching] + k2 * d[pre][touching] ** 2, rtol=0, atol=1e-9)
    # it had nearly reached the puncture force (sampled at 500 Hz), then drops towards cutting + friction
    assert 0.85 * fp <= f[i_drop - 1] < fp
    assert f[i_drop] < f[i_drop - 1] - 0.5 * (fp - fc)


def test_hysteresis_compensation_cuts_the_force_error_fivefold(rig, runs):
    ff, no_ff = runs
    m = insertion_metrics(ff, no_ff, compensated_force(ff, rig, True))
    assert m["force_peak_n"] > 0.5
    assert m["force_rms_error_raw_n"] > 5.0 * m["force_rms_error_compensated_n"], m
    # the compensated reading stays near the noise level of the sensor
    assert m["force_rms_error_compensated_n"] < 2.5 * rig["force_sensor.noise_std_n"]


def test_force_feedforward_reduces_the_position_error_during_insertion(rig, runs):
    ff, no_ff = runs
    m = insertion_metrics(ff, no_ff, compensated_force(ff, rig, True))
    assert m["position_rms_error_ff_mm"] < m["position_rms_error_no_ff_mm"], m
    t0, t1 = m["insertion_window_s"]
    assert 5.0 < t0 < t1 < 40.0


def test_the_in_loop_compensator_is_the_exact_inverse_of_the_frame_model(rig, runs):
    """The core's compensated reading equals pneumri.force's PI inverse of the raw reading."""
    ff, _ = runs
    from pneumri.force import PrandtlIshlinskii

    frame = PrandtlIshlinskii(rig["force_sensor.thresholds_n"], rig["force_sensor.weights"])
    assert np.allclose(frame.inverse().apply(ff["force_raw"]), ff["force_measured"], rtol=0, atol=1e-12)
    # without compensation the controller gets the raw reading, and the same noise
    raw_run = pneumri.simulate(rig, "smc1", "insertion", compensate_hysteresis=False)
    assert np.array_equal(raw_run["force_measured"], raw_run["force_raw"])
    comp = compensated_force(raw_run, rig, False)
    assert np.sqrt(np.mean((comp - raw_run["force_external"]) ** 2)) < np.sqrt(np.mean((raw_run["force_raw"] - raw_run["force_external"]) ** 2))


def test_tissue_switch(rig, tmp_path):
    off = pneumri.simulate(rig, "smc1", "insertion", tissue=False)
    assert np.all(off["force_external"] == 0.0) and np.all(np.isnan(off["force_measured"]))
    with pytest.raises(InputError, match="tissue"):
        pneumri.simulate(rig, "smc1", "insertion", tissue="yes")
    # a rig file without [tissue] and [force_sensor] still parses and runs fig6 ...
    from pneumri import _core

    text = _core.Rig.builtin_toml("desai2011")
    kept, skipping = [], False
    for line in text.splitlines():
        if line.startswith("["):
            skipping = line.strip() in ("[tissue]", "[force_sensor]")
        if not skipping:
            kept.append(line)
    path = tmp_path / "bare.toml"
    path.write_text("\n".join(kept) + "\n")
    bare = pneumri.load_rig(path)
    assert "tissue" not in bare.to_dict()
    assert pneumri.simulate(bare, "smc1", "fig6").metrics().max_final_error_m < 1e-3
    # ... but cannot simulate an insertion with tissue
    with pytest.raises(InputError, match=r"\[tissue\]"):
        pneumri.simulate(bare, "smc1", "insertion")


@pytest.mark.parametrize("key,value", [
    ("tissue.puncture_force_n", "-0.5"),
    ("tissue.surface_distance_m", "0.2"),
    ("tissue.friction_presliding_m", "0"),
    ("tissue.stiffness_n_per_m", "nan"),
    ("tissue.thickness", "0.05"),
    ("force_sensor.noise_std_n", "-1"),
    ("force_sensor.weights", "[0.5, -0.6, 0.1, 0.0, 0.0]"),
    ("force_sensor.thresholds_n", "[0.1, 0.2, 0.3, 0.4, 0.5]"),
])
def test_bad_tissue_and_sensor_values_name_the_key(key, value):
    with pytest.raises(InputError, match=key.replace(".", r"\.")):
        pneumri.load_rig("desai2011", [f"{key}={value}"])


def test_cli_insertion_outputs(cli, tmp_path):
    out = tmp_path / "ins"
    assert cli("simulate", "--profile", "insertion", "--out", out) == 0
    for name in ("metrics.json", "trace.csv", "plot.png", "insertion.png", "trace_no_ff.csv", "rig.toml"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["tissue"] is True and doc["hysteresis_compensation"] is True
    assert doc["force_rms_error_raw_n"] > 5 * doc["force_rms_error_compensated_n"]
    assert doc["position_rms_error_ff_mm"] < doc["position_rms_error_no_ff_mm"]
    assert doc["steps"] and "max_final_error_mm" in doc
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert {"force_external_n", "force_measured_n", "force_raw_n"} <= set(header)
    # the fig6 run writes no insertion outputs
    out6 = tmp_path / "fig6"
    assert cli("simulate", "--profile", "fig6", "--out", out6) == 0
    assert not (out6 / "insertion.png").exists()
    assert "force_rms_error_raw_n" not in json.loads((out6 / "metrics.json").read_text())


def test_cli_bad_tissue_value_exits_2_without_output(cli, tmp_path, capsys):
    out = tmp_path / "bad"
    assert cli("simulate", "--profile", "insertion", "--set", "tissue.cutting_force_n=-1", "--out", out) == 2
    assert "tissue.cutting_force_n" in capsys.readouterr().err
    assert not out.exists()


def test_the_simulated_reading_is_the_one_sensor_model_of_the_true_force(rig, runs):
    """simulate's raw reading is the core's force sensor (frame, noise, volt map,
    AI code, inverse volt map) applied to the true force, tick for tick; its
    volts are codes of the 14-bit ±10 V analog input."""
    from pneumri import _core

    ff, _ = runs
    read = _core.force_sensor_read(rig._rig, np.ascontiguousarray(ff["force_external"], dtype=float))
    assert np.array_equal(read["raw"], ff["force_raw"])
    assert np.array_equal(read["compensated"], ff["force_measured"])
    lsb = (rig["daq.ai_max_v"] - rig["daq.ai_min_v"]) / 2 ** rig["daq.ai_bits"]
    codes = (read["volts"] - rig["daq.ai_min_v"]) / lsb
    assert np.allclose(codes, np.round(codes), rtol=0, atol=1e-6)
    n_per_v, offset_v = 1.0, 0.0  # the [hardware.force] defaults of desai2011
    assert np.array_equal(read["raw"], (read["volts"] - offset_v) * n_per_v)
    with pytest.raises(InputError, match=r"force\[1\]"):
        _core.force_sensor_read(rig._rig, np.array([0.0, np.nan]))
