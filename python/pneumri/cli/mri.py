"""`pneumri mri ...`: SNR of DICOM images and SNR-loss reports."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from pneumri.errors import InputError

_SNR_EPILOG = """\
regions: x0,y0,x1,y1 (or rect:x0,y0,x1,y1) is the rectangle x0 <= x < x1,
y0 <= y < y1; circle:cx,cy,r a circle.  x runs along the columns, y down the
rows, from the top-left corner of the image; a pixel belongs to a region when
its centre is inside.  In pixels, x0,y0,x1,y1 = image[y0:y1, x0:x1].

methods: single (one image; sigma = background SD / 0.655, or background mean /
1.253 with --noise-estimate mean) or difference (two repeated images; sigma =
SD of IMAGE - IMAGE2 in the signal region / sqrt 2; no noise region needed).

examples:
  pneumri mri snr scan.dcm --signal-roi 96,96,160,160 --noise-roi 0,0,256,32
  pneumri mri snr scan.dcm --units mm --signal-roi circle:100,100,40 --noise-roi 0,0,200,25
  pneumri mri snr rep1.dcm rep2.dcm --method difference --signal-roi 96,96,160,160 --json
  pneumri mri snr scan.dcm --rois rois.toml
"""

_REPORT_EPILOG = """\
The ROI file names its regions; `signal` and `noise` (or the names given by
the file's top-level signal = / noise = keys, or --signal-name / --noise-name)
are used for the SNR, every region is drawn.  Writes snr_report.csv,
snr_report.md and one PNG per image into DIR, all or nothing.

example:
  pneumri mri report --baseline static.dcm moving1.dcm moving2.dcm \\
      --rois examples/mri_rois.toml --out out/mri
"""


def register(subparsers) -> None:
    """Add the `mri` command and its sub-commands."""
    p = subparsers.add_parser(
        "mri",
        help="MRI compatibility: SNR of DICOM images and SNR loss",
        description="MRI compatibility evaluation: SNR of DICOM images, SNR loss against a "
        "baseline, and a report.",
    )
    sub = p.add_subparsers(dest="mri_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: _help(p))

    s = sub.add_parser(
        "snr",
        help="SNR of an image (one region pair) or of two repeated images",
        description="Print the SNR of a DICOM image (file, multi-frame file or series folder).",
        epilog=_SNR_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s.add_argument("image", metavar="IMAGE", help="DICOM file or series folder")
    s.add_argument("image2", metavar="IMAGE2", nargs="?", default=None,
                   help="second, repeated image (for --method difference)")
    s.add_argument("--signal-roi", metavar="REGION", help="signal region")
    s.add_argument("--noise-roi", metavar="REGION", help="background (air) region")
    s.add_argument("--rois", metavar="ROIS.toml", help="TOML file of named regions")
    s.add_argument("--signal-name", metavar="NAME",
                   help="region of --rois used as the signal (default: the file's choice, 'signal')")
    s.add_argument("--noise-name", metavar="NAME",
                   help="region of --rois used as the noise (default: the file's choice, 'noise')")
    s.add_argument("--units", choices=("px", "mm"), default="px",
                   help="units of --signal-roi / --noise-roi (default px)")
    s.add_argument("--method", choices=("single", "difference"), default="single",
                   help="SNR method (default single)")
    s.add_argument("--noise-estimate", choices=("sd", "mean"), default="sd",
                   help="single method: Rayleigh-corrected background SD (default) or mean")
    s.add_argument("--frame", type=int, default=0, help="frame of IMAGE (default 0)")
    s.add_argument("--frame2", type=int, default=None,
                   help="frame of IMAGE2 (default: same as --frame)")
    s.add_argument("--min-pixels", type=int, default=100,
                   help="warn when a region has fewer pixels (default 100)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.set_defaults(func=_cmd_snr)

    r = sub.add_parser(
        "report",
        help="SNR loss of condition images against a baseline: CSV, Markdown and PNGs",
        description="Measure a baseline and condition images with one set of regions and "
        "write an SNR-loss report.",
        epilog=_REPORT_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("--baseline", required=True, metavar="B.dcm", help="baseline image")
    r.add_argument("conditions", nargs="+", metavar="CONDITION",
                   help="condition image (file or series folder)")
    r.add_argument("--rois", required=True, metavar="ROIS.toml", help="TOML file of named regions")
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    r.add_argument("--overwrite", action="store_true",
                   help="replace pneumri's own earlier report in --out (files it did not write are never touched)")
    r.add_argument("--signal-name", metavar="NAME", help="signal region name in --rois")
    r.add_argument("--noise-name", metavar="NAME", help="noise region name in --rois")
    r.add_argument("--noise-estimate", choices=("sd", "mean"), default="sd",
                   help="Rayleigh-corrected background SD (default) or mean")
    r.add_argument("--threshold", type=float, default=10.0, metavar="PCT",
                   help="largest acceptable SNR loss in percent (default 10)")
    r.add_argument("--frame", type=int, default=0, help="frame measured in every image (default 0)")
    r.add_argument("--labels", metavar="A,B,...",
                   help="comma-separated names of the baseline and the conditions")
    r.add_argument("--min-pixels", type=int, default=100,
                   help="warn when a region has fewer pixels (default 100)")
    r.add_argument("--strict", action="store_true",
                   help="exit with code 1 when a condition fails the threshold")
    r.add_argument("--json", action="store_true", help="print the report as JSON")
    r.set_defaults(func=_cmd_report)


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _check_min_pixels(n: int) -> int:
    if n < 1:
        raise InputError(f"--min-pixels: {n} is not allowed (allowed: 1 or more)")
    return n


def _check_frame(flag: str, n: int | None) -> None:
    if n is not None and n < 0:
        raise InputError(f"--{flag}: got {n}; allowed: a frame number >= 0 (0 is the first frame)")


def _regions_for_snr(args, need_noise: bool):
    from pneumri.mri.regions import load_regions, parse_region

    rs = load_regions(args.rois) if args.rois else None
    if rs is None and (args.signal_name or args.noise_name):
        raise InputError("--signal-name/--noise-name: these pick regions of --rois, which is not given")

    def pick(cli_text, cli_flag, name_arg, role):
        if cli_text is not None:
            return parse_region(cli_text, units=args.units, name=role, source=cli_flag)
        if rs is not None:
            return rs.get(name_arg or (rs.signal if role == "signal" else rs.noise), role)
        return None

    signal = pick(args.signal_roi, "--signal-roi", args.signal_name, "signal")
    if signal is None:
        raise InputError("--signal-roi: no signal region given (give --signal-roi x0,y0,x1,y1 "
                         "or --rois ROIS.toml)")
    if not need_noise:
        return signal, None  # the difference method measures the noise in the signal region
    noise = pick(args.noise_roi, "--noise-roi", args.noise_name, "noise")
    if noise is None:
        raise InputError("--noise-roi: the single method needs a background region (give "
                         "--noise-roi x0,y0,x1,y1 or --rois ROIS.toml, or use --method difference)")
    return signal, noise


def _cmd_snr(args) -> int:
    from pneumri.mri.io import read_image
    from pneumri.mri.snr import snr_difference, snr_single

    min_pixels = _check_min_pixels(args.min_pixels)
    _check_frame("frame", args.frame)
    _check_frame("frame2", args.frame2)
    if args.method == "single":
        if args.image2 is not None:
            raise InputError(f"IMAGE2: {args.image2} given but --method single uses one image "
                             f"(use --method difference for two repeated images)")
        if args.frame2 is not None:
            raise InputError("--frame2: only used by --method difference")
        signal, noise = _regions_for_snr(args, need_noise=True)
        image = read_image(args.image, field_name="IMAGE")
        result = snr_single(image, signal, noise, frame=args.frame,
                            noise_estimate=args.noise_estimate, min_pixels=min_pixels)
    else:
        if args.image2 is None:
            raise InputError("IMAGE2: --method difference needs a second, repeated image "
                             "(give the same file twice with --frame/--frame2 for two frames)")
        if args.noise_estimate != "sd":
            raise InputError("--noise-estimate: only used by --method single")
        signal, _noise = _regions_for_snr(args, need_noise=False)
        image = read_image(args.image, field_name="IMAGE")
        image2 = read_image(args.image2, field_name="IMAGE2")
        frame2 = args.frame if args.frame2 is None else args.frame2
        result = snr_difference(image, image2, signal, frame1=args.frame, frame2=frame2,
                                min_pixels=min_pixels)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    print(f"SNR {result.snr:.2f} +/- {result.snr_se:.2f}  [{result.method}: {result.method_description}]")
    print(f"  signal mean   {result.signal_mean:.6g}  ({result.signal_pixels} px, {result.signal_region})")
    print(f"  noise SD      {result.noise_sd:.6g}  = {result.noise_statistic_name} "
          f"{result.noise_statistic:.6g} / {result.noise_factor:.4f}  ({result.noise_pixels} px, "
          f"{result.noise_region})")
    print(f"  image         {result.source}")
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _cmd_report(args) -> int:
    from pneumri.mri.regions import load_regions
    from pneumri.mri.report import write_report

    from pneumri._output import check_output_dir

    check_output_dir(args.out, args.overwrite)
    min_pixels = _check_min_pixels(args.min_pixels)
    _check_frame("frame", args.frame)
    rs = load_regions(args.rois)
    if args.signal_name:
        rs = dataclasses.replace(rs, signal=args.signal_name)
    if args.noise_name:
        rs = dataclasses.replace(rs, noise=args.noise_name)
    labels = None
    if args.labels is not None:
        labels = [x.strip() for x in args.labels.split(",")]
        if any(not x for x in labels):
            raise InputError(f"--labels: {args.labels!r} has an empty label; allowed: one non-empty name per image, comma-separated")
    report = write_report(args.baseline, args.conditions, rs, args.out,
                          noise_estimate=args.noise_estimate, threshold_pct=args.threshold,
                          frame=args.frame, labels=labels, min_pixels=min_pixels, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(f"{'image':<24} {'SNR':>9} {'loss %':>8}  result")
        for row in report.rows:
            loss = "" if row.loss is None else f"{row.loss.loss_pct:+8.2f}"
            verdict = "baseline" if row.loss is None else ("pass" if row.loss.passed else "FAIL")
            print(f"{row.label:<24} {row.result.snr:9.2f} {loss:>8}  {verdict}")
            for w in row.result.warnings:
                print(f"warning: {row.label}: {w}", file=sys.stderr)
        print(f"wrote {report.out_dir}")
    if args.strict and not report.all_passed:
        return 1
    return 0
