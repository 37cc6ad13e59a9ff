"""The distributed line model against the classic linear theory, and the line CLI."""

import json

import numpy as np
import pandas as pd
import pytest

import pneumri
from pneumri import _core
from pneumri.line import fit_foptd, first_crossing
from pneumri.line.linear import Gas, step_response as linear_step

L, D = 9.0, 3.175e-3


@pytest.fixture(scope="module")
def rig():
    # adiabatic end volume, as the linear theory's default
    return pneumri.load_rig("desai2011", {"line.polytropic_index": 1.4, "line.cells": 40})


@pytest.mark.parametrize("mean_pa,volume_cm3", [(101.325e3, 20), (101.325e3, 50), (400e3, 20)])
def test_small_signal_step_agrees_with_the_linear_theory(rig, mean_pa, volume_cm3):
    t, y = _core.line_step_response(rig._rig, L, D, mean_pa, volume_cm3 * 1e-6, 1e3, 0.3)
    t, y = np.asarray(t), np.asarray(y)
    tl = np.linspace(0, 0.3, 3001)
    gas = Gas(rig["air.gas_constant_j_kg_k"], rig["air.gamma"], rig["air.viscosity_pa_s"], rig["air.temperature_k"], rig["air.prandtl_number"])
    yl = np.real(linear_step(tl, L, D, mean_pa, volume_cm3 * 1e-6, gas))
    arrival, arrival_lin = first_crossing(t, y, 0.1), first_crossing(tl, yl, 0.1)
    half, half_lin = first_crossing(t, y, 0.5), first_crossing(tl, yl, 0.5)
    assert abs(arrival - arrival_lin) / arrival_lin < 0.05, (arrival, arrival_lin)
    assert abs(half - half_lin) / half_lin < 0.15, (half, half_lin)
    # nothing arrives before the sound front L/c (but the scheme's numerical precursor)
    c = np.sqrt(rig["air.gamma"] * rig["air.gas_constant_j_kg_k"] * rig["air.temperature_k"])
    assert np.all(np.abs(y[t < 0.95 * L / c]) < 1e-2)


def test_front_delay_of_the_papers_line_is_length_over_sound_speed(rig):
    volume = rig["cylinder.cap_dead_volume_m3"] + rig["cylinder.cap_area_m2"] * 0.5 * rig["cylinder.stroke_m"]
    t, y = _core.line_step_response(rig._rig, L, D, 275.8e3 + 101325, volume, 1e3, 0.6)
    fit = fit_foptd(np.asarray(t), np.asarray(y), delay_threshold=0.01)
    c = np.sqrt(rig["air.gamma"] * rig["air.gas_constant_j_kg_k"] * rig["air.temperature_k"])
    assert abs(fit.delay_s - L / c) / (L / c) < 0.05


def test_fig6_runs_on_the_distributed_plant(cli, tmp_path):
    out = tmp_path / "dist"
    assert cli("simulate", "--set", 'line.model="distributed"', "--controller", "smc1", "--profile", "fig6", "--out", out) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["simulated_time_s"] == pytest.approx(67.0)
    df = pd.read_csv(out / "trace.csv")
    # chamber pressures are physics now: they move with the piston and stay within the valve range
    assert df["p1_kpa"].std() > 0.1 and df["p1_kpa"].between(-101.4, 600.0).all()
    # and they are not eq. (5)'s: replaying the same valve commands through the foptd
    # chain would reach the chamber 26.5 ms later, lagged; the finite-volume line differs
    foptd = pneumri.simulate("desai2011", "smc1", "fig6").to_pandas()
    assert (df["p1_kpa"] - foptd["p1_kpa"]).abs().max() > 1.0


def test_distributed_chambers_settle_to_the_valve_pressure():
    rig = pneumri.load_rig("desai2011", {"line.model": "distributed", "piston.initial_position_m": 0.0762})
    prof = pneumri.profiles.step_profile(76.2, 76.2, t_step_s=0.1, end_s=3.0)

    class Hold:
        def update(self, t_s, m):
            return 5000.0  # P1 = Pn + 5 kPa, P2 = Pn - 5 kPa; the piston is driven to the end stop

    tr = pneumri.simulate(rig, Hold(), prof)
    pn = rig["supply.nominal_pa"]
    assert tr["p1"][-1] == pytest.approx(tr["valve1_command"][-1], abs=50.0)
    assert tr["p2"][-1] == pytest.approx(tr["valve2_command"][-1], abs=50.0)
    assert tr["valve1_command"][-1] == pytest.approx(pn + 5000.0, abs=80.0)


@pytest.mark.parametrize("args,fragment", [
    (["--length-m", "0"], "--length-m"),
    (["--diameter-mm", "-3"], "--diameter-mm"),
    (["--cells", "0"], "--cells"),
])
def test_line_response_bad_input(cli, tmp_path, capsys, args, fragment):
    out = tmp_path / "lr"
    assert cli("line-response", *args, "--out", out) == 2
    assert fragment in capsys.readouterr().err
    assert not out.exists()


def test_unstable_time_step_is_refused_before_the_run(cli, tmp_path, capsys):
    out = tmp_path / "run"
    code = cli("simulate", "--set", 'line.model="distributed"', "--set", "line.cells=80", "--set", "simulation.substep_hz=1000", "--set", "control.rate_hz=500", "--out", out)
    assert code == 2
    err = capsys.readouterr().err
    assert "simulation.substep_hz" in err and "80 cells" in err
    assert not out.exists()


def test_line_response_cli_writes_step_and_frequency(cli, tmp_path):
    out = tmp_path / "lin"
    assert cli("line-response", "--model", "linear", "--duration-s", "0.3", "--out", out) == 0
    step = pd.read_csv(out / "step.csv")
    freq = pd.read_csv(out / "frequency.csv")
    assert list(step.columns) == ["t_s", "response"] and list(freq.columns) == ["f_hz", "magnitude", "phase_deg"]
    assert freq["magnitude"].iloc[0] == pytest.approx(1.0, abs=0.02)
    out2 = tmp_path / "dist"
    assert cli("line-response", "--model", "distributed", "--duration-s", "0.3", "--out", out2) == 0
    assert cli("fit-foptd", out2 / "step.csv", "--delay-threshold", "0.01") == 0


def test_step_response_with_the_distributed_line(cli, tmp_path):
    out = tmp_path / "fig2"
    assert cli("step-response", "--component", "valve+line", "--line-model", "distributed", "--out", out) == 0
    df = pd.read_csv(out / "step.csv")
    assert np.all(np.abs(df["response"][df["t_s"] < 0.024]) < 1e-2)
