"""Figures: Fig. 6-style tracking plots and Fig. 2-style step responses."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _one_mm_step(trace) -> tuple[float, float, float] | None:
    """(t_start, from, to) of the first step of about 1 mm, if the profile has one."""
    for t0, _t1, x0, x1 in trace.profile.segments():
        if 0.5e-3 <= abs(x1 - x0) <= 2e-3:
            return t0, x0, x1
    return None


def _tracking_axes(ax, trace, title):
    t = trace["t"]
    ax.plot(t, trace["setpoint"] * 1e3, color="0.4", lw=1.0, ls="--", label="setpoint")
    ax.plot(t, trace["position"] * 1e3, color="C0", lw=1.0, label="position")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    ax.set_title(title or f"{trace.controller.upper()} on {trace.rig}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center right", fontsize=8)
    step = _one_mm_step(trace)
    if step is not None:
        t0, x0, x1 = step
        ins = ax.inset_axes([0.07, 0.52, 0.3, 0.4])
        sel = (t >= t0 - 1.0) & (t <= t0 + 5.0)
        ins.plot(t[sel], trace["setpoint"][sel] * 1e3, color="0.4", lw=1.0, ls="--")
        ins.plot(t[sel], trace["position"][sel] * 1e3, color="C0", lw=1.0)
        lo, hi = min(x0, x1) * 1e3 - 1.0, max(x0, x1) * 1e3 + 1.0
        ins.set_ylim(lo, hi)
        ins.set_title(f"{abs(x1 - x0) * 1e3:.0f} mm step", fontsize=7)
        ins.tick_params(labelsize=6)
        ins.grid(True, alpha=0.3)


def plot_tracking(traces: Sequence, path=None, *, title: str | None = None, ax=None):
    """One panel per trace: position and setpoint against time (like Fig. 6),
    each with a zoomed inset of the 1 mm step. Saves to `path` if given."""
    plt = _pyplot()
    if ax is not None:
        _tracking_axes(ax, traces[0], title)
        return ax.figure
    n = len(traces)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.2 * n), squeeze=False)
    letters = "abcdefgh"
    for i, (axis, tr) in enumerate(zip(axes[:, 0], traces)):
        label = title if (title and n == 1) else f"({letters[i]}) {tr.controller.upper()}"
        _tracking_axes(axis, tr, label)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_step_responses(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], path=None, *, title: str = "step response"):
    """Normalized step responses (label, t, y) on one axis (like Fig. 2)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (label, t, y) in enumerate(curves):
        ax.plot(t, y, lw=1.4 if i == 0 else 1.0, ls="-" if i == 0 else "--", label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normalized response [-]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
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
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if window is not None:
            ax.axvspan(window[0], window[1], color="0.9", zorder=0)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
