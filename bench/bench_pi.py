"""Benchmark: Prandtl–Ishlinskii model and its inverse, Rust core vs numpy.

50 play operators over 10^6 samples, the forward model and then its exact
inverse on the forward output, timed for the compiled core (through
`pneumri._core.PlayHysteresis`) and for the straightforward numpy
implementation (`pneumri.force._reference`, a Python loop over samples
vectorised over operators) in the same run.  Prints both times, the ratio
(target >= 20x) and the machine.

Usage: python bench/bench_pi.py [--samples N] [--operators M] [--repeat R]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np


def best_of(repeat: int, fn):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1_000_000)
    parser.add_argument("--operators", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3, help="best of R runs for the core (numpy runs once)")
    args = parser.parse_args(argv)

    try:
        from pneumri import _core
        _core.PlayHysteresis
    except (ImportError, AttributeError):
        print("the compiled core (pneumri._core.PlayHysteresis) is not built; run maturin develop --release",
              file=sys.stderr)
        return 1
    from pneumri.force import _reference as ref
    from pneumri.force.model import PrandtlIshlinskii

    rng = np.random.default_rng(0)
    n, m = args.samples, args.operators
    k = np.arange(n)
    x = 10.0 * np.sin(2 * np.pi * k / 5000) * (0.5 + 0.5 * np.sin(2 * np.pi * k / 77_777)) + rng.normal(0, 0.05, n)
    r = np.arange(m) * (10.0 / m)
    w = np.r_[1.0, rng.uniform(0.0, 0.1, m - 1)]
    model = PrandtlIshlinskii(r, w)
    inv = model.inverse()
    z_inv0 = np.asarray(inv.initial_state_for(0.0))

    def rust():
        y = _core.PlayHysteresis(list(r), list(w)).apply(x)
        xb = _core.PlayHysteresis(list(inv.thresholds), list(inv.weights), list(z_inv0), inv.offset).apply(y)
        return y, xb

    def numpy_ref():
        y, _ = ref.pi_apply(x, r, w)
        xb, _ = ref.pi_apply(y, inv.thresholds, inv.weights, z_inv0, inv.offset)
        return y, xb

    t_rust, (y_r, xb_r) = best_of(args.repeat, rust)
    t_np, (y_n, xb_n) = best_of(1, numpy_ref)
    agree = float(max(np.max(np.abs(y_r - y_n)), np.max(np.abs(xb_r - xb_n))))
    roundtrip = float(np.max(np.abs(xb_r - x)))

    print(f"machine: {platform.platform()}, {platform.machine()}, {platform.processor() or 'cpu ?'}, "
          f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}, numpy {np.__version__}")
    print(f"PI model + inverse, {m} operators, {n} samples")
    print(f"rust core : {t_rust:8.3f} s  ({t_rust / (2 * n) * 1e9:6.1f} ns/sample per model)")
    print(f"numpy ref : {t_np:8.3f} s  ({t_np / (2 * n) * 1e9:6.1f} ns/sample per model)")
    ratio = t_np / t_rust
    print(f"ratio     : {ratio:8.1f}x  (target >= 20x: {'met' if ratio >= 20 else 'NOT met'})")
    print(f"max |rust - numpy| = {agree:.3g}, max |inverse(model(x)) - x| = {roundtrip:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
