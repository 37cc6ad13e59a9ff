"""Figures: Fig. 6-style tracking plots and Fig. 2-style step responses.

Every axis gets its limits from the data it shows (all plotted samples inside,
with a small margin) and a label with its unit; the zoom of the 1 mm step is a
panel of its own beside each tracking plot, so it hides no data.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: margin around the data range, as a fraction of the range (so lines do not sit on the frame)
MARGIN = 0.05
#: the zoom shows this long before the step [s] (the setpoint's last hold, for reference) ...
ZOOM_BEFORE_S = 0.5
#: ... and at most this long after it [s]: Fig. 6(b)'s three SMC II cycles last about 1 s,
#: settling takes under 2 s for every shipped controller
ZOOM_AFTER_S = 3.0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _is_small_step(x0: float, x1: float) -> bool:
    """A step of about 1 mm (0.5-2 mm), the size Fig. 6 singles out."""
    return 0.5e-3 <= abs(x1 - x0) <= 2e-3


def zoom_step(profile) -> tuple[float, float, float, float] | None:
    """(t_start, t_end, from, to) of the profile's isolated step of about 1 mm
    (Fig. 6's 50.8 -> 51.8 mm), or None.

    A step inside a staircase of such steps (the insertion profile advances
    1 mm every 0.5 s) is no step response of its own, so it is not zoomed."""
    segs = profile.segments()
    for i, (t0, t1, x0, x1) in enumerate(segs):
        if not _is_small_step(x0, x1):
            continue
        neighbours = [segs[j] for j in (i - 1, i + 1) if 0 <= j < len(segs)]
        if any(_is_small_step(n[2], n[3]) for n in neighbours):
            continue
        return t0, t1, x0, x1
    return None


def _fit_limits(ax, xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]) -> None:
    """Axis limits that hold every finite sample of the plotted lines, with a margin."""
    def span(arrays):
        vals = np.concatenate([np.asarray(a, float).ravel() for a in arrays])
        vals = vals[np.isfinite(vals)]
        if vals.size == 0:
            return None
        lo, hi = float(vals.min()), float(vals.max())
        pad = MARGIN * (hi - lo) if hi > lo else max(abs(lo) * MARGIN, 1e-3)
        return lo - pad, hi + pad

    xl, yl = span(xs), span(ys)
    if xl is not None:
        ax.set_xlim(*xl)
    if yl is not None:
        ax.set_ylim(*yl)


def _label(trace) -> str:
    from pneumri.trace import controller_label

    return controller_label(trace.controller, getattr(trace, "controller_kind", None))


def _tracking_axes(ax, trace, title):
    t = trace["t"]
    sp, pos = trace["setpoint"] * 1e3, trace["position"] * 1e3
    ax.plot(t, sp, color="0.4", lw=1.0, ls="--", label="setpoint")
    ax.plot(t, pos, color="C0", lw=1.0, label="position")
    _fit_limits(ax, [t], [sp, pos])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    title = title or f"{_label(trace)} on {getattr(trace, 'rig_label', trace.rig)}, profile {trace.profile.name}"
    ax.set_title(title, fontsize=12 if len(title) < 80 else 9)  # every override is named, so titles can grow long
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _zoom_axes(ax, trace, step) -> None:
    """The 1 mm step on its own axes: limits from the data in the window, so an
    overshoot (SMC II's) is shown whole."""
    t0, t1, x0, x1 = step
    t = trace["t"]
    sel = (t >= t0 - ZOOM_BEFORE_S) & (t <= min(t1, t0 + ZOOM_AFTER_S))
    sp, pos = trace["setpoint"][sel] * 1e3, trace["position"][sel] * 1e3
    ax.plot(t[sel], sp, color="0.4", lw=1.0, ls="--")
    ax.plot(t[sel], pos, color="C0", lw=1.0)
    _fit_limits(ax, [t[sel]], [sp, pos])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    ax.set_title(f"zoom: {x0 * 1e3:.1f} → {x1 * 1e3:.1f} mm at {t0:g} s", fontsize=9)
    ax.grid(True, alpha=0.3)


def plot_tracking(traces: Sequence, path=None, *, title: str | None = None, ax=None):
    """One row per trace: position and setpoint against time (like Fig. 6) and,
    when the profile has an isolated ~1 mm step, a zoom of it in a panel of its
    own to the right. With `ax`, draws the first trace's tracking plot only.
    Saves to `path` if given."""
    plt = _pyplot()
    if ax is not None:
        _tracking_axes(ax, traces[0], title)
        return ax.figure
    n = len(traces)
    steps = [zoom_step(tr.profile) for tr in traces]
    zoom = any(s is not None for s in steps)
    fig, axes = plt.subplots(n, 2 if zoom else 1, figsize=(12 if zoom else 9, 3.2 * n), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1]} if zoom else None)
    letters = "abcdefgh"
    for i, tr in enumerate(traces):
        label = title if n == 1 else f"({letters[i % len(letters)]}) {_label(tr)}"  # one trace: its own title, or the default
        _tracking_axes(axes[i, 0], tr, label)
        if zoom:
            if steps[i] is not None:
                _zoom_axes(axes[i, 1], tr, steps[i])
            else:
                axes[i, 1].set_visible(False)
    if title and n > 1:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_step_responses(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], path=None, *, title: str = "step response",
                        measured: tuple[str, np.ndarray, np.ndarray] | None = None, note: str | None = None):
    """Normalized step responses (label, t, y) on one axis (like Fig. 2: "actual"
    and "model" together). `measured` (label, t, y) is drawn as black dots over
    the models; `note` is printed in a box under the plot (e.g. the eq. (5)
    parameters, or why a model overshoots)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8 if note else 4))
    xs, ys = [], []
    for i, (label, t, y) in enumerate(curves):
        ax.plot(t, y, lw=1.4 if i == 0 else 1.0, ls="-" if i == 0 else "--", label=label)
        xs.append(t)
        ys.append(y)
    if measured is not None:
        label, t, y = measured
        ax.plot(t, y, ls="none", marker="o", ms=3, color="k", label=label, markevery=max(1, len(t) // 150))
        xs.append(t)
        ys.append(y)
    _fit_limits(ax, xs, ys)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normalized response [-]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if note:
        fig.text(0.01, 0.01, note, fontsize=7.5, va="bottom", ha="left", wrap=True,
                 bbox={"boxstyle": "round", "facecolor": "0.95", "edgecolor": "0.7"})
        fig.tight_layout(rect=(0, 0.12, 1, 1))
    else:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_insertion(trace_ff, trace_no_ff, compensated, path=None, *, window=None, title: str = "needle insertion"):
    """A needle insertion (like Fig. 8(f), (h)): (a) the needle force against
    time — true, raw sensor reading and hysteresis-compensated reading; (b)
    position tracking with and without force feed-forward; (c) the sensor's
    force error, raw and compensated. `window` (t0, t1) shades the insertion."""
    plt = _pyplot()
    t = trace_ff["t"]
    true = trace_ff["force_external"]
    raw = trace_ff["force_raw"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 9.5), sharex=True)
    ax = axes[0]
    ax.plot(t, raw, color="C1", lw=0.8, alpha=0.8, label="sensor, raw")
    ax.plot(t, compensated, color="C2", lw=0.8, alpha=0.9, label="sensor, compensated")
    ax.plot(t, true, color="k", lw=1.2, label="true")
    ax.set_ylabel("needle force F_L along +x [N]")
    ax.set_title(f"(a) {title}: force (tissue resisting insertion is negative)")
    ax = axes[1]
    ax.plot(t, trace_ff["setpoint"] * 1e3, color="0.4", lw=1.0, ls="--", label="setpoint")
    ax.plot(t, trace_ff["position"] * 1e3, color="C0", lw=1.0, label="with force feed-forward")
    ax.plot(t, trace_no_ff["position"] * 1e3, color="C3", lw=1.0, alpha=0.8, label="without")
    ax.set_ylabel("position [mm]")
    ax.set_title("(b) position tracking")
    ax = axes[2]
    ax.plot(t, raw - true, color="C1", lw=0.8, label="raw − true")
    ax.plot(t, compensated - true, color="C2", lw=0.8, label="compensated − true")
    ax.set_ylabel("force error [N]")
    ax.set_xlabel("time [s]")
    ax.set_title("(c) sensor error, with and without hysteresis compensation")
    for ax in axes:
        _fit_limits(ax, [line.get_xdata() for line in ax.get_lines()], [line.get_ydata() for line in ax.get_lines()])
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if window is not None:
            ax.axvspan(window[0], window[1], color="0.9", zorder=0)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
