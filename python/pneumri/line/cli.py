"""CLI commands of the line models: line-response and fit-foptd."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pneumri._output import add_overwrite_flag


def register(sub) -> None:
    p = sub.add_parser("line-response", help="closed-end pressure step response of a transmission line")
    p.add_argument("--model", choices=["distributed", "linear", "foptd"], default="distributed",
                   help="distributed (finite volumes), linear (Iberall/Nichols theory), foptd (eq. 5 of the rig)")
    p.add_argument("--rig", default="desai2011", help="rig for gas properties, cells and the foptd model (default desai2011)")
    p.add_argument("--length-m", type=float, default=9.0)
    p.add_argument("--diameter-mm", type=float, default=3.175)
    p.add_argument("--mean-pressure-kpa-abs", type=float, default=101.325)
    p.add_argument("--end-volume-cm3", type=float, default=20.0)
    p.add_argument("--step-kpa", type=float, default=1.0)
    p.add_argument("--duration-s", type=float, default=0.6)
    p.add_argument("--cells", type=int, default=None, help="finite volumes per line (default: the rig's line.cells)")
    p.add_argument("--out", required=True, help="output directory (step.csv, step.png; frequency.csv for linear)")
    add_overwrite_flag(p)
    p.set_defaults(func=cmd_line_response)

    p = sub.add_parser("fit-foptd", help="fit eq. (5)'s form (g s + p)/(s + p) e^(-tau s) to a step response CSV")
    p.add_argument("csv", help="CSV with columns t_s, response (normalized to the step)")
    p.add_argument("--delay-threshold", type=float, default=None,
                   help="take the delay as the front's arrival at this fraction of the step (e.g. 0.01) instead of the least-squares delay")
    p.set_defaults(func=cmd_fit_foptd)


def _check_positive(name: str, value: float) -> float:
    from pneumri.errors import InputError

    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name}: got {value}; allowed: a finite number > 0")
    return value


def _gas(rig):
    from pneumri.line.linear import Gas

    return Gas(gas_constant_j_kg_k=rig["air.gas_constant_j_kg_k"], heat_capacity_ratio=rig["air.gamma"],
               viscosity_pa_s=rig["air.viscosity_pa_s"], temperature_k=rig["air.temperature_k"],
               prandtl_number=rig["air.prandtl_number"])


def distributed_valve_line_step(rig, duration_s: float, dt_s: float):
    """The rig's valve (eq. 1) and distributed line into the cap-side chamber at
    mid-stroke, at the nominal pressure: (t, normalized response)."""
    from pneumri import _core

    volume = rig["cylinder.cap_dead_volume_m3"] + rig["cylinder.cap_area_m2"] * 0.5 * rig["cylinder.stroke_m"]
    mean = rig["supply.nominal_pa"] + (rig["supply.atmospheric_pa"] if rig["supply.pressure_reference"] == "gauge" else 0.0)
    t, y = _core.line_step_response(rig._rig, rig["line.length_m"], rig["line.inner_diameter_m"], mean, volume,
                                     1e3, duration_s, sample_dt_s=dt_s, with_valve=True)
    return np.asarray(t), np.asarray(y)


def cmd_line_response(args) -> int:
    import pandas as pd

    from pneumri import _core
    from pneumri import _checks
    from pneumri._output import atomic_output_dir, check_output_dir
    from pneumri.errors import InputError
    from pneumri.plots import plot_step_responses
    from pneumri.rig import load_rig

    check_output_dir(args.out, args.overwrite)
    length = _checks.finite("--length-m", args.length_m, 0.0, _checks.LINE_LENGTH_M_MAX, lo_open=True, unit="m")
    diameter = _checks.finite("--diameter-mm", args.diameter_mm, *_checks.LINE_DIAMETER_MM, unit="mm") * 1e-3
    mean = _checks.finite("--mean-pressure-kpa-abs", args.mean_pressure_kpa_abs, *_checks.MEAN_PRESSURE_KPA_ABS, unit="kPa") * 1e3
    volume = _checks.finite("--end-volume-cm3", args.end_volume_cm3, 0.0, _checks.END_VOLUME_CM3_MAX, lo_open=True, unit="cm3") * 1e-6
    duration = _checks.finite("--duration-s", args.duration_s, 0.0, _checks.RESPONSE_DURATION_S_MAX, lo_open=True, unit="s")
    if args.cells is not None:
        _checks.integer("--cells", args.cells, 2, _checks.CELLS_MAX)
    # the absolute pressure after the step must stay positive: at most -90 % of the mean
    step_kpa = _checks.finite("--step-kpa", args.step_kpa, -0.9 * mean / 1e3, _checks.STEP_KPA_MAX, unit="kPa")
    if step_kpa == 0.0:
        raise InputError("--step-kpa: got 0; allowed: a non-zero step (the response is normalized to it)")
    step = step_kpa * 1e3
    rig = load_rig(args.rig)
    if args.model == "distributed":
        cells = args.cells or rig["line.cells"]
        # the finite-volume line steps at the plant rate or finer where the cells are short (CFL)
        dt = min(1.0 / rig["simulation.substep_hz"], _core.line_time_step_limit(rig._rig, length_m=length, diameter_m=diameter, cells=cells))
        work = cells * duration / dt
        if work > _checks.LINE_CELL_STEPS_MAX:
            raise InputError(f"--duration-s/--cells: got {duration:g} s with {cells} cells in steps of {dt:.3g} s, "
                             f"{work:.3g} cell steps; allowed: at most {_checks.LINE_CELL_STEPS_MAX:.0e} (shorten --duration-s or use fewer --cells)")
    freq = None
    if args.model == "distributed":
        t, y = _core.line_step_response(rig._rig, length, diameter, mean, volume, step, duration, cells=args.cells)
        t, y = np.asarray(t), np.asarray(y)
        label = f"distributed ({args.cells or rig['line.cells']} cells)"
    elif args.model == "linear":
        from pneumri.line.linear import frequency_response, step_response

        gas = _gas(rig)
        t = np.linspace(0.0, duration, int(round(duration / 1e-4)) + 1)
        y = np.real(step_response(t, length, diameter, mean, volume, gas))
        f = np.linspace(0.1, 50.0, 500)
        mag, phase = frequency_response(f, length, diameter, mean, volume, gas)
        freq = pd.DataFrame({"f_hz": f, "magnitude": mag, "phase_deg": phase})
        label = "linear theory"
    else:
        from pneumri.line.fit import foptd_step

        t = np.linspace(0.0, duration, int(round(duration / 1e-4)) + 1)
        y = foptd_step(t, rig["line.delay_s"], rig["line.pole_rad_s"], rig["line.hf_gain"])
        label = "eq. (5) of the rig"
    with atomic_output_dir(args.out, args.overwrite) as out:
        pd.DataFrame({"t_s": t, "response": y}).to_csv(out / "step.csv", index=False, float_format="%.9g")
        if freq is not None:
            freq.to_csv(out / "frequency.csv", index=False, float_format="%.9g")
        plot_step_responses([(label, t, y)], out / "step.png",
                            title=f"{length:g} m x {diameter*1e3:g} mm line, {mean/1e3:g} kPa abs, {volume*1e6:g} cm3 end volume")
    from pneumri.line.linear import first_crossing

    print(f"{label}: arrival (10 %) {first_crossing(t, y, 0.1)*1e3:.2f} ms, half rise {first_crossing(t, y, 0.5)*1e3:.2f} ms, "
          f"value at {duration:g} s = {y[-1]:.4f} -> {args.out}")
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
