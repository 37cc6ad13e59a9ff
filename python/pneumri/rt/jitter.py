"""A plain Python periodic loop, the reference the real-time loop's timing is
measured against (in `bench/bench_rt_jitter.py` and in the tests, to tell a
machine that cannot keep a period from a loop that does not)."""

from __future__ import annotations

import os
import threading
import time


def sleep_loop(rate_hz: float, seconds: float, fifo_priority: int = 0) -> dict:
    """Runs `time.sleep` to absolute deadlines at `rate_hz` for `seconds` in a
    thread (SCHED_FIFO at `fifo_priority` when > 0 and permitted; like the
    runner, a late loop skips to the next future deadline). Returns the
    periods [s], the ticks run and expected, and whether SCHED_FIFO was granted."""
    period = 1.0 / rate_hz
    out: dict = {}

    def body():
        fifo = False
        if fifo_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
                fifo = True
            except (PermissionError, OSError, AttributeError):
                pass
        n = int(seconds * rate_hz)
        periods = []
        t0 = time.monotonic()
        deadline = t0
        prev = t0
        ticks = 0
        k = 0
        while k < n:
            k += 1
            deadline = t0 + k * period
            dt = deadline - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            now = time.monotonic()
            periods.append(now - prev)
            prev = now
            ticks += 1
            late = time.monotonic() - deadline
            if late > period:
                k += int(late // period)
        out.update(periods_s=periods, ticks=ticks, expected_ticks=n, fifo=fifo)

    th = threading.Thread(target=body, name="pneumri-sleep-loop")
    th.start()
    th.join()
    return out
