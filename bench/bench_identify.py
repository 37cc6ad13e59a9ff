"""Benchmark: wall time of each identification fit, against what a user would
otherwise write — scipy.optimize.curve_fit on a model simulated with
scipy.signal.lsim (pressures) or scipy.integrate.solve_ivp (the slider), on the
same data, timed in the same run.

    .venv/bin/python bench/bench_identify.py

Last: the wall time of a whole `identify run` on a lock-step virtual rig,
against the experiments' own duration (what a real rig takes, in real time).

The data are the plant's (the tests' truth: valve 35 rad/s / 0.7, line 20 rad/s
/ 0.35 / 40 ms, mass 0.9 kg, friction 0.9 / 0.5 / 0.6 / 0.025 with a map),
4 s of multi-sine at 500 Hz with 0.3 kPa of noise, 10 breakaway ramps and 6
force steps.  The references are given the true delay and a start near the
truth, so they do less than the fits (which search the delay and start blind).
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
from scipy import integrate, optimize, signal

import pneumri
from pneumri.identify import MotionRun, fit_friction, fit_line, fit_valve, fit_valve_line
from pneumri.identify.experiments import ForceRamp, ForceStep, MultiSine, run_open_loop

VALVE = {"valve.pole_rad_s": 35.0, "valve.hf_gain": 0.7}
LINE = {"line.pole_rad_s": 20.0, "line.hf_gain": 0.35, "line.delay_s": 0.04}
FRICTION = {"piston.mass_kg": 0.9, "friction.coulomb_n": 0.9, "friction.viscous_n_s_per_m": 0.5, "friction.stribeck_n": 0.6,
            "friction.stribeck_velocity_m_s": 0.025, "friction.position_m": [0.02, 0.05, 0.08, 0.11, 0.14],
            "friction.scale": [1.0, 0.7, 1.25, 0.85, 1.1]}


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def pressure_data(overrides, seed):
    rig = pneumri.load_rig("desai2011", overrides=overrides)
    df = run_open_loop(rig, MultiSine(20e3), 4.0)
    y = df["p1_kpa"].to_numpy() * 1e3 + np.random.default_rng(seed).normal(0, 300.0, len(df))
    return df["t_s"].to_numpy(), df["valve1_command_kpa"].to_numpy() * 1e3, y


def lsim_model(t, u, stages, delay):
    num, den = np.array([1.0]), np.array([1.0])
    for p, g in stages:
        num, den = np.polymul(num, [g, p]), np.polymul(den, [1.0, p])
    shifted = np.interp(t - delay, t, u, left=u[0])
    u0 = u[0]
    _, y, _ = signal.lsim((num, den), shifted - u0, t)
    return y + u0


def reference_pressure(t, u, y, n_stages, delay):
    def f(_, *x):
        stages = [(x[2 * i], x[2 * i + 1]) for i in range(n_stages)]
        return lsim_model(t, u, stages, delay)
    p0 = [40.0, 0.6, 25.0, 0.4][: 2 * n_stages]
    return optimize.curve_fit(f, t, y, p0=p0)


def reference_slider(runs, pos, scale):
    t_all = np.concatenate([r.t_s for r in runs])

    def f(_, m, fc, b, fs, vs):
        out = []
        for r in runs:
            static = np.interp(r.position_m[0], pos, scale) * (fc + fs)
            k = int(np.argmax(np.abs(r.force_n) > static))
            sign = np.sign(r.force_n[k])

            def rhs(tt, s):
                x, v = s
                sp = abs(v)
                fr = np.interp(x, pos, scale) * (fc + fs * np.exp(-(sp / vs) ** 2) + b * sp)
                return [v, (np.interp(tt, r.t_s, r.force_n) - sign * fr) / m]

            sol = integrate.solve_ivp(rhs, (r.t_s[k], r.t_s[-1]), [r.position_m[0], 0.0], t_eval=r.t_s[k:], max_step=2e-3)
            x = np.full(r.t_s.size, r.position_m[0])
            x[k: k + sol.y.shape[1]] = sol.y[0]
            out.append(np.clip(x, 0.0, 0.1524))
        return np.concatenate(out)

    y = np.concatenate([r.position_m for r in runs])
    return optimize.curve_fit(f, t_all, y, p0=[1.0, 0.8, 0.4, 0.5, 0.03], bounds=(1e-4, 10.0))


def main() -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}")
    cases = [
        ("valve", {**VALVE, "line.hf_gain": 1.0, "line.delay_s": 0.0}, fit_valve, 1, 0.0),
        ("line", {"valve.hf_gain": 1.0, **LINE}, fit_line, 1, 0.04),
        # the chain alone has two valve/line splits (docs/identify.md): the valve is given, the line fitted
        ("valve+line", {**VALVE, **LINE}, lambda t, u, y: fit_valve_line(t, u, y, valve=(35.0, 0.7)), 2, 0.04),
    ]
    print(f"{'component':12s} {'fit [s]':>9s} {'curve_fit [s]':>14s} {'ratio':>7s}")
    for name, overrides, fit, n, delay in cases:
        t, u, y = pressure_data(overrides, 1)
        t_fit, _ = timed(lambda: fit(t, u, y))
        t_ref, _ = timed(lambda: reference_pressure(t, u, y, n, delay))
        print(f"{name:12s} {t_fit:9.3f} {t_ref:14.3f} {t_fit / t_ref:7.2f}")
    rig = pneumri.load_rig("desai2011", overrides={**FRICTION, **VALVE, **LINE})
    a1, a2 = rig["cylinder.cap_area_m2"], rig["cylinder.rod_side_area_m2"]

    def motion(df):
        return MotionRun(df["t_s"].to_numpy(), df["position_mm"].to_numpy() * 1e-3,
                         df["p1_kpa"].to_numpy() * 1e3 * a1 - df["p2_kpa"].to_numpy() * 1e3 * a2)

    ramps = [motion(run_open_loop(rig, ForceRamp(rig, 0.5 * d), 6.0, x0)) for x0 in FRICTION["friction.position_m"] for d in (1, -1)]
    steps = [motion(run_open_loop(rig, ForceStep(rig, d * f), 1.5, x0)) for x0, d in ((0.01, 1), (0.142, -1)) for f in (1.8, 2.3, 3.0)]
    t_fit, fit = timed(lambda: fit_friction(ramps + steps, count_m=rig["encoder.count_m"], stroke_m=rig["cylinder.stroke_m"]))
    pos = np.array(fit.rig_fragment["friction.position_m"])
    scale = np.array(fit.rig_fragment["friction.scale"])
    t_ref, _ = timed(lambda: reference_slider(steps, pos, scale))
    print(f"{'friction':12s} {t_fit:9.3f} {t_ref:14.3f} {t_fit / t_ref:7.2f}   (fit: map + eq. (9) + mass; reference: eq. (9) + mass, map given)")
    bench_identify_run()


def bench_identify_run() -> None:
    """`pneumri identify run` on a self-started lock-step virtual rig (desai2011): its wall
    time against the experiments' own duration (the wall time on a real rig, paced in
    real time), and the fits' share of it."""
    import tempfile
    from pathlib import Path

    import pneumri.identify.run as run_mod
    from pneumri.identify import friction, pressure

    spent = {"fits": 0.0}

    def timing(fn):
        def wrapped(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent["fits"] += time.perf_counter() - t0
        return wrapped

    originals = (pressure.fit_valve, pressure.fit_line, friction.fit_friction)
    pressure.fit_valve, pressure.fit_line, friction.fit_friction = (timing(f) for f in originals)
    planned = []
    original_run_one = run_mod._run_one

    def run_one(rig, exp, *a, **k):
        planned.append(exp.duration_s)
        return original_run_one(rig, exp, *a, **k)

    run_mod._run_one = run_one
    try:
        with tempfile.TemporaryDirectory() as tmp:
            wall, _ = timed(lambda: run_mod.identify_run(pneumri.load_rig("desai2011"), list(run_mod.EXPERIMENTS), backend="virtual",
                                                         address=None, logs_dir=Path(tmp), lockstep=True, progress=False))
    finally:
        pressure.fit_valve, pressure.fit_line, friction.fit_friction = originals
        run_mod._run_one = original_run_one
    experiment_s = sum(planned)
    print(f"identify run (virtual rig, lock-step): {len(planned)} experiments, {experiment_s:.1f} s of experiment time, "
          f"wall {wall:.1f} s (ratio {wall / experiment_s:.2f} of real time), fits {spent['fits']:.1f} s")


if __name__ == "__main__":
    main()
