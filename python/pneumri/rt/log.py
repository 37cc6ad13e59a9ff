"""Reading the runner's MCAP logs.

A log holds `/pneumri/run` (rig, controller, profile), one `/pneumri/tick`
message per tick, `/pneumri/fault` records and, after a clean end,
`/pneumri/end`. Messages are JSON. A log whose writer was killed is read up
to its last complete chunk.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

from pneumri.errors import InputError
from pneumri.signals import SIGNALS

#: tick fields beyond the simulator's signals, with their display columns (name, column, scale)
RT_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("tick", "tick", 1.0),
    ("period", "period_s", 1.0),
    ("work", "work_s", 1.0),
    ("latency", "latency_s", 1.0),
    ("encoder_counts", "encoder_counts", 1.0),
    ("force_volts", "force_v", 1.0),
    ("overruns", "overruns", 1.0),
    ("read_status", "read_status", 1.0),
    ("supervisor", "supervisor", 1.0),
    ("valve1_pressure", "valve1_pressure_kpa", 1e-3),
    ("valve2_pressure", "valve2_pressure_kpa", 1e-3),
)


@dataclass
class Log:
    """The decoded content of a log."""

    run: dict[str, Any]
    ticks: list[dict[str, Any]]
    faults: list[dict[str, Any]]
    end: dict[str, Any] | None
    truncated: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def load(path: str | os.PathLike) -> Log:
    """Decodes every message of the log at `path` (tolerating a truncated tail)."""
    from mcap.reader import make_reader
    from mcap.exceptions import McapError

    if not os.path.isfile(path):
        raise InputError(f"log: got {str(path)!r}; allowed: an existing MCAP file written by `pneumri run`")
    run: dict[str, Any] = {}
    ticks: list[dict[str, Any]] = []
    faults: list[dict[str, Any]] = []
    end = None
    truncated = False
    with open(path, "rb") as f:
        # a stream reader does not need the summary section, so killed logs read too
        from mcap.stream_reader import StreamReader
        from mcap.records import Channel, Message

        channels: dict[int, str] = {}
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    doc = json.loads(rec.data)
                    if topic == "/pneumri/tick":
                        ticks.append(doc)
                    elif topic == "/pneumri/fault":
                        faults.append(doc)
                    elif topic == "/pneumri/run":
                        run = doc
                    elif topic == "/pneumri/end":
                        end = doc
        except (McapError, EOFError, ValueError, struct_error()) as exc:  # truncated tail of a killed writer
            truncated = True
            if not ticks and not run:
                raise InputError(f"log: {path}: not a readable MCAP log ({exc or 'empty file'}); allowed: an MCAP file written by `pneumri run --log`") from exc
    del make_reader
    return Log(run=run, ticks=ticks, faults=faults, end=end, truncated=truncated)


def struct_error():
    import struct

    return struct.error


def read_log(path: str | os.PathLike):
    """One row per tick as a pandas DataFrame, with the column names of a
    simulation's `trace.csv` (`t_s`, `position_mm`, `p1_kpa`, ...) plus the
    loop's own (`period_s`, `encoder_counts`, `overruns`, `supervisor`, ...).

    `df.attrs` holds `run` (rig, controller, profile), `faults` (records) and
    `truncated` (the writer did not finish the file).

    Examples
    --------
    >>> df = pneumri.read_log("run.mcap")          # doctest: +SKIP
    >>> df["position_mm"].iloc[-1]                  # doctest: +SKIP
    """
    import numpy as np
    import pandas as pd

    log = load(path)
    data: dict[str, Any] = {}
    for s in SIGNALS:
        data[s.column] = np.array([np.nan if (v := t.get(s.name)) is None else v for t in log.ticks], dtype=float) * s.scale
    for name, column, scale in RT_COLUMNS:
        values = [t.get(name) for t in log.ticks]
        if name == "supervisor":
            data[column] = values
        elif name in ("tick", "encoder_counts", "overruns", "read_status"):
            data[column] = np.array(values, dtype=np.int64)
        else:
            data[column] = np.array([np.nan if v is None else v for v in values], dtype=float) * scale
    df = pd.DataFrame(data)
    df.attrs["run"] = log.run
    df.attrs["faults"] = log.faults
    df.attrs["end"] = log.end
    df.attrs["truncated"] = log.truncated
    return df


def summary(path: str | os.PathLike) -> dict[str, Any]:
    """Ticks, overruns, period statistics, faults and step metrics of a log.

    Keys: `ticks`, `overruns`, `period_p50_s`, `period_p99_s`, `period_max_s`,
    `faults` (list of {t_s, tick, cause, message}), `steps` (metrics per step of
    the profile, lengths in mm), plus `expected_ticks`, `truncated`, `rig`,
    `controller`, `profile`.
    """
    import numpy as np

    from pneumri import _core
    from pneumri.trace import Metrics

    log = load(path)
    periods = np.array([t["period"] for t in log.ticks if t.get("period") is not None], dtype=float)
    ok = [t for t in log.ticks if t.get("supervisor") == "ok"]
    prof = log.run.get("profile", {})
    end_s = float(prof.get("end_s", 0.0))
    expected = int(np.floor(end_s * float(log.run.get("rate_hz", 500.0)) + 1e-9)) + 1 if prof else None
    if prof and end_s == 0.0 and log.end and log.end.get("expected_ticks") is not None:
        # live setpoints (`pneumri serve`): no profile end, the run lasted until it was stopped
        expected = int(log.end["expected_ticks"])
    steps: list[dict[str, Any]] = []
    if prof and ok:
        seg = []
        prev = float(prof["initial_m"])
        times = [float(t) for t, _ in prof["steps"]]
        for i, (t0, x) in enumerate(prof["steps"]):
            t1 = times[i + 1] if i + 1 < len(times) else end_s
            seg.append((float(t0), t1, prev, float(x)))
            prev = float(x)
        t = [float(r["t"]) for r in ok]
        x = [float(r["position"]) for r in ok]
        # the encoder count (the p2p's "reached the setpoint" band) from any tick off zero
        count_m = next((float(r["position"]) / float(r["encoder_counts"]) for r in ok if r.get("encoder_counts")), 0.0)
        x_true = [float(r["position_true"]) if r.get("position_true") is not None else math.nan for r in ok]
        m = Metrics.from_core(_core.rt_metrics(t, x, seg, count_m, x_true)).to_dict()
        steps = m["steps"]
    last_overruns = int(log.ticks[-1]["overruns"]) if log.ticks else 0

    def q(p: float) -> float | None:
        return float(np.quantile(periods, p)) if periods.size else None

    return {
        "ticks": len(log.ticks),
        "expected_ticks": expected,
        "overruns": int(log.end["overruns"]) if log.end else last_overruns,
        "period_p50_s": q(0.5),
        "period_p99_s": q(0.99),
        "period_max_s": float(periods.max()) if periods.size else None,
        "faults": [{"t_s": f.get("t"), "tick": f.get("tick"), "cause": f.get("cause"), "message": f.get("message")} for f in log.faults],
        "steps": steps,
        "truncated": log.truncated,
        "rig": log.run.get("rig"),
        "controller": log.run.get("controller"),
        "profile": prof.get("name"),
    }
