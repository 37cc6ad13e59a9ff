"""Benchmark: the fig6 run on the distributed-line plant against cells per line,
and its cost relative to the paper's foptd plant, timed in the same run.

    .venv/bin/python bench/bench_line.py
"""

from __future__ import annotations

import os
import platform
import time

import pneumri


def wall(rig) -> float:
    t0 = time.perf_counter()
    pneumri.simulate(rig, "smc1", "fig6")
    return time.perf_counter() - t0


def main() -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, one core used per run")
    base = pneumri.load_rig("desai2011")
    t_foptd = min(wall(base) for _ in range(3))
    print(f"foptd plant          : {t_foptd:7.3f} s for 67 s simulated ({67 / t_foptd:8.0f}x real time)")
    for cells in (10, 20, 40, 80):
        rig = base.with_overrides({"line.model": "distributed", "line.cells": cells})
        t = wall(rig)
        print(f"distributed, {cells:2d} cells: {t:7.3f} s ({67 / t:6.1f}x real time, {t / t_foptd:6.0f}x the foptd cost)")


if __name__ == "__main__":
    main()
