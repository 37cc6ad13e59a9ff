"""SNR-loss report: a baseline image and condition images, one set of regions.

:func:`write_report` measures every image with the same regions and the same
single-image method, computes each condition's SNR loss against the baseline,
and writes into the output folder (atomically: all or nothing)

* ``snr_report.csv`` and ``snr_report.md``: one row per image;
* ``<label>.png``: each image with its regions drawn.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pneumri._output import atomic_output_dir
from pneumri.errors import InputError
from pneumri.mri.io import read_image
from pneumri.mri.regions import Circle, Rect, Region, RegionSet
from pneumri.mri.snr import DEFAULT_MIN_PIXELS, METHODS, SNRLoss, SNRResult, snr_loss, snr_single

__all__ = ["ReportRow", "Report", "write_report", "plot_regions"]

CSV_NAME = "snr_report.csv"
MARKDOWN_NAME = "snr_report.md"

_COLUMNS = [
    "label", "role", "file", "frame", "method", "snr", "snr_se", "signal_mean", "noise_sd",
    "signal_pixels", "noise_pixels", "loss_pct", "threshold_pct", "passed", "warnings",
]


@dataclass(frozen=True)
class ReportRow:
    """One image of the report.

    Attributes
    ----------
    label :
        Name of the image in the table and of its PNG.
    role :
        "baseline" or "condition".
    file :
        The image path.
    frame :
        The frame measured.
    result :
        Its SNR.
    loss :
        Its SNR loss against the baseline (``None`` for the baseline).
    png :
        File name of its picture in the output folder.
    """

    label: str
    role: str
    file: str
    frame: int
    result: SNRResult
    loss: SNRLoss | None
    png: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "role": self.role,
            "file": self.file,
            "frame": self.frame,
            "method": self.result.method,
            "snr": self.result.snr,
            "snr_se": self.result.snr_se,
            "signal_mean": self.result.signal_mean,
            "noise_sd": self.result.noise_sd,
            "signal_pixels": self.result.signal_pixels,
            "noise_pixels": self.result.noise_pixels,
            "loss_pct": self.loss.loss_pct if self.loss else None,
            "threshold_pct": self.loss.threshold_pct if self.loss else None,
            "passed": self.loss.passed if self.loss else None,
            "warnings": list(self.result.warnings),
        }


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` measured and wrote.

    Attributes
    ----------
    rows :
        The baseline first, then the conditions in the order given.
    out_dir :
        The output folder.
    files :
        Names of the files written in it.
    threshold_pct :
        The loss threshold.
    """

    rows: tuple[ReportRow, ...]
    out_dir: str
    files: tuple[str, ...]
    threshold_pct: float

    @property
    def all_passed(self) -> bool:
        return all(r.loss.passed for r in self.rows if r.loss is not None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": self.out_dir,
            "files": list(self.files),
            "threshold_pct": self.threshold_pct,
            "all_passed": self.all_passed,
            "rows": [r.to_dict() for r in self.rows],
        }


def _labels(paths: Sequence[Path], given: Sequence[str] | None) -> list[str]:
    if given is not None:
        if len(given) != len(paths):
            raise InputError(
                f"labels: {len(given)} label(s) given for {len(paths)} image(s) "
                f"(the baseline and each condition); give one label per image"
            )
        raw = [str(g) for g in given]
    else:
        raw = [p.stem if p.is_file() else p.name for p in paths]
    out: list[str] = []
    for r in raw:
        base = re.sub(r"[^A-Za-z0-9._-]+", "_", r).strip("._") or "image"
        name, k = base, 2
        while name in out:
            name, k = f"{base}-{k}", k + 1
        out.append(name)
    return out


def write_report(
    baseline: str | Path,
    conditions: Sequence[str | Path],
    regions: RegionSet,
    out_dir: str | Path,
    *,
    noise_estimate: str = "sd",
    threshold_pct: float = 10.0,
    frame: int = 0,
    labels: Sequence[str] | None = None,
    min_pixels: int = DEFAULT_MIN_PIXELS,
    overwrite: bool = False,
) -> Report:
    """Measure the baseline and each condition and write the report folder.

    Parameters
    ----------
    baseline :
        The baseline image (file or series folder).
    conditions :
        The condition images, at least one.
    regions :
        The regions; ``regions.signal`` and ``regions.noise`` name the two used.
    out_dir :
        The output folder; replaced only when everything succeeded.
    noise_estimate :
        "sd" or "mean" (see :func:`~pneumri.mri.snr.snr_single`).
    threshold_pct :
        Largest acceptable SNR loss in percent.
    frame :
        The frame measured in every image.
    labels :
        Names for the baseline and the conditions (default: file names).
    min_pixels :
        Regions with fewer pixels get a warning.

    Returns
    -------
    Report

    Raises
    ------
    InputError
        On any bad input (then nothing is written).
    """
    if not conditions:
        raise InputError("CONDITION: no condition image given (give at least one)")
    # Validate cheap things first.
    snr_loss(1.0, 1.0, threshold_pct=threshold_pct)
    signal, noise = regions.signal_region, regions.noise_region
    paths = [Path(baseline)] + [Path(c) for c in conditions]
    names = _labels(paths, labels)
    roles = {regions.signal: "signal", regions.noise: "noise"}
    rows: list[ReportRow] = []
    with atomic_output_dir(out_dir, overwrite, what="out_dir") as tmp:
        base_result: SNRResult | None = None
        for k, (path, label) in enumerate(zip(paths, names)):
            field_name = "baseline" if k == 0 else "CONDITION"
            image = read_image(path, field_name=field_name)
            arr = image.frame(frame)
            for reg in regions.regions.values():  # every drawn region must fit
                reg.mask(arr.shape, image.pixel_spacing_m)
            result = snr_single(image, signal, noise, frame=frame,
                                noise_estimate=noise_estimate, min_pixels=min_pixels)
            loss = None
            if k == 0:
                base_result = result
            else:
                loss = snr_loss(base_result, result, threshold_pct=threshold_pct)
            png = f"{label}.png"
            title = f"{label} ({'baseline' if k == 0 else 'condition'}): SNR {result.snr:.2f}"
            if loss is not None:
                title += f", loss {loss.loss_pct:+.1f} % ({'pass' if loss.passed else 'FAIL'})"
            plot_regions(arr, regions.regions, tmp / png, spacing_m=image.pixel_spacing_m,
                         title=title, roles=roles)
            rows.append(ReportRow(label=label, role="baseline" if k == 0 else "condition",
                                  file=str(path), frame=frame, result=result, loss=loss, png=png))
        _write_csv(tmp / CSV_NAME, rows)
        _write_markdown(tmp / MARKDOWN_NAME, rows, regions, threshold_pct)
    files = (CSV_NAME, MARKDOWN_NAME) + tuple(r.png for r in rows)
    return Report(rows=tuple(rows), out_dir=str(Path(out_dir).resolve()), files=files,
                  threshold_pct=float(threshold_pct))


def _write_csv(path: Path, rows: Sequence[ReportRow]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=_COLUMNS)
        w.writeheader()
        for r in rows:
            d = r.to_dict()
            d["warnings"] = " | ".join(d["warnings"])
            w.writerow({k: ("" if d[k] is None else d[k]) for k in _COLUMNS})


def _fmt(x: float | None, spec: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, spec)


def _write_markdown(path: Path, rows: Sequence[ReportRow], regions: RegionSet,
                    threshold_pct: float) -> None:
    method = rows[0].result.method
    sig, noi = regions.signal_region, regions.noise_region
    lines = [
        "# SNR report",
        "",
        f"- Method: `{method}`, {METHODS[method]}",
        f"- Signal region `{regions.signal}`: {sig.describe()}",
        f"- Noise region `{regions.noise}`: {noi.describe()}",
        f"- SNR loss = (SNR_baseline - SNR) / SNR_baseline x 100; pass when loss <= {threshold_pct:g} %",
        "",
        "| Image | Role | SNR | SE | Signal mean | Noise sigma | Signal px | Noise px | Loss % | Result | Warnings |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        res, loss = r.result, r.loss
        verdict = "-" if loss is None else ("pass" if loss.passed else "**FAIL**")
        lines.append(
            f"| [{r.label}]({r.png}) | {r.role} | {res.snr:.2f} | {res.snr_se:.2f} | "
            f"{res.signal_mean:.4g} | {res.noise_sd:.4g} | {res.signal_pixels} | "
            f"{res.noise_pixels} | {_fmt(loss.loss_pct if loss else None, '+.2f')} | {verdict} | "
            f"{len(res.warnings)} |"
        )
    warned = [r for r in rows if r.result.warnings]
    lines += ["", "## Warnings", ""]
    if not warned:
        lines.append("None.")
    for r in warned:
        for w in r.result.warnings:
            lines.append(f"- **{r.label}**: {w}")
    lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


_ROLE_COLOURS = {"signal": "#ff7f0e", "noise": "#17becf"}
_OTHER_COLOUR = "#ffd700"


def plot_regions(
    image: np.ndarray,
    regions: Mapping[str, Region],
    path: str | Path,
    *,
    spacing_m: tuple[float, float] | None = None,
    title: str = "",
    roles: Mapping[str, str] | None = None,
) -> Path:
    """Save a PNG of a frame with its regions outlined and named.

    Parameters
    ----------
    image :
        The (rows, columns) frame.
    regions :
        Regions by name.
    path :
        The PNG to write.
    spacing_m :
        (row, column) pixel spacing in metres, for regions in mm.
    title :
        Figure title.
    roles :
        Region name -> "signal" / "noise", which sets the colour.

    Returns
    -------
    pathlib.Path
        `path`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse, Rectangle

    roles = roles or {}
    rows, cols = image.shape
    width = 6.0
    height = max(2.5, min(12.0, width * rows / cols + 0.6))
    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    finite = image[np.isfinite(image)]
    lo = float(np.min(finite)) if finite.size else 0.0
    hi = float(np.percentile(finite, 99.5)) if finite.size else 1.0
    if hi <= lo:
        hi = lo + 1.0
    ax.imshow(image, cmap="gray", vmin=lo, vmax=hi, extent=(0, cols, rows, 0),
              interpolation="nearest")
    for name, reg in regions.items():
        role = roles.get(name, "")
        colour = _ROLE_COLOURS.get(role, _OTHER_COLOUR)
        px = reg.to_pixels(spacing_m)
        if isinstance(px, Rect):
            patch = Rectangle((px.x0, px.y0), px.x1 - px.x0, px.y1 - px.y0, fill=False,
                              edgecolor=colour, linewidth=1.5)
            tx, ty = px.x0, px.y0
        elif isinstance(px, Circle):
            ry = px.r if px.ry is None else px.ry
            patch = Ellipse((px.cx, px.cy), 2 * px.r, 2 * ry, fill=False, edgecolor=colour,
                            linewidth=1.5)
            tx, ty = px.cx - px.r * 0.7, px.cy - ry * 0.7
        else:  # pragma: no cover
            continue
        ax.add_patch(patch)
        label = f"{name} ({role})" if role else name
        ax.text(tx + 1, ty + 1, label, color=colour, fontsize=8, va="top", ha="left",
                bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "edgecolor": "none"})
    ax.set_xlim(0, cols)
    ax.set_ylim(rows, 0)
    ax.set_xlabel("x (pixels)")
    ax.set_ylabel("y (pixels)")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, format="png")
    return out
