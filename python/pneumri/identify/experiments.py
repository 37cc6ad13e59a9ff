"""Open-loop identification experiments as controllers: any object with
``update(t_s, measurement) -> u`` [Pa] runs in `pneumri.simulate` (and, once
the runtime takes Python controllers, on a rig).  P1 = Pn + u, P2 = Pn − u, so
the pneumatic force is (A1 + A2) u plus the rod bias; `balance_pa` is the u
that cancels the bias (zero net force)."""

from __future__ import annotations

import math

import numpy as np


def balance_pa(rig) -> float:
    """The command u [Pa] at which P1 A1 − P2 A2 = 0 (the rod bias cancelled)."""
    a1, a2 = rig["cylinder.cap_area_m2"], rig["cylinder.rod_side_area_m2"]
    nominal = rig["supply.nominal_pa"]
    if rig["supply.pressure_reference"] != "gauge":
        nominal -= rig["supply.atmospheric_pa"]
    return -nominal * (a1 - a2) / (a1 + a2)


class ForceRamp:
    """Breakaway ramp: the net force rises at `rate_n_s` (sign = direction) from
    zero until the slider has moved `stop_after_m`, then returns to zero."""

    def __init__(self, rig, rate_n_s: float, stop_after_m: float = 0.5e-3, start_s: float = 0.1):
        self.rate = rate_n_s
        self.stop_after = stop_after_m
        self.start = start_s
        self.area = rig["cylinder.cap_area_m2"] + rig["cylinder.rod_side_area_m2"]
        self.balance = balance_pa(rig)
        self.reset()

    def reset(self):
        self.x0 = None
        self.stopped = False

    def update(self, t_s, m):
        if self.x0 is None:
            self.x0 = m.position_m
        if abs(m.position_m - self.x0) > self.stop_after:
            self.stopped = True
        if self.stopped or t_s < self.start:
            return self.balance
        return self.balance + self.rate * (t_s - self.start) / self.area


class ForceStep:
    """A net force step of `force_n` at `at_s`, held."""

    def __init__(self, rig, force_n: float, at_s: float = 0.1):
        self.force = force_n
        self.at = at_s
        self.area = rig["cylinder.cap_area_m2"] + rig["cylinder.rod_side_area_m2"]
        self.balance = balance_pa(rig)

    def update(self, t_s, m):
        return self.balance + (self.force / self.area if t_s >= self.at else 0.0)


class MultiSine:
    """A sum of sines around u = `offset_pa` (Schroeder phases, low crest factor),
    peak about `amplitude_pa`."""

    def __init__(self, amplitude_pa: float, frequencies_hz=(0.3, 0.7, 1.5, 3.1, 6.3, 12.7, 25.0), offset_pa: float = 0.0):
        self.f = np.asarray(frequencies_hz, dtype=float)
        n = self.f.size
        self.phase = -math.pi * np.arange(n) * (np.arange(n) + 1) / n
        self.amp = amplitude_pa / math.sqrt(n) * math.sqrt(2.0) / 1.5
        self.offset = offset_pa

    def update(self, t_s, m):
        return self.offset + self.amp * float(np.sum(np.sin(2 * math.pi * self.f * t_s + self.phase)))


def run_open_loop(rig, controller, duration_s: float, initial_position_m: float | None = None):
    """Simulate `controller` on `rig` for `duration_s` from rest at `initial_position_m`
    (default: the rig's); returns the trace as a DataFrame (trace.csv columns)."""
    from pneumri import _core
    from pneumri.profiles import Profile
    from pneumri.simulation import simulate

    if initial_position_m is not None:
        overrides = {"piston.initial_position_m": float(initial_position_m)}
        # the phantom must stay in front of the needle for the rig to be valid
        if rig.to_dict().get("tissue"):
            overrides["tissue.surface_distance_m"] = min(rig["tissue.surface_distance_m"],
                                                         0.5 * (rig["cylinder.stroke_m"] - float(initial_position_m)))
        rig = rig.with_overrides(overrides)
    x0 = rig["piston.initial_position_m"]
    profile = Profile(_core.Profile.from_steps("identify", x0, [], float(duration_s)))
    return simulate(rig, controller, profile, tissue=False).to_pandas()
