"""The README as a new user meets it: every command of its command-line block
runs exactly as written (through a shell, from a scratch folder holding a copy
of examples/), exits 0 and writes what the README says; its Python example runs
and its controller meets the paper's 1 mm claim; the example inputs are what
their generator writes; docs/force.md quotes the numbers a run gives.
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
EXAMPLES = REPO / "examples"

#: what the README's "What they write" list promises, per command (files inside --out)
WRITES = {
    "simulate": ["metrics.json", "trace.csv", "plot.png", "rig.toml", "controller.toml"],
    "compare": ["compare.png", "metrics.md", "metrics.csv", "steps.csv"],
    "sweep": ["sweep.csv", "sweep.md", "sweep.png"],
    "step-response": ["step.csv", "step.png"],
    "line-response": ["step.csv", "step.png"],
    "mri report": ["snr_report.csv", "snr_report.md"],
    "identify fit": ["fit.toml", "report.md", "fit.png"],
}


def _generator():
    """examples/make_examples.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_examples", EXAMPLES / "make_examples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def readme_commands() -> list[str]:
    text = README.read_text()
    section = text.split("\n## Command line\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def _argv(line: str) -> list[str]:
    return shlex.split(line, comments=True)


def _opt(argv: list[str], flag: str) -> str | None:
    return argv[argv.index(flag) + 1] if flag in argv else None


def _command(argv: list[str]) -> str:
    return " ".join(argv[1:3]) if argv[1] in ("log", "force", "mri", "identify") else argv[1]


@pytest.fixture(scope="module")
def readme_run(tmp_path_factory):
    """Run the block once, in order (later commands read earlier outputs, as the README implies)."""
    scratch = tmp_path_factory.mktemp("readme")
    shutil.copytree(EXAMPLES, scratch / "examples")
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    results = {}
    for line in readme_commands():
        results[line] = subprocess.run(["bash", "-c", line], cwd=scratch, env=env, capture_output=True, text=True, timeout=600)
    return scratch, results


def _find(results, fragment: str):
    hits = [(line, r) for line, r in results.items() if fragment in line]
    assert len(hits) == 1, f"the README has {len(hits)} commands with {fragment!r}"
    return hits[0]


def test_the_block_names_every_example_input_and_nothing_missing():
    used = {Path(tok) for line in readme_commands() for tok in _argv(line) if tok.startswith("examples/")}
    assert used, "the README's commands use no example input"
    for path in used:
        assert (REPO / path).is_file(), f"README uses {path}, which examples/ lacks"


def test_every_readme_command_exits_0_and_writes_what_the_readme_says(readme_run):
    scratch, results = readme_run
    failed = {line: (r.returncode, r.stderr[-800:]) for line, r in results.items() if r.returncode != 0}
    assert not failed, f"README commands that failed: {failed}"
    for line in results:
        argv = _argv(line)
        assert argv[0] == "pneumri"
        for flag in ("--out", "--log"):
            target = _opt(argv, flag)
            if target is not None:
                assert (scratch / target).exists(), f"{line!r} did not write {target}"
        for name in WRITES.get(_command(argv), []):
            assert (scratch / _opt(argv, "--out") / name).stat().st_size > 0, f"{line!r}: no {name}"
        assert "Traceback" not in results[line].stderr


def test_overrides_and_the_controller_file_are_recorded(readme_run):
    import pneumri

    scratch, results = readme_run
    line, r = _find(results, "piston.mass_kg=0.9")
    out = scratch / _opt(_argv(line), "--out")
    text = (out / "rig.toml").read_text()
    assert "piston.mass_kg=0.9" in text.split("name =")[0], "rig.toml's header must name the override"
    assert pneumri.load_rig(out / "rig.toml")["piston.mass_kg"] == pytest.approx(0.9), "rig.toml must stay a loadable rig"
    assert "SMC II" in r.stdout and "piston.mass_kg=0.9" in r.stdout
    assert json.loads((out / "metrics.json").read_text())["rig_as_used"] == "desai2011 with piston.mass_kg=0.9"

    line, r = _find(results, "examples/my_smc.toml")
    out = scratch / _opt(_argv(line), "--out")
    m = json.loads((out / "metrics.json").read_text())
    assert (m["controller"], m["controller_kind"]) == ("my_smc", "smc1")
    assert "my_smc (SMC I)" in r.stdout
    assert "examples/my_smc.toml" in (out / "controller.toml").read_text().splitlines()[0]
    eps = tomllib.loads((EXAMPLES / "my_smc.toml").read_text())["boundary_layer_m"]
    assert tomllib.loads((out / "controller.toml").read_text())["boundary_layer_m"] == pytest.approx(eps)
    # the CSV profile as written in examples/steps.csv, held --hold-s after the last row
    rows = pd.read_csv(EXAMPLES / "steps.csv")
    assert [s["to_mm"] for s in m["steps"]] == pytest.approx(list(rows["setpoint_mm"]))
    assert m["simulated_time_s"] == pytest.approx(rows["t_s"].iloc[-1] + float(_opt(_argv(line), "--hold-s")))


def test_the_toml_profile_example_is_the_documented_format(readme_run):
    scratch, results = readme_run
    line, _ = _find(results, "examples/staircase.toml")
    doc = tomllib.loads((EXAMPLES / "staircase.toml").read_text())
    m = json.loads((scratch / _opt(_argv(line), "--out") / "metrics.json").read_text())
    assert m["profile"] == doc["name"]
    assert [s["to_mm"] for s in m["steps"]] == pytest.approx([s["setpoint_mm"] for s in doc["step"]])
    assert m["simulated_time_s"] == pytest.approx(doc["end_s"])


def test_the_summary_line_counts_the_steps_that_never_settled(readme_run):
    scratch, results = readme_run
    line, r = _find(results, 'line.model="distributed"')
    steps = json.loads((scratch / _opt(_argv(line), "--out") / "metrics.json").read_text())["steps"]
    unsettled = sum(not s["settled"] for s in steps)
    expect = f"{unsettled} of {len(steps)} steps never settled" if unsettled else f"all {len(steps)} steps settled"
    assert expect in r.stdout
    assert 'line.model="distributed"' in r.stdout


def test_compare_explains_every_claim(readme_run):
    scratch, results = readme_run
    line, _ = _find(results, "pneumri compare")
    md = (scratch / _opt(_argv(line), "--out") / "metrics.md").read_text().splitlines()
    claims = [i for i, l in enumerate(md) if l.startswith("- PASS: ") or l.startswith("- FAIL: ")]
    assert len(claims) >= 13
    for i in claims:
        assert md[i + 1].startswith("  - the claim: Sec. V"), md[i]
        if md[i].startswith("- FAIL"):
            assert md[i + 2].startswith("  - why it fails: ") and re.search(r"\d\.\d{3} mm", md[i + 2]), md[i]


def test_the_force_examples_fit_to_the_noise_they_were_made_with(readme_run):
    scratch, results = readme_run
    SENSOR_NOISE_N = _generator().SENSOR_NOISE_N

    line, _ = _find(results, "force fit")
    fit = tomllib.loads((scratch / _opt(_argv(line), "--out")).read_text())["fit"]
    # with output noise sigma the held-out RMSE of a good fit comes out near sigma (docs/force.md)
    assert 0.7 * SENSOR_NOISE_N < fit["holdout_rmse"] < 1.4 * SENSOR_NOISE_N
    line, _ = _find(results, "force calibrate")
    cal = tomllib.loads((scratch / _opt(_argv(line), "--out")).read_text())["calibration"]
    for axis in ("fx_n", "fy_n", "fz_n"):
        # the hysteresis compensation removes most of what a linear calibration leaves
        assert cal[axis]["holdout_rmse_n"] < 0.3 * cal[axis]["linear_rmse_n"]


def _rayleigh_sd_rel_se(n_pixels: int) -> float:
    """Relative standard error of a Rayleigh sample's SD: sqrt((kurtosis - 1) / (4 n)) = 0.74 / sqrt(n)."""
    return 0.74 / math.sqrt(n_pixels)


def test_the_mri_examples_give_their_true_snr(readme_run):
    MR_SNR = _generator().MR_SNR

    scratch, results = readme_run
    _, r = _find(results, "mri snr")
    res = json.loads(r.stdout)
    tol = 3 * _rayleigh_sd_rel_se(res["noise_pixels"]) + 0.005  # 3 SE of the noise SD, plus the signal mean's
    assert res["snr"] == pytest.approx(MR_SNR["image"], rel=tol)
    line, _ = _find(results, "mri report")
    table = pd.read_csv(scratch / _opt(_argv(line), "--out") / "snr_report.csv").set_index("label")
    for name in ("still", "moving", "scanning"):
        assert table.loc[name, "snr"] == pytest.approx(MR_SNR[name], rel=3 * _rayleigh_sd_rel_se(128 * 20) + 0.005)


def test_examples_are_what_their_generator_writes(tmp_path):
    examples_generator = _generator()
    assert examples_generator.main([str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == sorted(["loading.csv", "calibration.csv", "fig2_step.csv"] + [f"{n}.dcm" for n in examples_generator.MR_SNR])
    for name in written:
        assert (tmp_path / name).read_bytes() == (EXAMPLES / name).read_bytes(), f"examples/{name} differs from what make_examples.py writes"


def test_the_readme_python_example_runs_and_its_controller_meets_the_1mm_claim(tmp_path, monkeypatch):
    text = README.read_text()
    block = re.search(r"\n## Python\n\n```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(block, "README.md (Python)", "exec"), ns)
    assert (tmp_path / "fig6.png").stat().st_size > 10_000
    m = ns["mine"].metrics()
    # Sec. V: a position accuracy better than 1 mm after every step, and the slider comes to rest
    assert all(s.final_error_m < 1e-3 for s in m.steps), [s.final_error_m for s in m.steps]
    assert m.all_settled
    # and it does not bang from end stop to end stop on the way (the stroke is 152.4 mm)
    assert m.max_p2p_oscillation_m < 5e-3


def _doc_number(text: str, key: str) -> tuple[float, str]:
    row = re.search(rf"\| `{key}` \| ([^|]+)\|", text)
    assert row, f"docs/force.md has no row for {key}"
    return float(re.search(r"-?\d+(\.\d+)?", row.group(1)).group(0)), row.group(1)


def test_docs_force_quotes_what_the_insertion_run_gives(readme_run):
    scratch, results = readme_run
    line, _ = _find(results, "--profile insertion")
    m = json.loads((scratch / _opt(_argv(line), "--out") / "metrics.json").read_text())
    text = (REPO / "docs" / "force.md").read_text()
    for key in ("force_rms_error_raw_n", "force_rms_error_compensated_n", "force_error_ratio",
                "position_rms_error_ff_mm", "position_rms_error_no_ff_mm"):
        quoted, cell = _doc_number(text, key)
        decimals = len(cell.split()[0].split(".")[1]) if "." in cell.split()[0] else 0
        assert abs(m[key] - quoted) <= 0.5 * 10**-decimals + 1e-12, f"docs/force.md says {key} = {quoted}, a run gives {m[key]:.4g}"
