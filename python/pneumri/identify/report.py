"""The outputs of `pneumri identify fit`: a rig-file fragment, a report and a
Fig. 2-style figure (measured and model on one plot, residuals below)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pneumri.identify.result import Estimate, Fit

#: estimate keys that are rig-file keys (others are reported as comments only)
RIG_KEYS = (
    "valve.pole_rad_s", "valve.hf_gain",
    "line.delay_s", "line.pole_rad_s", "line.hf_gain",
    "piston.mass_kg",
    "friction.coulomb_n", "friction.viscous_n_s_per_m", "friction.stribeck_n", "friction.stribeck_velocity_m_s",
)


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "nan"
    return f"{v:.6g}"


def combine(fits: list[Fit]) -> Fit:
    """Independent fits of one component (one per file) as one: each value the
    inverse-variance weighted mean, its standard error 1/√Σσ⁻²."""
    if len(fits) == 1:
        return fits[0]
    first = fits[0]
    est = []
    for e in first.estimates:
        vals = np.array([f[e.key].value for f in fits])
        sds = np.array([f[e.key].std for f in fits])
        if np.all(sds > 0):
            w = 1.0 / sds**2
            v, sd = float(np.sum(w * vals) / np.sum(w)), float(1.0 / np.sqrt(np.sum(w)))
        else:
            v, sd = float(np.mean(vals)), 0.0
        est.append(Estimate(e.key, v, sd, e.unit, f"{e.note}; weighted mean of {len(fits)} records"))
    nan = np.array([np.nan])
    return Fit(first.component, est,
               np.concatenate([np.append(f.t_s, nan) for f in fits]),
               np.concatenate([np.append(f.measured, nan) for f in fits]),
               np.concatenate([np.append(f.model, nan) for f in fits]),
               first.signal_label, first.display_scale,
               notes=[n for f in fits for n in f.notes], rig_fragment=first.rig_fragment)


def fit_toml(fit: Fit, sources: list[str]) -> str:
    """The identified values as a rig-file fragment, each commented with its standard error."""
    lines = [f"# pneumri identify fit --component {fit.component}", f"# from: {', '.join(sources)}",
             "# each value: ± one standard error; merge into a rig file (docs/identify.md)", ""]
    sections: dict[str, list[str]] = {}
    for e in fit.estimates:
        section, _, key = e.key.partition(".")
        if e.key in RIG_KEYS:
            sections.setdefault(section, []).append(f"{key} = {_fmt(e.value)}  # ± {_fmt(e.std)} {e.unit}: {e.note}")
        else:
            sections.setdefault(section, []).append(f"# {key} = {_fmt(e.value)} ± {_fmt(e.std)} {e.unit}: {e.note}")
    for key, value in fit.rig_fragment.items():
        section, _, name = key.partition(".")
        text = "[" + ", ".join(_fmt(v) for v in value) + "]" if isinstance(value, (list, tuple)) else _fmt(float(value))
        sections.setdefault(section, []).append(f"{name} = {text}")
    for section, body in sections.items():
        lines.append(f"[{section}]")
        lines.extend(body)
        lines.append("")
    return "\n".join(lines)


def report_md(fit: Fit, sources: list[str], figure: str) -> str:
    lines = [f"# Identification: {fit.component}", "", f"Data: {', '.join(f'`{s}`' for s in sources)}", "",
             "| parameter | value | standard error | unit | how |", "| --- | ---: | ---: | --- | --- |"]
    for e in fit.estimates:
        lines.append(f"| `{e.key}` | {_fmt(e.value)} | {_fmt(e.std)} | {e.unit} | {e.note} |")
    lines += ["", f"RMS residual: {_fmt(fit.rms_residual * fit.display_scale)} ({fit.signal_label}).", ""]
    lines += [f"- {n}" for n in fit.notes]
    lines += ["", f"![measured and model]({figure})", "",
              "Standard errors: s² (JᵀJ)⁻¹ of the least-squares residuals, plus the terms named in docs/identify.md.", ""]
    return "\n".join(lines)


def plot_fit(fit: Fit, path: Path) -> None:
    """Measured and model on one plot, residuals below (like the paper's Fig. 2)."""
    from pneumri.plots import _pyplot

    plt = _pyplot()
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    k = fit.display_scale
    breakaway_only = fit.signal_label.startswith("breakaway")
    style = dict(marker="o", ls="none") if breakaway_only else dict(lw=1.2)
    xs = fit.t_s * (1e3 if breakaway_only else 1.0)
    ax.plot(xs, fit.measured * k, color="k", label="measured", **style)
    ax.plot(xs, fit.model * k, color="C3", ls="--" if not breakaway_only else "-", lw=1.2, label="model")
    ax.set_ylabel(fit.signal_label)
    ax.set_title(f"{fit.component}: " + ", ".join(f"{e.key.split('.', 1)[-1]} {_fmt(e.value)}" for e in fit.estimates[:6]), fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend()
    resid = (fit.measured - fit.model) * k
    axr.plot(xs, resid, color="C0", lw=0.8, **({"marker": "o", "ls": "none"} if breakaway_only else {}))
    axr.axhline(0.0, color="k", lw=0.5)
    unit = fit.signal_label[fit.signal_label.find("["):] if "[" in fit.signal_label else ""
    axr.set_ylabel(f"residual {unit}")
    axr.set_xlabel("position [mm]" if breakaway_only else "time [s]")
    axr.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
