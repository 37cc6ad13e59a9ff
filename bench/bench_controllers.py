"""Benchmark: the cost of one controller update (one 2 ms tick) for every
built-in controller, against a reference measured in the same run: the plant's
advance over one control period (20 substeps at 10 kHz).

    .venv/bin/python bench/bench_controllers.py [--repeats 5]

Each controller replays its own closed-loop Fig. 6 trace (33 500 ticks), so it
takes the decisions it takes in the loop; the best of the repeats is reported.
Target (issue 11): `precision` at most 2 us per update, so it runs at 2 kHz with room.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
TARGET_PRECISION_US = 2.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="runs per controller; the best is kept (default 5)")
    a = p.parse_args()
    if a.repeats < 1:
        print(f"error: --repeats {a.repeats}: must be a whole number >= 1", file=sys.stderr)
        return 2
    out = subprocess.run(
        ["cargo", "run", "--release", "--quiet", "-p", "pneumri-core", "--example", "controller_cost", "--", str(a.repeats)],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    print(f"{'controller':<12}{'update [us]':>12}{'plant period [us]':>19}{'ratio':>8}")
    ok = True
    for line in out.splitlines():
        name, update_ns, plant_ns = line.split()
        u, pl = float(update_ns) / 1e3, float(plant_ns) / 1e3
        print(f"{name:<12}{u:>12.3f}{pl:>19.3f}{u / pl:>8.3f}")
        if name == "precision" and u > TARGET_PRECISION_US:
            ok = False
    print(f"target: precision <= {TARGET_PRECISION_US} us per update: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
