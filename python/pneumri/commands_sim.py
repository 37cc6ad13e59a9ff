"""CLI commands of the simulator: simulate, compare, step-response."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from pneumri._output import add_overwrite_flag


def _add_rig_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", default="desai2011", help="built-in rig name or rig TOML file (default: desai2011)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a rig value, e.g. --set piston.mass_kg=0.8 (repeatable)")


def _add_profile_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="fig6", help="fig6, insertion, or a profile file: CSV (t_s,setpoint_mm) or TOML")
    p.add_argument("--hold-s", type=float, default=10.0, help="for a CSV profile: hold after the last row [s] (default 10)")


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a controller on a rig over a profile")
    _add_rig_args(p)
    p.add_argument("--controller", default="smc1", help="smc1, smc2, smc3, pid, or a controller TOML file")
    p.add_argument("--controller-set", dest="controller_overrides", action="append", default=[], metavar="KEY=VALUE", help="override a controller parameter (repeatable)")
    _add_profile_args(p)
    p.add_argument("--tissue", choices=["auto", "on", "off"], default="auto", help="the rig's [tissue] phantom in front of the needle: auto = on for --profile insertion (default)")
    p.add_argument("--no-hysteresis-compensation", dest="compensate_hysteresis", action="store_false", help="give the controller the raw force-sensor reading instead of the one compensated with the exact hysteresis inverse")
    p.add_argument("--out", required=True, help="output directory (metrics.json, trace.csv, plot.png; with tissue also insertion.png, trace_no_ff.csv)")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("compare", help="SMC I, II, III and PID side by side against the paper's claims")
    _add_rig_args(p)
    _add_profile_args(p)
    p.add_argument("--controllers", default="smc1,smc2,smc3,pid", help="comma-separated controllers (default smc1,smc2,smc3,pid)")
    p.add_argument("--out", required=True, help="output directory")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("sweep", help="robustness: controller defaults on rigs with mass, delay and friction perturbed")
    _add_rig_args(p)
    _add_profile_args(p)
    p.add_argument("--controllers", default="smc1,smc2,smc3", help="comma-separated controllers (default smc1,smc2,smc3)")
    p.add_argument("--spread", type=float, default=0.4, help="perturbation range: factors in [1 - spread, 1 + spread] (default 0.4)")
    p.add_argument("--random", type=int, default=12, help="random interior points besides the nominal rig and the 8 corners (default 12)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory (sweep.csv, sweep.md)")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("step-response", help="model step responses of the valve and line (Fig. 2)")
    _add_rig_args(p)
    p.add_argument("--component", choices=["valve", "line", "valve+line"], default="valve+line")
    p.add_argument("--line-model", choices=["foptd", "distributed"], default="foptd", help="line model for valve+line (default foptd)")
    p.add_argument("--duration-s", type=float, default=0.3)
    p.add_argument("--dt-s", type=float, default=1e-4)
    p.add_argument("--out", required=True, help="output directory (step.csv, step.png)")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_step_response)


def _check_profile_flags(args) -> None:
    """The flags every profile-running command shares (limits: docs/limits.md)."""
    from pneumri import _checks

    _checks.finite("--hold-s", args.hold_s, 0.0, _checks.HOLD_S_MAX, lo_open=True, unit="s")


def _controller_names(text: str) -> list[str]:
    """`--controllers a,b,...`: at least one, no repeats (each gets its own output directory)."""
    from pneumri.errors import InputError

    names = [n.strip() for n in text.split(",")]
    if not text.strip() or any(not n for n in names):
        raise InputError(f"--controllers: got {text!r}; allowed: a comma-separated list of controllers (smc1, smc2, smc3, pid or TOML files), no empty entries")
    seen = set()
    for n in names:
        label = _run_label(n)
        if label in seen:
            raise InputError(f"--controllers: got {text!r}, which names {label!r} twice; allowed: each controller once")
        seen.add(label)
    return names


def _run_label(name: str) -> str:
    """The output sub-directory of one controller: its name, or a file's stem."""
    return Path(name).stem if ("/" in name or name.endswith(".toml")) else name


def _write_run(out: Path, trace, metrics_extra: dict) -> dict:
    metrics = trace.metrics()
    doc = {
        "controller": trace.controller,
        "rig": trace.rig,
        "profile": trace.profile.name,
        "simulated_time_s": trace.simulated_time_s,
        "wall_time_s": trace.wall_time_s,
        **metrics_extra,
        **metrics.to_dict(),
    }
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    trace.to_csv(out / "trace.csv")
    return doc


def cmd_simulate(args) -> int:
    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.controllers import load_controller
    from pneumri.profiles import load_profile
    from pneumri.rig import load_rig
    from pneumri.simulation import simulate

    from pneumri.simulation import tissue_active

    check_output_dir(args.out, args.overwrite)
    _check_profile_flags(args)
    rig = load_rig(args.rig, args.overrides)
    profile = load_profile(args.profile, args.hold_s)
    controller = load_controller(args.controller, args.controller_overrides)
    tissue = {"auto": None, "on": True, "off": False}[args.tissue]
    with_tissue = tissue_active(profile, tissue)
    trace = simulate(rig, controller, profile, tissue=with_tissue, compensate_hysteresis=args.compensate_hysteresis)
    extra: dict = {}
    insertion = None
    if with_tissue:
        insertion = _insertion_runs(rig, controller, profile, trace, args.compensate_hysteresis)
        extra = {"tissue": True, "hysteresis_compensation": args.compensate_hysteresis, **insertion["metrics"]}
    with atomic_output_dir(args.out, args.overwrite) as out:
        doc = _write_run(out, trace, extra)
        (out / "rig.toml").write_text(rig.to_toml())
        (out / "controller.toml").write_text(controller.to_toml())
        trace.plot(out / "plot.png", title=f"{controller.kind.upper()} on {rig.name}, profile {profile.name}")
        if insertion is not None:
            from pneumri.plots import plot_insertion

            insertion["other"].to_csv(out / insertion["other_csv"])
            plot_insertion(insertion["ff"], insertion["no_ff"], insertion["compensated"], out / "insertion.png",
                           window=insertion["metrics"]["insertion_window_s"], title=f"{controller.kind.upper()} on {rig.name}, profile {profile.name}")
    print(f"{controller.kind} on {rig.name}, {profile.name}: max final error {doc['max_final_error_mm']:.3f} mm, "
          f"max p2p {_fmt(doc['max_p2p_oscillation_mm'])} mm, {trace.simulated_time_s:.1f} s simulated in {trace.wall_time_s:.3f} s -> {args.out}")
    if insertion is not None:
        m = insertion["metrics"]
        print(f"needle insertion: force RMS error raw {m['force_rms_error_raw_n']:.4f} N, compensated {m['force_rms_error_compensated_n']:.4f} N; "
              f"position RMS error with force feed-forward {m['position_rms_error_ff_mm']:.3f} mm, without {m['position_rms_error_no_ff_mm']:.3f} mm -> insertion.png")
    return 0


def _insertion_runs(rig, controller, profile, trace, compensate_hysteresis: bool) -> dict:
    """The companion run with the opposite force feed-forward setting and the insertion metrics."""
    from pneumri.insertion import compensated_force, insertion_metrics
    from pneumri.simulation import simulate

    ff_on = bool(controller.params.get("force_feedforward", True))
    other_cfg = controller.with_overrides({"force_feedforward": not ff_on})
    other = simulate(rig, other_cfg, profile, tissue=True, compensate_hysteresis=compensate_hysteresis)
    ff, no_ff = (trace, other) if ff_on else (other, trace)
    compensated = compensated_force(ff, rig, compensate_hysteresis)
    return {
        "ff": ff,
        "no_ff": no_ff,
        "other": other,
        "other_csv": "trace_no_ff.csv" if ff_on else "trace_ff.csv",
        "compensated": compensated,
        "metrics": insertion_metrics(ff, no_ff, compensated),
    }


def _fmt(x) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


#: the paper's claims (Sec. V) checked by `compare`: (controller, what, limit [mm])
P2P_LIMIT_MM = {"smc1": 2.5, "smc2": 5.0, "smc3": 5.0}
FINAL_ERROR_LIMIT_MM = 1.0


def claims(results: dict) -> list[tuple[str, bool, str]]:
    """The paper's claims against compare results {controller: metrics dict}:
    (claim, passed, measured)."""
    rows = []
    for name, limit in P2P_LIMIT_MM.items():
        m = results.get(name)
        if m is None:
            continue
        errs = [s["final_error_mm"] for s in m["steps"]]
        rows.append((f"{name.upper()}: final error < {FINAL_ERROR_LIMIT_MM:g} mm at every step", max(errs) < FINAL_ERROR_LIMIT_MM, f"max {max(errs):.3f} mm"))
        p2p = m["max_p2p_oscillation_mm"]
        ok = p2p is not None and p2p < limit
        rows.append((f"{name.upper()}: peak-to-peak oscillation before settling < {limit:g} mm", ok, f"max {_fmt(p2p)} mm"))
        rows.append((f"{name.upper()}: every step comes to rest", m["all_settled"], f"{sum(s['settled'] for s in m['steps'])}/{len(m['steps'])} steps"))
        small = [s for s in m["steps"] if 0.5 <= abs(s["to_mm"] - s["from_mm"]) <= 2.0]
        if small:
            e = small[0]["final_error_mm"]
            rows.append((f"{name.upper()}: the 1 mm step is reached within 1 mm", e < 1.0, f"error {e:.3f} mm"))
    if all(n in results for n in P2P_LIMIT_MM):
        p = {n: results[n]["max_p2p_oscillation_mm"] for n in P2P_LIMIT_MM}
        best = p["smc1"] is not None and all(v is None or p["smc1"] <= v for v in p.values())
        rows.append(("SMC I has the smallest oscillation of the three", best, ", ".join(f"{k} {_fmt(v)}" for k, v in p.items())))
    return rows


def cmd_compare(args) -> int:
    import pandas as pd
    from tqdm import tqdm

    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.controllers import load_controller
    from pneumri.plots import plot_tracking
    from pneumri.profiles import load_profile
    from pneumri.rig import load_rig
    from pneumri.simulation import simulate

    check_output_dir(args.out, args.overwrite)
    _check_profile_flags(args)
    names = _controller_names(args.controllers)
    rig = load_rig(args.rig, args.overrides)
    profile = load_profile(args.profile, args.hold_s)
    controllers = [load_controller(n) for n in names]
    traces = []
    for c in tqdm(controllers, desc="simulating", unit="controller", disable=None):
        traces.append(simulate(rig, c, profile))
    results = {}
    rows = []
    with atomic_output_dir(args.out, args.overwrite) as out:
        for name, tr in zip(names, traces):
            m = tr.metrics().to_dict()
            results[_run_label(name)] = m  # by label: two files of one kind stay apart
            run_dir = out / _run_label(name)
            run_dir.mkdir()
            _write_run(run_dir, tr, {})
            for s in m["steps"]:
                rows.append({"controller": _run_label(name), **s})
        steps = pd.DataFrame(rows)
        steps.to_csv(out / "steps.csv", index=False, float_format="%.4f")
        summary = pd.DataFrame([
            {
                "controller": n,
                "max_final_error_mm": results[n]["max_final_error_mm"],
                "max_p2p_oscillation_mm": results[n]["max_p2p_oscillation_mm"],
                "all_settled": results[n]["all_settled"],
                "paper_p2p_claim_mm": P2P_LIMIT_MM.get(n),
                "paper_final_error_claim_mm": FINAL_ERROR_LIMIT_MM if n in P2P_LIMIT_MM else None,
            }
            for n in results
        ])
        summary.to_csv(out / "metrics.csv", index=False, float_format="%.4f")
        checks = claims(results)
        md = [f"# Controller comparison on `{rig.name}`, profile `{profile.name}`", "",
              "| controller | max final error [mm] | max p2p oscillation [mm] | all settled | paper: p2p < [mm] | paper: error < [mm] |",
              "|---|---|---|---|---|---|"]
        for _, r in summary.iterrows():
            claim_p2p = "" if pd.isna(r["paper_p2p_claim_mm"]) else f"{r['paper_p2p_claim_mm']:g}"
            claim_err = "" if pd.isna(r["paper_final_error_claim_mm"]) else f"{r['paper_final_error_claim_mm']:g}"
            md.append(f"| {r['controller']} | {r['max_final_error_mm']:.3f} | {_fmt(r['max_p2p_oscillation_mm'])} | {r['all_settled']} | {claim_p2p} | {claim_err} |")
        md += ["", "## Per step", "", "| controller | step [mm] | final error [mm] | overshoot [mm] | p2p [mm] | settling ±1 mm [s] | settled |", "|---|---|---|---|---|---|---|"]
        for r in rows:
            md.append(f"| {r['controller']} | {r['from_mm']:.1f} → {r['to_mm']:.1f} | {r['final_error_mm']:.3f} | {r['overshoot_mm']:.3f} | {_fmt(r['p2p_oscillation_mm'])} | {_fmt(r['settling_time_s'])} | {r['settled']} |")
        md += ["", "## The paper's claims (Sec. V)", ""]
        for claim, ok, measured in checks:
            md.append(f"- {'PASS' if ok else 'FAIL'}: {claim} ({measured})")
        (out / "metrics.md").write_text("\n".join(md) + "\n")
        plot_tracking(traces, out / "compare.png")
    print("\n".join(md[2 : 4 + len(summary)]))
    print()
    for claim, ok, measured in checks:
        print(f"{'PASS' if ok else 'FAIL'}: {claim} ({measured})")
    print(f"-> {args.out}/compare.png, metrics.md, metrics.csv, steps.csv")
    return 0


def cmd_sweep(args) -> int:
    import pandas as pd
    from tqdm import tqdm

    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.controllers import load_controller
    from pneumri.profiles import load_profile
    from pneumri.rig import load_rig
    from pneumri.sweep import run_sweep

    from pneumri import _checks

    check_output_dir(args.out, args.overwrite)
    _check_profile_flags(args)
    _checks.integer("--random", args.random, 0, _checks.SWEEP_RANDOM_MAX)
    _checks.integer("--seed", args.seed, 0, _checks.SEED_MAX)
    names = _controller_names(args.controllers)
    rig = load_rig(args.rig, args.overrides)
    profile = load_profile(args.profile, args.hold_s)
    for n in names:
        load_controller(n)  # fail on a bad name before any work
    frames = []
    for n in tqdm(names, desc="sweeping", unit="controller", disable=None):
        df = run_sweep(rig, n, profile, args.spread, args.random, args.seed)
        df.insert(0, "controller", n)
        frames.append(df)
    table = pd.concat(frames, ignore_index=True)
    lines = [f"# Robustness sweep on `{rig.name}`, profile `{profile.name}`, factors in [{1 - args.spread:g}, {1 + args.spread:g}]", "",
             "The controller is built for the nominal rig; mass, line delay and friction (eq. 9, all terms) are scaled.", "",
             "| controller | nominal within 1 mm | corners within 1 mm | random within 1 mm | all steps at rest (all cases) |",
             "|---|---|---|---|---|"]
    for n, g in table.groupby("controller", sort=False):
        def frac(kind):
            sel = g[g["case"] == kind]
            return f"{int(sel['within_1mm'].sum())}/{len(sel)}" if len(sel) else "-"
        lines.append(f"| {n} | {frac('nominal')} | {frac('corner')} | {frac('random')} | {int(g['all_settled'].sum())}/{len(g)} |")
    with atomic_output_dir(args.out, args.overwrite) as out:
        table.to_csv(out / "sweep.csv", index=False, float_format="%.4f")
        cols = list(table.columns)
        rows = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        rows += ["| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r) + " |" for r in table.itertuples(index=False)]
        (out / "sweep.md").write_text("\n".join(lines + ["", "## Cases", ""] + rows) + "\n")
    print("\n".join(lines[4:]))
    print(f"-> {args.out}/sweep.csv, sweep.md")
    return 0


def cmd_step_response(args) -> int:
    import numpy as np
    import pandas as pd

    from pneumri import _core
    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.errors import InputError
    from pneumri.plots import plot_step_responses
    from pneumri.rig import load_rig

    from pneumri import _checks

    check_output_dir(args.out, args.overwrite)
    duration = _checks.finite("--duration-s", args.duration_s, 0.0, _checks.RESPONSE_DURATION_S_MAX, lo_open=True, unit="s")
    _checks.finite("--dt-s", args.dt_s, _checks.DT_S_MIN, duration, unit="s")
    if duration / args.dt_s > _checks.RESPONSE_SAMPLES_MAX:
        raise InputError(f"--dt-s: got {args.dt_s:g} s for --duration-s {duration:g} s, {duration / args.dt_s:.3g} samples; "
                         f"allowed: at most {_checks.RESPONSE_SAMPLES_MAX} samples (--dt-s >= {duration / _checks.RESPONSE_SAMPLES_MAX:g} s)")
    rig = load_rig(args.rig, args.overrides)
    t, y = _core.step_response(rig._rig, args.component, args.duration_s, args.dt_s)
    curves = [(f"{args.component} (eq. {'1' if args.component == 'valve' else '5' if args.component == 'line' else '1 + 5'})", np.asarray(t), np.asarray(y))]
    if args.line_model == "distributed":
        if args.component != "valve+line":
            raise InputError(f"--line-model distributed: got --component {args.component}; allowed: valve+line")
        from pneumri.line.cli import distributed_valve_line_step

        td, yd = distributed_valve_line_step(rig, args.duration_s, args.dt_s)
        curves.insert(0, ("valve + distributed line", td, yd))
    with atomic_output_dir(args.out, args.overwrite) as out:
        label, tt, yy = curves[0]
        pd.DataFrame({"t_s": tt, "response": yy}).to_csv(out / "step.csv", index=False, float_format="%.9g")
        plot_step_responses(curves, out / "step.png", title=f"{args.component} step response, {rig.name}")
    print(f"{args.component}: response at {args.duration_s} s = {curves[0][2][-1]:.4f} -> {args.out}/step.csv, step.png")
    return 0
