"""Robustness sweeps: one controller's defaults on many perturbed rigs.

The factors scale the moving mass, the line delay and the friction levels
(eq. (9)'s Coulomb, Stribeck and viscous terms together) of a base rig. The
controller is built for the *base* rig (it does not know the perturbation),
which is what robustness means for a real rig whose mass or friction is not
known exactly.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from pneumri.errors import InputError

FRICTION_KEYS = ("friction.coulomb_n", "friction.stribeck_n", "friction.viscous_n_s_per_m")


@dataclass(frozen=True)
class Case:
    mass: float
    delay: float
    friction: float
    kind: str  # "nominal", "corner" or "random"


def cases(spread: float, random: int, seed: int = 0) -> list[Case]:
    """The nominal rig, the 8 corners of ±spread, and `random` uniform interior points."""
    if not (0.0 <= spread < 1.0):
        raise InputError(f"--spread: got {spread}; allowed: a fraction in [0, 1), e.g. 0.4 for ±40 %")
    if random < 0:
        raise InputError(f"--random: got {random}; allowed: a count >= 0")
    if not (isinstance(seed, int) and 0 <= seed < 2**63):
        raise InputError(f"--seed: got {seed}; allowed: an integer in [0, 2**63 - 1]")
    out = [Case(1.0, 1.0, 1.0, "nominal")]
    lo, hi = 1.0 - spread, 1.0 + spread
    out += [Case(m, d, f, "corner") for m, d, f in itertools.product((lo, hi), repeat=3)]
    rng = np.random.default_rng(seed)
    out += [Case(*map(float, rng.uniform(lo, hi, 3)), "random") for _ in range(random)]
    return out


def perturbed(rig, case: Case):
    over = {"piston.mass_kg": rig["piston.mass_kg"] * case.mass, "line.delay_s": rig["line.delay_s"] * case.delay}
    for k in FRICTION_KEYS:
        over[k] = rig[k] * case.friction
    return rig.with_overrides(over)


def run_sweep(rig, controller: str, profile, spread: float = 0.4, random: int = 0, seed: int = 0):
    """Metrics of `controller` (built for `rig`) on each perturbed rig.

    Returns a pandas DataFrame, one row per case: the factors, the largest final
    error and peak-to-peak oscillation over the profile's steps [mm], whether
    every step came to rest, and `within_1mm` (every step's final error < 1 mm).
    """
    import pandas as pd

    from pneumri import _core
    from pneumri.controllers import load_controller
    from pneumri.profiles import load_profile

    profile = load_profile(profile)
    cfg = load_controller(controller)
    cs = cases(spread, random, seed)
    rigs = [perturbed(rig, c) for c in cs]
    results = _core.simulate_batch_known([r._rig for r in rigs], rig._rig, cfg._cfg, profile._profile)
    rows = []
    for c, res in zip(cs, results):
        m = res["metrics"]
        rows.append({
            "case": c.kind, "mass_factor": c.mass, "delay_factor": c.delay, "friction_factor": c.friction,
            "max_final_error_mm": m["max_final_error_m"] * 1e3,
            "max_p2p_oscillation_mm": m["max_p2p_oscillation_m"] * 1e3,
            "all_settled": m["all_settled"],
            "within_1mm": m["max_final_error_m"] < 1e-3,
        })
    return pd.DataFrame(rows)
