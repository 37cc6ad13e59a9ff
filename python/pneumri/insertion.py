"""Needle insertion runs: force-sensing and tracking metrics (docs/force.md).

A run with the phantom (``simulate(..., tissue=True)`` or the ``insertion``
profile) records the true needle force ``force_external``, the sensor's raw
reading ``force_raw`` and what the controller got, ``force_measured``.
`insertion_metrics` compares the raw and the compensated readings with the
true force, and the position error of a run with force feed-forward with one
without it, over the *insertion window*: from the first to the last sample at
which the needle touches the phantom (in either run).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pneumri.errors import InputError


def compensated_force(trace, rig, compensate_hysteresis: bool) -> np.ndarray:
    """The hysteresis-compensated sensor reading of `trace` [N].

    When the run compensated in the loop it is what the controller got
    (``force_measured``); otherwise the rig's force sensor model compensates
    the raw reading (the core's exact PI inverse of the ``[force_sensor]``
    frame, from the same unloaded state: the same computation as in the loop).
    """
    if compensate_hysteresis:
        return np.asarray(trace["force_measured"], dtype=float)
    from pneumri import _core

    raw = np.ascontiguousarray(trace["force_raw"], dtype=float)
    return np.asarray(_core.force_sensor_compensate(rig._rig, raw), dtype=float)


def insertion_window(*traces) -> tuple[float, float]:
    """(first, last) time at which the needle touches the phantom in any of `traces` [s]."""
    t = np.asarray(traces[0]["t"], dtype=float)
    touching = np.zeros(len(t), dtype=bool)
    for tr in traces:
        f = np.asarray(tr["force_external"], dtype=float)
        if len(f) != len(t):
            raise InputError("traces: got runs of different lengths; allowed: runs over the same profile")
        touching |= np.isfinite(f) & (f != 0.0)
    if not touching.any():
        raise InputError("tissue: got a run in which the needle never touches the phantom; allowed: a profile that reaches tissue.surface_distance_m")
    idx = np.flatnonzero(touching)
    return float(t[idx[0]]), float(t[idx[-1]])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def insertion_metrics(trace_ff, trace_no_ff, compensated: np.ndarray) -> dict[str, Any]:
    """Force and tracking errors over the insertion window.

    Parameters
    ----------
    trace_ff
        The run with force feed-forward (its sensor readings are scored).
    trace_no_ff
        The same run with the controller's ``force_feedforward = false``.
    compensated
        The compensated reading of `trace_ff` (see `compensated_force`) [N].

    Returns
    -------
    dict
        ``force_rms_error_raw_n``, ``force_rms_error_compensated_n``,
        ``force_error_ratio`` (raw / compensated), ``force_peak_n`` (largest
        true force magnitude), ``position_rms_error_ff_mm``,
        ``position_rms_error_no_ff_mm``, ``insertion_window_s`` [start, end].
    """
    t0, t1 = insertion_window(trace_ff, trace_no_ff)
    t = np.asarray(trace_ff["t"], dtype=float)
    sel = (t >= t0) & (t <= t1)
    true = np.asarray(trace_ff["force_external"], dtype=float)[sel]
    raw = np.asarray(trace_ff["force_raw"], dtype=float)[sel]
    comp = np.asarray(compensated, dtype=float)[sel]
    err_raw, err_comp = _rms(raw - true), _rms(comp - true)

    def pos_rms(tr) -> float:
        e = (np.asarray(tr["position"], dtype=float) - np.asarray(tr["setpoint"], dtype=float))[sel]
        return _rms(e) * 1e3

    return {
        "force_rms_error_raw_n": err_raw,
        "force_rms_error_compensated_n": err_comp,
        "force_error_ratio": err_raw / err_comp if err_comp > 0 else None,
        "force_peak_n": float(np.max(np.abs(true))),
        "position_rms_error_ff_mm": pos_rms(trace_ff),
        "position_rms_error_no_ff_mm": pos_rms(trace_no_ff),
        "insertion_window_s": [t0, t1],
    }
