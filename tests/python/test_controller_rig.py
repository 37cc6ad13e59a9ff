"""Issue 11 items 5 and 6: a controller built for one rig and run on another
(`simulate(..., controller_rig=...)`, `simulate --controller-rig`), and the
true-position final error beside the measured one."""

import json

import numpy as np
import pandas as pd
import pytest

import pneumri
from pneumri import InputError
from pneumri import _core

HEAVY = {"piston.mass_kg": 1.2}


@pytest.fixture(scope="module")
def runs():
    nominal = pneumri.load_rig("desai2011")
    heavy = pneumri.load_rig("desai2011", HEAVY)
    return {
        "own": pneumri.simulate(heavy, "smc1", "fig6"),
        "for_heavy": pneumri.simulate(heavy, "smc1", "fig6", controller_rig=heavy),
        "for_nominal": pneumri.simulate(heavy, "smc1", "fig6", controller_rig=nominal),
        "nominal_rig": nominal,
        "heavy_rig": heavy,
    }


def test_default_controller_rig_is_the_plant(runs):
    assert np.array_equal(runs["own"]["command"], runs["for_heavy"]["command"])
    assert np.array_equal(runs["own"]["position_true"], runs["for_heavy"]["position_true"])


def test_a_controller_for_the_nominal_rig_differs_on_a_heavier_plant(runs):
    a, b = runs["for_nominal"], runs["for_heavy"]
    # SMC I's equivalent control scales with the mass it assumes (eq. 14): the
    # commands differ (off saturation), and so does where the heavy slider goes
    assert np.max(np.abs(a["command"] - b["command"])) > 100.0  # Pa
    count_m = runs["heavy_rig"]["encoder.count_m"]
    assert np.max(np.abs(a["position_true"] - b["position_true"])) > 10 * count_m
    assert [s.final_error_m for s in a.metrics().steps] != [s.final_error_m for s in b.metrics().steps]
    # the plant is the heavy rig in both: the run's rig is the plant, the metrics name the design rig
    assert a.rig_label == b.rig_label
    assert a.metrics().extra["controller_rig"] == runs["nominal_rig"].label


def test_same_as_the_sweeps_known_rig_path(runs):
    """`simulate_batch_known` (the sweep's: plants, one known rig) is an independent path to the same run."""
    cfg = pneumri.load_controller("smc1")
    known = _core.simulate_batch_known([runs["heavy_rig"]._rig], runs["nominal_rig"]._rig, cfg._cfg, pneumri.load_profile("fig6")._profile, False)
    m = known[0]["metrics"]
    assert m["max_final_error_m"] == runs["for_nominal"].metrics().max_final_error_m
    assert m["max_p2p_oscillation_m"] == runs["for_nominal"].metrics().max_p2p_oscillation_m


def test_controller_rig_bad_input_names_the_argument():
    # the library names its parameter, not a flag (the CLI's --controller-rig: test_api.py)
    with pytest.raises(InputError, match="^controller_rig: got 'nosuch'") as info:
        pneumri.simulate("desai2011", "smc1", "fig6", controller_rig="nosuch")
    assert info.value.field == "controller_rig" and "--" not in str(info.value)
    with pytest.raises(InputError, match="controller_rig"):
        pneumri.simulate("desai2011", "smc1", "fig6", controller_rig=pneumri.load_rig("desai2011", {"control.rate_hz": 1000.0}))
    with pytest.raises(InputError, match="controller_rig"):
        pneumri.simulate("desai2011", "smc1", "fig6", controller_rig=3.5)

    class Zero:
        def update(self, t_s, m):
            return 0.0

    with pytest.raises(InputError, match="controller_rig"):
        pneumri.simulate("desai2011", Zero(), "fig6", controller_rig="desai2011")


def test_cli_controller_rig(cli, tmp_path, capsys):
    out = tmp_path / "run"
    prof = tmp_path / "steps.csv"
    prof.write_text("t_s,setpoint_mm\n0.5,20\n")
    assert cli("simulate", "--set", "piston.mass_kg=1.2", "--controller-rig", "desai2011", "--profile", prof, "--hold-s", "4", "--out", out) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller_rig"] == "desai2011"
    api = pneumri.simulate(pneumri.load_rig("desai2011", HEAVY), "smc1", pneumri.load_profile(str(prof), 4.0), controller_rig="desai2011")
    assert m["max_final_error_mm"] == pytest.approx(api.metrics().max_final_error_m * 1e3, abs=0)
    bad = tmp_path / "bad"
    assert cli("simulate", "--controller-rig", "nosuch", "--out", bad) == 2
    err = capsys.readouterr().err
    assert "--controller-rig" in err and "nosuch" in err
    assert not bad.exists()


# --- item 6: final error of the true position ------------------------------------------

def test_true_final_error_sits_beside_the_measured_one(cli, tmp_path):
    out = tmp_path / "run"
    assert cli("simulate", "--controller", "smc1", "--profile", "fig6", "--out", out) == 0
    m = json.loads((out / "metrics.json").read_text())
    df = pd.read_csv(out / "trace.csv")
    count_mm = pneumri.load_rig("desai2011")["encoder.count_m"] * 1e3
    assert m["max_final_error_true_mm"] == pytest.approx(max(s["final_error_true_mm"] for s in m["steps"]))
    t = df["t_s"].to_numpy()
    ends = [s["t_start_s"] for s in m["steps"][1:]] + [t[-1] + 1.0]
    for s, t_end in zip(m["steps"], ends):
        # the encoder reads the true position to within one count
        assert abs(s["final_error_true_mm"] - s["final_error_mm"]) <= count_mm + 1e-9
        # the true error is the true position at the step's last tick against its setpoint
        last = df[df["t_s"] < t_end - 1e-9].iloc[-1]
        assert s["final_error_true_mm"] == pytest.approx(abs(last["position_true_mm"] - s["to_mm"]), abs=1e-6)  # trace.csv keeps 9 digits
        assert s["final_error_true_mm"] == pytest.approx(abs(last["error_true_mm"]), abs=1e-6)
        assert s["final_error_mm"] == pytest.approx(abs(last["error_mm"]), abs=1e-6)
        # p2p counts from the first arrival at the setpoint (0 for a step that never gets there): never null
        assert s["p2p_oscillation_mm"] is not None and s["p2p_oscillation_mm"] >= 0.0
