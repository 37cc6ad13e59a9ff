"""Benchmark: the fig6 run on the distributed-line plant against cells per line,
with the line at its own time step (`simulation.stepping = "event"`, the
default) and at every substep ("fixed"), and its cost relative to the paper's
foptd plant, timed in the same run on one core.

    .venv/bin/python bench/bench_line.py
"""

from __future__ import annotations

import math
import os
import platform
import time

import pneumri


def wall(rig, repeats: int = 1) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        pneumri.simulate(rig, "smc1", "fig6")
        best = min(best, time.perf_counter() - t0)
    return best


def line_step_s(rig) -> float:
    """The line's own step as the plant picks it (`line::substeps_per_line_step`): the most
    substeps within the line's stability limit that divide the control period."""
    h = 1.0 / rig["simulation.substep_hz"]
    n = round(rig["simulation.substep_hz"] / rig["control.rate_hz"])
    limit = pneumri._core.line_time_step_limit(rig._rig, length_m=rig["line.length_m"], diameter_m=rig["line.inner_diameter_m"], cells=rig["line.cells"])
    k = max([d for d in range(1, n + 1) if n % d == 0 and d * h <= limit] or [1])
    return k * h


def main() -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, one core used per run")
    base = pneumri.load_rig("desai2011")
    t_foptd = wall(base, 3)
    print(f"foptd plant: {t_foptd:7.3f} s for 67 s simulated ({67 / t_foptd:8.0f}x real time)")
    print("distributed plant, SMC I on fig6 (67 s simulated), best of 2:")
    print(f"  {'cells':>5s} {'line step':>10s} {'own step':>9s} {'x real':>7s} {'every substep':>13s} {'x real':>7s} {'speed-up':>8s} {'x foptd':>8s}")
    for cells in (10, 20, 40, 80):
        rig = base.with_overrides({"line.model": "distributed", "line.cells": cells})
        fixed = rig.with_overrides({"simulation.stepping": "fixed"})
        t_own, t_every = wall(rig, 2), wall(fixed, 2)
        step = f"{line_step_s(rig) * 1e3:.1f} ms"
        print(f"  {cells:5d} {step:>10s} {t_own:8.3f}s {67 / t_own:7.0f} {t_every:12.3f}s {67 / t_every:7.0f} "
              f"{t_every / t_own:7.2f}x {t_own / t_foptd:7.0f}x")


if __name__ == "__main__":
    main()
