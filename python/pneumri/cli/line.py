"""CLI commands of the line models: line-response and fit-foptd (the responses
themselves: `pneumri.line`, `pneumri.line.steps`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pneumri._output import add_overwrite_flag


def register(sub) -> None:
    p = sub.add_parser("line-response", help="closed-end pressure step response of a transmission line")
    p.add_argument("--model", action="append", metavar="MODEL[,MODEL...]",
                   help="one or more of distributed (finite volumes), linear (Iberall/Nichols theory), foptd (eq. 5 of the rig), "
                        "comma-separated or repeated, all on one plot; the first is step.csv's response column (default: distributed)")
    p.add_argument("--rig", default="desai2011", help="rig for gas properties, cells, the nominal pressure and the foptd model (default: desai2011)")
    p.add_argument("--length-m", type=float, default=9.0, help="line length [m] (default: 9, the paper's)")
    p.add_argument("--diameter-mm", type=float, default=3.175, help="line inner diameter [mm] (default: 3.175, the paper's 1/8 in)")
    p.add_argument("--mean-pressure-kpa-abs", type=float, default=None,
                   help="mean (operating) pressure [kPa abs] (default: the rig's nominal chamber pressure, 377 kPa abs for desai2011)")
    p.add_argument("--end-volume-cm3", type=float, default=20.0, help="closed end volume [cm3] (default: 20, about a chamber at mid-stroke)")
    p.add_argument("--step-kpa", type=float, default=1.0, help="inlet pressure step [kPa] (default: 1, small enough to stay linear)")
    p.add_argument("--duration-s", type=float, default=0.6, help="simulated time [s] (default: 0.6)")
    p.add_argument("--cells", type=int, default=None, help="finite volumes per line (default: the rig's line.cells)")
    p.add_argument("--measured", metavar="FILE.csv", help="measured response to overlay: CSV with columns t_s, response (normalized to the step)")
    p.add_argument("--out", required=True, help="output directory (step.csv, step.png; frequency.csv with linear)")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_line_response)

    p = sub.add_parser("fit-foptd", help="fit eq. (5)'s form (g s + p)/(s + p) e^(-tau s) to a step response CSV")
    p.add_argument("csv", help="CSV with columns t_s, response (normalized to the step), e.g. a step.csv of line-response")
    p.add_argument("--delay-threshold", type=float, default=None,
                   help="take the delay as the front's arrival at this fraction of the step (e.g. 0.01) instead of the least-squares delay (default: least squares)")
    p.set_defaults(func=cmd_fit_foptd)



def parse_models(values: list[str] | None, allowed: list[str], default: str, flag: str) -> list[str]:
    """Models from repeated and/or comma-separated flags (``--model foptd,linear``
    or ``--model foptd --model linear``), in order, without repeats."""
    from pneumri.errors import InputError

    names = [n.strip() for v in (values or [default]) for n in v.split(",") if n.strip()]
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise InputError(f"{flag}: got {', '.join(bad) or repr(values)}; allowed: one or more of {', '.join(allowed)} (comma-separated or repeated)")
    return list(dict.fromkeys(names))


def read_measured(path: str | None):
    """A measured step response to overlay: CSV with columns t_s and response
    (normalized to the step), e.g. from a rig or `fit-foptd`'s input. (t, y) or None."""
    if path is None:
        return None
    import pandas as pd

    from pneumri.errors import InputError

    p = Path(path)
    if not p.is_file():
        raise InputError(f"--measured: got {path!r}; allowed: an existing CSV file with columns t_s, response")
    try:
        df = pd.read_csv(p)
    except Exception as exc:  # a CSV pandas cannot parse is bad input, not a crash
        raise InputError(f"--measured: {path} is not a readable CSV ({exc}); allowed: a CSV with columns t_s, response") from None
    missing = [c for c in ("t_s", "response") if c not in df.columns]
    if missing:
        raise InputError(f"--measured: {path} lacks column(s) {', '.join(missing)}; allowed: columns t_s, response")
    t = pd.to_numeric(df["t_s"], errors="coerce").to_numpy(float)
    y = pd.to_numeric(df["response"], errors="coerce").to_numpy(float)
    if len(t) < 2 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise InputError(f"--measured: {path} needs at least 2 rows of finite numbers in t_s and response")
    return t, y


def eq5_note(rig) -> str:
    """The paper's eq. (5) with the rig's values, for a figure."""
    return (f"eq. (5): P_out/P_in = (g s + p)/(s + p) e^(-tau s), tau = {rig['line.delay_s'] * 1e3:.1f} ms, "
            f"p = {rig['line.pole_rad_s']:g} rad/s, g = {rig['line.hf_gain']:g} (rig line.delay_s, line.pole_rad_s, line.hf_gain)")


def ringing_note(rig, length_m: float, peak: float | None = None) -> str:
    """Why the distributed (and linear) models overshoot where eq. (5) does not;
    `peak` is the overshooting model's largest normalized response."""
    c0 = math.sqrt(rig["air.gamma"] * rig["air.gas_constant_j_kg_k"] * rig["air.temperature_k"])
    how = f" (peak {peak:.2f} x the step)" if peak is not None and peak > 1.0 else ""
    return (f"The distributed model overshoots eq. (5){how}: a bare {length_m:g} m line closed by a small volume rings at its "
            f"quarter-wave frequency c0/4L = {c0 / (4 * length_m):.1f} Hz; the paper's measured line was far better damped "
            "(valve, fittings, tube compliance are not modelled). See docs/line-model.md.")


def step_table(curves):
    """step.csv: `t_s` and `response` of the first model; with several models also one
    `response_MODEL` column each, interpolated on the first's times.
    `curves`: (model, label, t, y) per model."""
    import numpy as np
    import pandas as pd

    t0 = curves[0][2]
    table = {"t_s": t0, "response": curves[0][3]}
    for model, _label, t, y in (curves if len(curves) > 1 else []):
        table[f"response_{model}"] = np.interp(t0, t, y)
    return pd.DataFrame(table)


LINE_MODELS = ["distributed", "linear", "foptd"]


def cmd_line_response(args) -> int:
    import pandas as pd

    from pneumri import _core
    from pneumri import _checks
    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.errors import InputError
    from pneumri.line.steps import nominal_abs_pa
    from pneumri.plots import plot_step_responses
    from pneumri.rig import load_rig

    check_output_dir(args.out, args.overwrite)
    models = parse_models(args.model, LINE_MODELS, "distributed", "--model")
    length = _checks.finite("--length-m", args.length_m, 0.0, _checks.LINE_LENGTH_M_MAX, lo_open=True, unit="m")
    diameter = _checks.finite("--diameter-mm", args.diameter_mm, *_checks.LINE_DIAMETER_MM, unit="mm") * 1e-3
    volume = _checks.finite("--end-volume-cm3", args.end_volume_cm3, 0.0, _checks.END_VOLUME_CM3_MAX, lo_open=True, unit="cm3") * 1e-6
    duration = _checks.finite("--duration-s", args.duration_s, 0.0, _checks.RESPONSE_DURATION_S_MAX, lo_open=True, unit="s")
    if args.cells is not None:
        _checks.integer("--cells", args.cells, 2, _checks.CELLS_MAX)
    measured = read_measured(args.measured)
    rig = load_rig(args.rig)
    if args.mean_pressure_kpa_abs is None:
        mean = nominal_abs_pa(rig)
    else:
        mean = _checks.finite("--mean-pressure-kpa-abs", args.mean_pressure_kpa_abs, *_checks.MEAN_PRESSURE_KPA_ABS, unit="kPa") * 1e3
    # the absolute pressure after the step must stay positive: at most -90 % of the mean
    step_kpa = _checks.finite("--step-kpa", args.step_kpa, -0.9 * mean / 1e3, _checks.STEP_KPA_MAX, unit="kPa")
    if step_kpa == 0.0:
        raise InputError("--step-kpa: got 0; allowed: a non-zero step (the response is normalized to it)")
    step = step_kpa * 1e3
    if "distributed" in models:
        cells = args.cells or rig["line.cells"]
        # the finite-volume line steps at the plant rate or finer where the cells are short (CFL)
        dt = min(1.0 / rig["simulation.substep_hz"], _core.line_time_step_limit(rig._rig, length_m=length, diameter_m=diameter, cells=cells))
        work = cells * duration / dt
        if work > _checks.LINE_CELL_STEPS_MAX:
            raise InputError(f"--duration-s/--cells: got {duration:g} s with {cells} cells in steps of {dt:.3g} s, "
                             f"{work:.3g} cell steps; allowed: at most {_checks.LINE_CELL_STEPS_MAX:.0e} (shorten --duration-s or use fewer --cells)")
    freq = None
    curves = []
    for model in models:
        if model == "distributed":
            t, y = _core.line_step_response(rig._rig, length, diameter, mean, volume, step, duration, cells=args.cells)
            t, y = np.asarray(t), np.asarray(y)
            label = f"distributed ({args.cells or rig['line.cells']} cells)"
        elif model == "linear":
            from pneumri.line.linear import frequency_response, step_response
            from pneumri.line.steps import gas_of

            gas = gas_of(rig)
            t = np.linspace(0.0, duration, int(round(duration / 1e-4)) + 1)
            y = np.real(step_response(t, length, diameter, mean, volume, gas))
            f = np.linspace(0.1, 50.0, 500)
            mag, phase = frequency_response(f, length, diameter, mean, volume, gas)
            freq = pd.DataFrame({"f_hz": f, "magnitude": mag, "phase_deg": phase})
            label = "linear theory"
        else:
            from pneumri.line.steps import valve_line_step

            # the core's one step response of the rig's eq. (5) line (the plant's own code)
            t, y = valve_line_step(rig, "line", duration, 1e-4)
            label = "eq. (5) of the rig"
        curves.append((model, label, t, y))
    note = [eq5_note(rig)]
    if any(m in ("distributed", "linear") for m in models):
        note.append(ringing_note(rig, length, max(float(np.max(y)) for m, _l, _t, y in curves if m != "foptd")))
    table = step_table(curves)
    with atomic_output_dir(args.out, args.overwrite) as out:
        table.to_csv(out / "step.csv", index=False, float_format="%.9g")
        if freq is not None:
            freq.to_csv(out / "frequency.csv", index=False, float_format="%.9g")
        plot_step_responses([(label, t, y) for _m, label, t, y in curves], out / "step.png",
                            title=f"{length:g} m x {diameter*1e3:g} mm line, {mean/1e3:.1f} kPa abs, {volume*1e6:g} cm3 end volume",
                            measured=None if measured is None else (f"measured ({Path(args.measured).name})", *measured),
                            note="\n".join(note))
    from pneumri.line.linear import first_crossing

    for _model, label, t, y in curves:
        print(f"{label}: arrival (10 %) {first_crossing(t, y, 0.1)*1e3:.2f} ms, half rise {first_crossing(t, y, 0.5)*1e3:.2f} ms, "
              f"value at {duration:g} s = {y[-1]:.4f}")
    print(f"-> {args.out}/step.csv, step.png" + (", frequency.csv" if freq is not None else ""))
    return 0


def cmd_fit_foptd(args) -> int:
    from pneumri.errors import InputError
    from pneumri.line.fit import fit_foptd

    from pneumri.force.sensor import numeric_column, read_csv

    path = Path(args.csv)
    if not path.exists():
        raise InputError(f"csv: got {args.csv!r}; allowed: an existing CSV file with columns t_s, response")
    if args.delay_threshold is not None and not (math.isfinite(args.delay_threshold) and 0.0 < args.delay_threshold < 0.5):
        raise InputError(f"--delay-threshold: got {args.delay_threshold}; allowed: a fraction of the step in (0, 0.5), e.g. 0.01")
    df = read_csv(path, ("t_s", "response"), path.name)
    fit = fit_foptd(numeric_column(df, "t_s", path.name), numeric_column(df, "response", path.name), delay_threshold=args.delay_threshold)
    print(f"delay      {fit.delay_s*1e3:9.3f} ± {fit.delay_std_s*1e3:.3f} ms")
    print(f"pole       {fit.pole_rad_s:9.3f} ± {fit.pole_std_rad_s:.3f} rad/s")
    print(f"hf gain    {fit.hf_gain:9.4f} ± {fit.hf_gain_std:.4f}")
    print(f"rms residual {fit.rms_residual:.4f}")
    return 0
