"""``pneumri force``: identify hysteresis models, calibrate the force sensor,
convert raw recordings to forces.  See `docs/force.md` for the file formats."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _operators(text: str):
    if text == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'auto', got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'auto', got {text!r}")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 0.9], got {text!r}") from None
    if not 0.0 <= value <= 0.9:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 0.9], got {text!r}")
    return value


def register(subparsers) -> None:
    """Adds ``force`` with ``fit``, ``calibrate`` and ``convert``."""
    force = subparsers.add_parser("force", help="hysteresis models and the 3-axis force sensor",
                                  description=__doc__)
    sub = force.add_subparsers(dest="force_command", metavar="SUBCOMMAND")
    force.set_defaults(func=lambda args: (force.print_help(), 2)[1])

    fit = sub.add_parser("fit", help="fit a Prandtl-Ishlinskii model to input/output data",
                         description="Fit y = PI[x] to a CSV (columns input,output by default, rows in "
                                     "time order) by constrained least squares; print fit and held-out errors.")
    fit.add_argument("data", metavar="DATA.csv", help="CSV of input/output samples in time order, e.g. examples/loading.csv")
    fit.add_argument("--operators", type=_operators, default="auto",
                     help="number of play operators, or 'auto' to choose by held-out error (default)")
    fit.add_argument("--out", metavar="MODEL.toml", required=True, help="model file to write")
    fit.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    fit.add_argument("--input-column", default="input", help="input column (default: input)")
    fit.add_argument("--output-column", default="output", help="output column (default: output)")
    fit.add_argument("--holdout", type=_fraction, default=0.3,
                     help="final fraction of samples held out for validation (default 0.3)")
    fit.add_argument("--nonnegative", action="store_true",
                     help="constrain all weights >= 0 (default: only the partial sums > 0)")
    fit.set_defaults(func=cmd_fit)

    cal = sub.add_parser("calibrate", help="calibrate the 3-axis sensor from known loads",
                         description="Fit the channel-to-force matrix and per-axis hysteresis "
                                     "compensation from a calibration CSV (t_s, ch0_v, ch1_v, ..., "
                                     "fx_n, fy_n, fz_n; rows in time order).")
    cal.add_argument("data", metavar="CAL.csv", help="calibration CSV: t_s, ch<k>_v, fx_n, fy_n, fz_n, e.g. examples/calibration.csv")
    cal.add_argument("--out", metavar="SENSOR.toml", required=True, help="sensor file to write")
    cal.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    cal.add_argument("--operators", type=_operators, default="auto",
                     help="play operators per axis, or 'auto' (default)")
    cal.add_argument("--holdout", type=_fraction, default=0.3,
                     help="final fraction of rows held out for validation (default 0.3)")
    cal.set_defaults(func=cmd_calibrate)

    conv = sub.add_parser("convert", help="convert raw channel readings to forces",
                          description="Apply a sensor file to a raw CSV (its ch<k>_v columns, optional "
                                      "t_s); write t_s (if given), fx_n, fy_n, fz_n.")
    conv.add_argument("sensor", metavar="SENSOR.toml", help="sensor file written by `pneumri force calibrate`")
    conv.add_argument("raw", metavar="RAW.csv", help="raw readings: ch<k>_v columns, optional t_s")
    conv.add_argument("--out", metavar="OUT.csv", help="output CSV (default: standard output)")
    conv.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    conv.set_defaults(func=cmd_convert)


def cmd_fit(args) -> int:
    from pneumri._output import atomic_output_file
    from pneumri.force import _toml
    from pneumri.force.identify import fit_pi
    from pneumri._output import check_output_file
    from pneumri.force.sensor import numeric_column, read_csv

    check_output_file(args.out, args.overwrite)
    source = Path(args.data).name
    df = read_csv(args.data, (args.input_column, args.output_column), source)
    x = numeric_column(df, args.input_column, source)
    y = numeric_column(df, args.output_column, source)
    res = fit_pi(x, y, args.operators, holdout=args.holdout, nonnegative=args.nonnegative,
                 names=(f"{source} column {args.input_column}", f"{source} column {args.output_column}"))
    doc = {
        "format": "pneumri-pi-model",
        "version": 1,
        "model": res.model.to_dict(),
        "fit": {
            "data": str(args.data),
            "input_column": args.input_column,
            "output_column": args.output_column,
            "operators": res.operators,
            "nonnegative": res.nonnegative,
            "n_fit": res.n_fit,
            "n_holdout": res.n_holdout,
            "fit_rmse": res.fit_rmse,
            "holdout_rmse": res.holdout_rmse,
            "fit_max_error": res.fit_max_error,
            "holdout_max_error": res.holdout_max_error,
            "candidates": {
                "operators": [c.operators for c in res.candidates],
                "fit_rmse": [c.fit_rmse for c in res.candidates],
                "holdout_rmse": [c.holdout_rmse for c in res.candidates],
            },
        },
    }
    with atomic_output_file(args.out, args.overwrite) as tmp:
        _toml.write(tmp, doc)
    if len(res.candidates) > 1:
        print("operators  fit_rmse      holdout_rmse")
        for c in res.candidates:
            mark = "  <-" if c.operators == res.operators else ""
            print(f"{c.operators:9d}  {c.fit_rmse:.6g}  {c.holdout_rmse:.6g}{mark}")
    print(f"{res.operators} operators: fit RMSE {res.fit_rmse:.6g} ({res.n_fit} samples), "
          f"held-out RMSE {res.holdout_rmse:.6g} ({res.n_holdout} samples)")
    print(f"wrote {args.out}")
    return 0


def cmd_calibrate(args) -> int:
    from pneumri._output import check_output_file
    from pneumri.force.sensor import calibrate_csv, save_sensor

    check_output_file(args.out, args.overwrite)
    model = calibrate_csv(args.data, operators=args.operators, holdout=args.holdout)
    save_sensor(model, args.out, overwrite=args.overwrite)
    print(f"{len(model.channels)} channels ({', '.join(model.channels)}), {model.n_rows} rows "
          f"({model.n_fit} for fitting)")
    print("axis   operators  linear_rmse_n  fit_rmse_n  holdout_rmse_n")
    for r in model.report:
        print(f"{r.axis:5s}  {r.operators:9d}  {r.linear_rmse_n:13.6g}  {r.fit_rmse_n:10.6g}  {r.holdout_rmse_n:14.6g}")
    print(f"wrote {args.out}")
    return 0


def cmd_convert(args) -> int:
    import numpy as np
    import pandas as pd

    from pneumri._output import atomic_output_file, check_output_file
    from pneumri.force.sensor import AXES, TIME_COLUMN, load_sensor, numeric_column, read_csv

    if args.out is not None:
        check_output_file(args.out, args.overwrite)
    sensor = load_sensor(args.sensor)
    source = Path(args.raw).name
    df = read_csv(args.raw, tuple(sensor.channels), source)
    if len(df) == 0:
        from pneumri.force.model import input_error
        raise input_error(f"{source} rows", 0, "at least one row")
    v = np.column_stack([numeric_column(df, c, source) for c in sensor.channels])
    forces = sensor.convert(v)
    out = pd.DataFrame(forces, columns=list(AXES))
    if TIME_COLUMN in df.columns:
        out.insert(0, TIME_COLUMN, numeric_column(df, TIME_COLUMN, source))
    if args.out is not None:
        with atomic_output_file(args.out, args.overwrite) as tmp:
            out.to_csv(tmp, index=False, float_format="%.9g")
        print(f"wrote {args.out} ({len(out)} rows)")
    else:
        try:
            out.to_csv(sys.stdout, index=False, float_format="%.9g")
            sys.stdout.flush()
        except BrokenPipeError:  # e.g. piped into `head`
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
