"""Figures and the words around them: every plotted sample inside its axes,
axis labels with units, the zoom of Fig. 6's 1 mm step in a panel of its own,
the paper's controller names, provenance in titles, several models and a
measurement on one step-response plot, the sweep figure, the claims'
explanations, `--help` and the settling-time field's one name.

The figures are the ones the CLI really saves: `Figure.savefig` is wrapped to
keep a reference to each figure it writes (the file is still written), and the
tests read the axes' limits and every line's data back from it.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import pneumri
from pneumri.plots import zoom_step
from pneumri.profiles import load_profile

REPO = Path(__file__).resolve().parents[2]


def visible_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def assert_every_sample_inside(fig):
    for ax in visible_axes(fig):
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        assert ax.get_lines(), f"axes {ax.get_title()!r} shows nothing"
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), float)
            y = np.asarray(line.get_ydata(), float)
            ok = np.isfinite(y) & np.isfinite(x)
            where = f"{ax.get_title()!r}, line {line.get_label()!r}"
            assert y0 <= y[ok].min() and y[ok].max() <= y1, f"{where}: y {y[ok].min():.4g}..{y[ok].max():.4g} outside {y0:.4g}..{y1:.4g}"
            if line.get_transform() == ax.transData:  # axhline's x is in axes fractions
                assert x0 <= x[ok].min() and x[ok].max() <= x1, f"{where}: x outside {x0:.4g}..{x1:.4g}"


def assert_labelled_with_units(fig):
    for ax in visible_axes(fig):
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            assert "[" in label and label.endswith("]") or label.startswith("controller"), f"{ax.get_title()!r}: label {label!r} has no unit"


# --- the zoomed step -----------------------------------------------------------------------

def test_the_zoomed_step_is_fig6s_1mm_step_and_a_staircase_has_none(tmp_path):
    # Sec. V: "before the final zero position was set, a 1 mm step command was given at the 50.8 mm location"
    t0, t1, x0, x1 = zoom_step(load_profile("fig6"))
    assert (x0, x1) == pytest.approx((0.0508, 0.0518))
    assert t0 < t1
    # the insertion profile advances in 1 mm steps every 0.5 s: no step response of its own to zoom
    assert zoom_step(load_profile("insertion")) is None
    stairs = tmp_path / "stairs.csv"
    stairs.write_text("t_s,setpoint_mm\n1,20\n2,21\n3,22\n")
    assert zoom_step(load_profile(stairs)) is None
    single = tmp_path / "single.csv"
    single.write_text("t_s,setpoint_mm\n1,20\n4,21\n")
    assert zoom_step(load_profile(single))[2:] == pytest.approx((0.020, 0.021))


def test_compare_figure_shows_all_data_with_the_zoom_in_its_own_panel(cli, tmp_path, saved_figures):
    out = tmp_path / "cmp"
    assert cli("compare", "--controllers", "smc1,smc2", "--out", out) == 0
    fig = saved_figures["compare.png"]
    assert_every_sample_inside(fig)
    assert_labelled_with_units(fig)
    axes = visible_axes(fig)
    assert len(axes) == 4  # per controller: the run and its zoom
    t0, t1, x0, x1 = zoom_step(load_profile("fig6"))
    for name, paper, (main, zoom) in zip(["smc1", "smc2"], ["SMC I", "SMC II"], [axes[0:2], axes[2:4]]):
        assert paper in main.get_title() and "SMC1" not in main.get_title() and "SMC2" not in main.get_title()
        # the zoom covers no data of the run: the two panels do not overlap on the page
        assert not main.get_position().overlaps(zoom.get_position())
        # it shows the 1 mm step, and the whole response after it (the overshoot is not clipped)
        lo, hi = zoom.get_xlim()
        assert lo < t0 < hi
        trace = pd.read_csv(out / name / "trace.csv")
        window = trace[(trace["t_s"] >= t0) & (trace["t_s"] <= hi)]
        assert zoom.get_ylim()[1] >= window["position_mm"].max()
        assert zoom.get_ylim()[0] <= window["position_mm"].min()
        assert "mm" in zoom.get_title()
    # SMC II's overshoot on the 1 mm step (Fig. 6(b) shows cycles of oscillation) is more than the old fixed ±1 mm
    smc2 = pd.read_csv(out / "smc2" / "trace.csv")
    peak = smc2[(smc2["t_s"] >= t0) & (smc2["t_s"] <= t1)]["position_mm"].max()
    assert axes[3].get_ylim()[1] >= peak


def test_insertion_plot_has_no_zoom_and_shows_all_data(cli, tmp_path, saved_figures):
    assert cli("simulate", "--profile", "insertion", "--out", tmp_path / "needle") == 0
    plot = saved_figures["plot.png"]
    assert len(visible_axes(plot)) == 1
    assert_every_sample_inside(plot)
    assert_labelled_with_units(plot)
    insertion = saved_figures["insertion.png"]
    assert_every_sample_inside(insertion)
    assert all("[" in ax.get_ylabel() for ax in visible_axes(insertion))


# --- names and provenance ------------------------------------------------------------------

def test_titles_name_the_controller_file_and_every_override(tmp_path):
    from pneumri.controllers import load_controller

    rig = pneumri.load_rig("desai2011", {"piston.mass_kg": 0.9}).with_overrides(['line.model="distributed"'])
    assert rig.label == 'desai2011 with piston.mass_kg=0.9, line.model="distributed"'
    ctrl = load_controller(REPO / "examples" / "my_smc.toml")
    assert (ctrl.name, ctrl.kind) == ("my_smc", "smc1")
    prof = tmp_path / "p.csv"
    prof.write_text("t_s,setpoint_mm\n0.5,10\n")
    trace = pneumri.simulate(rig, ctrl, load_profile(prof, 2.0))
    title = trace.plot().axes[0].get_title()
    assert "my_smc (SMC I)" in title and "piston.mass_kg=0.9" in title and "distributed" in title
    assert pneumri.simulate(rig.with_overrides({}), "smc3", "fig6").controller_label == "SMC III"


def test_rig_toml_records_base_and_overrides_and_still_loads(cli, tmp_path):
    out = tmp_path / "run"
    prof = tmp_path / "p.csv"
    prof.write_text("t_s,setpoint_mm\n0.5,10\n")
    assert cli("simulate", "--set", "piston.mass_kg=0.9", "--set", 'line.model="distributed"', "--profile", prof, "--hold-s", "1", "--out", out) == 0
    text = (out / "rig.toml").read_text()
    header = text.split("\nname =")[0]
    assert "desai2011" in header and "piston.mass_kg=0.9" in header and 'line.model="distributed"' in header
    again = pneumri.load_rig(out / "rig.toml")
    assert again["piston.mass_kg"] == pytest.approx(0.9) and again["line.model"] == "distributed"


# --- step responses ------------------------------------------------------------------------

def _eq5(t):
    """Eq. (5) of the paper: (0.25 s + 32)/(s + 32) e^(-0.0265 s), its unit step response."""
    t = np.asarray(t)
    return np.where(t < 0.0265, 0.0, 1 - 0.75 * np.exp(-32 * (t - 0.0265)))


def test_step_response_draws_several_models_and_a_measurement(cli, tmp_path, saved_figures):
    measured = tmp_path / "measured.csv"
    t = np.linspace(0, 0.5, 101)  # longer than the models' 0.3 s: the axes must widen to hold it
    pd.DataFrame({"t_s": t, "response": _eq5(t) + 0.05}).to_csv(measured, index=False)
    out = tmp_path / "fig2"
    assert cli("step-response", "--component", "line", "--line-model", "foptd", "--measured", measured, "--out", out) == 0
    fig = saved_figures["step.png"]
    assert_every_sample_inside(fig)
    assert_labelled_with_units(fig)
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert len(labels) == 2 and "measured" in labels[1]
    note = " ".join(txt.get_text() for txt in fig.texts)
    assert "tau = 26.5 ms" in note and "p = 32" in note and "g = 0.25" in note

    out2 = tmp_path / "both"
    assert cli("step-response", "--line-model", "foptd,distributed", "--out", out2) == 0
    fig = saved_figures["step.png"]
    assert_every_sample_inside(fig)
    assert len(fig.axes[0].get_lines()) == 2
    note = " ".join(txt.get_text() for txt in fig.texts)
    assert "quarter-wave" in note and "docs/line-model.md" in note
    df = pd.read_csv(out2 / "step.csv")
    assert {"response_foptd", "response_distributed"} <= set(df.columns)
    # eq. (5) does not overshoot; the bare 9 m line into the chamber rings (docs/line-model.md: peak ≈ 1.6-1.7)
    assert df["response_foptd"].max() <= 1.0 + 1e-9 and df["response_distributed"].max() > 1.3
    # repeated flags mean the same as the comma list; the old single-value form still works
    out3 = tmp_path / "repeated"
    assert cli("step-response", "--line-model", "foptd", "--line-model", "distributed", "--out", out3) == 0
    pd.testing.assert_frame_equal(pd.read_csv(out3 / "step.csv"), df)


@pytest.mark.parametrize("content,fragment", [
    ("t,y\n0,0\n1,1\n", "t_s"),
    ("t_s,response\n0,0\n1,abc\n", "finite"),
])
def test_a_bad_measured_csv_is_an_input_error(cli, tmp_path, capsys, content, fragment):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    assert cli("step-response", "--measured", bad, "--out", tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert "--measured" in err and fragment in err
    assert not (tmp_path / "out").exists()


def test_line_response_defaults_to_the_rigs_nominal_pressure(cli, tmp_path, saved_figures):
    rig = pneumri.load_rig("desai2011")
    nominal_kpa_abs = (rig["supply.nominal_pa"] + rig["supply.atmospheric_pa"]) / 1e3  # gauge nominal + atmosphere
    common = ["line-response", "--model", "linear", "--duration-s", "0.2"]
    assert cli(*common, "--out", tmp_path / "default") == 0
    assert cli(*common, "--mean-pressure-kpa-abs", nominal_kpa_abs, "--out", tmp_path / "nominal") == 0
    assert cli(*common, "--mean-pressure-kpa-abs", 101.325, "--out", tmp_path / "atm") == 0
    default = pd.read_csv(tmp_path / "default" / "step.csv")
    pd.testing.assert_frame_equal(default, pd.read_csv(tmp_path / "nominal" / "step.csv"))
    assert not np.allclose(default["response"], pd.read_csv(tmp_path / "atm" / "step.csv")["response"])
    assert cli("line-response", "--model", "linear,foptd,distributed", "--duration-s", "0.2", "--out", tmp_path / "all") == 0
    fig = saved_figures["step.png"]
    assert len(fig.axes[0].get_lines()) == 3
    assert_every_sample_inside(fig)


# --- sweep: the CDF figure, tests/python/test_sweep.py ---------------------------------------


# --- claims and messages -------------------------------------------------------------------

def _result(p2p_mm: float, final_mm: float = 0.2, settled: bool = True) -> dict:
    step = {"from_mm": 50.8, "to_mm": 51.8, "final_error_mm": final_mm, "p2p_oscillation_mm": p2p_mm, "settled": settled}
    return {"steps": [step], "max_p2p_oscillation_mm": p2p_mm, "all_settled": settled}


def test_a_failed_claim_says_what_the_claim_is_and_which_numbers_break_it():
    from pneumri.claims import claims

    rows = {r[0]: r for r in claims({"smc1": _result(1.65), "smc2": _result(2.77), "smc3": _result(1.27, final_mm=1.2, settled=False)})}
    best = rows["SMC I has the smallest oscillation of the three"]
    assert best[1] is False and best[3].startswith("Sec. V")
    assert "1.650" in best[4] and "1.270" in best[4] and "SMC III" in best[4]
    err = rows["SMC III: final error < 1 mm at every step"]
    assert err[1] is False and "1.200 mm" in err[4] and "50.8 → 51.8" in err[4]
    rest = rows["SMC III: every step comes to rest"]
    assert rest[1] is False and "50.8 → 51.8" in rest[4]
    ok = {r[0]: r for r in claims({"smc1": _result(1.0), "smc2": _result(2.0), "smc3": _result(3.0)})}
    assert ok["SMC I has the smallest oscillation of the three"][1] is True
    assert all(r[4] == "" for r in ok.values() if r[1])


def test_settling_time_has_one_name_and_a_deprecated_alias():
    m = pneumri.simulate("desai2011", "smc1", "fig6").metrics()
    step = m.steps[0]
    assert step.to_dict()["settling_time_0p1mm_s"] == step.settling_time_0p1mm_s
    with pytest.warns(DeprecationWarning, match="settling_time_0p1mm_s"):
        assert step.settling_time_fine_s == step.settling_time_0p1mm_s
    # a band ten times narrower cannot be entered for good earlier than the ±1 mm one
    for s in m.steps:
        if s.settling_time_0p1mm_s is not None and s.settling_time_s is not None:
            assert s.settling_time_0p1mm_s >= s.settling_time_s


def _walk(parser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, path + (name,))
        elif not isinstance(action, argparse._HelpAction):
            yield path, action


def test_every_option_has_help_that_shows_its_default():
    from pneumri.cli import build_parser

    missing = []
    for path, action in _walk(build_parser()):
        name = f"{' '.join(path)} {'/'.join(action.option_strings) or action.dest}"
        text = action.help or ""
        if not text.strip():
            missing.append(f"{name}: no help")
        elif (action.option_strings and not action.required
              and action.default not in (None, False, [], argparse.SUPPRESS) and "default" not in text.lower()):
            missing.append(f"{name}: default {action.default!r} not shown")
    assert not missing, missing
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    profile = next(a for a in run._actions if "--profile" in a.option_strings)
    assert "insertion" in profile.help
