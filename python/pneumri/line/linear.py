"""Classic small-signal theory of a dissipative pneumatic line, as a reference.

The line is a rigid tube of length L and inner radius r = D/2 filled with gas at
a mean absolute pressure P̄ and temperature T (density ρ̄ = P̄/(R T), kinematic
viscosity ν = μ/ρ̄, adiabatic sound speed c0 = √(γ R T)).  Small perturbations of
the pressure p and of the volume flow Q obey, in the Laplace domain
(Iberall 1950; Nichols 1962; Brown 1962),

    −dp/dx = Z(s) Q,        −dQ/dx = Y(s) p,

with the series impedance and shunt admittance per unit length

    Z(s) = (ρ̄ s / A) · F_v(s),     F_v = −J0(k_v r) / J2(k_v r),   k_v = i √(s/ν),
    Y(s) = (A s / (ρ̄ c0²)) · F_t(s), F_t = γ + (γ − 1) J2(k_t r) / J0(k_t r),
                                                                   k_t = i √(σ s/ν),

σ the Prandtl number.  F_v → 1 + 8ν/(s r²)·… at low frequency (laminar
resistance 32 μ/D² and the 4/3 inertance of the parabolic profile), → 1 at high
frequency; F_t → γ (isothermal compliance) at low frequency and → 1 (adiabatic)
at high frequency.  The propagation operator and the characteristic impedance
are

    Γ(s) = √(Z Y) = (s/c0) √(F_v F_t),     Z_c(s) = √(Z/Y) = (ρ̄ c0/A) √(F_v/F_t).

The four-pole (transmission-matrix) relation between the inlet (x = 0) and the
end (x = L) is

    [p_in]   [ cosh ΓL      Z_c sinh ΓL ] [p_end]
    [Q_in] = [ sinh ΓL / Z_c   cosh ΓL  ] [Q_end].

A rigid end volume V filled polytropically with index n (1 = isothermal,
γ = adiabatic) takes Q_end = Y_V p_end with Y_V = s V / (n P̄) (from
V dp/dt = n P̄ Q), hence

    P_end / P_in (s) = 1 / (cosh ΓL + Z_c Y_V sinh ΓL).

It is evaluated as 2 e^{−ΓL} / (1 + e^{−2ΓL} + Z_c Y_V (1 − e^{−2ΓL})), which does
not overflow at high frequency.  All quantities are SI; pressures absolute.

The step response is obtained by inverting H(s)/s numerically with a Fourier
series along the Bromwich line Re s = a (Dubner–Abate / Durbin), with Lanczos σ
factors against the Gibbs oscillation; unlike Talbot's contour this handles the
pure delay of the line (the response is zero before L/c0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import special

from pneumri.errors import InputError

__all__ = [
    "Gas",
    "AIR",
    "transfer_function",
    "frequency_response",
    "step_response",
    "invert_laplace",
    "first_crossing",
]


def _positive(field: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise InputError(f"{field}: got {value}; allowed: a finite number > 0")
    return v


@dataclass(frozen=True)
class Gas:
    """Properties of the gas in the line (SI units)."""

    gas_constant_j_kg_k: float = 287.05
    heat_capacity_ratio: float = 1.4
    viscosity_pa_s: float = 1.81e-5
    temperature_k: float = 293.0
    prandtl_number: float = 0.71

    def __post_init__(self) -> None:
        for name in ("gas_constant_j_kg_k", "heat_capacity_ratio", "viscosity_pa_s", "temperature_k", "prandtl_number"):
            _positive(f"gas.{name}", getattr(self, name))
        if not 1.0 <= self.heat_capacity_ratio <= 5.0 / 3.0:
            raise InputError(f"gas.heat_capacity_ratio: got {self.heat_capacity_ratio}; allowed: a number in [1, 5/3]")

    @property
    def sound_speed_m_s(self) -> float:
        """Adiabatic sound speed √(γ R T), m/s."""
        return float(np.sqrt(self.heat_capacity_ratio * self.gas_constant_j_kg_k * self.temperature_k))


#: Standard air at 20 °C (the values of the project's default rig).
AIR = Gas()


def _polytropic_index(n: float | str, gas: Gas) -> float:
    if isinstance(n, str):
        if n == "isothermal":
            return 1.0
        if n == "adiabatic":
            return gas.heat_capacity_ratio
        raise InputError(f"polytropic_index: got {n!r}; allowed: 'isothermal', 'adiabatic' or a number in [1, 5/3]")
    v = float(n)
    if not (np.isfinite(v) and 1.0 <= v <= 5.0 / 3.0):
        raise InputError(f"polytropic_index: got {n}; allowed: 'isothermal', 'adiabatic' or a number in [1, 5/3]")
    return v


def _bessel_ratio_20(z: np.ndarray) -> np.ndarray:
    """J2(z)/J0(z) for complex z, with exponentially scaled Bessel functions."""
    return special.jve(2, z) / special.jve(0, z)


def transfer_function(
    s,
    length_m: float,
    diameter_m: float,
    mean_pressure_abs_pa: float,
    end_volume_m3: float,
    gas: Gas = AIR,
    *,
    polytropic_index: float | str = "adiabatic",
):
    """P_end/P_in(s) of a dissipative line ending in a volume (see the module doc).

    `s` is a complex scalar or array (rad/s); `end_volume_m3` may be 0 (closed
    end); `polytropic_index` is the end volume's n: 'isothermal', 'adiabatic'
    (= γ) or a number in [1, 5/3].  H(0) = 1.
    """
    length = _positive("line.length_m", length_m)
    radius = 0.5 * _positive("line.inner_diameter_m", diameter_m)
    p_mean = _positive("line.mean_pressure_abs_pa", mean_pressure_abs_pa)
    volume = float(end_volume_m3)
    if not (np.isfinite(volume) and volume >= 0.0):
        raise InputError(f"line.end_volume_m3: got {end_volume_m3}; allowed: a finite number >= 0")
    n = _polytropic_index(polytropic_index, gas)

    s_arr = np.asarray(s, dtype=complex)
    scalar = s_arr.ndim == 0
    s_arr = np.atleast_1d(s_arr)
    out = np.ones_like(s_arr)
    nz = s_arr != 0
    sv = s_arr[nz]

    g = gas.heat_capacity_ratio
    rho = p_mean / (gas.gas_constant_j_kg_k * gas.temperature_k)
    nu = gas.viscosity_pa_s / rho
    c0 = gas.sound_speed_m_s
    area = np.pi * radius * radius

    z_v = 1j * radius * np.sqrt(sv / nu)
    z_t = 1j * radius * np.sqrt(gas.prandtl_number * sv / nu)
    f_v = -1.0 / _bessel_ratio_20(z_v)
    f_t = g + (g - 1.0) * _bessel_ratio_20(z_t)

    gamma_l = (sv / c0) * np.sqrt(f_v * f_t) * length
    z_c = (rho * c0 / area) * np.sqrt(f_v / f_t)
    y_v = sv * volume / (n * p_mean)
    e1 = np.exp(-gamma_l)
    e2 = e1 * e1
    out[nz] = 2.0 * e1 / ((1.0 + e2) + z_c * y_v * (1.0 - e2))
    return out[0] if scalar else out


def frequency_response(f_hz, length_m, diameter_m, mean_pressure_abs_pa, end_volume_m3, gas: Gas = AIR, *, polytropic_index="adiabatic"):
    """(magnitude, phase in degrees, unwrapped along `f_hz`) of P_end/P_in at s = 2πi f."""
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    h = transfer_function(2j * np.pi * f, length_m, diameter_m, mean_pressure_abs_pa, end_volume_m3, gas, polytropic_index=polytropic_index)
    return np.abs(h), np.degrees(np.unwrap(np.angle(h)))


def invert_laplace(
    transform: Callable[[np.ndarray], np.ndarray],
    t_s,
    *,
    terms: int = 8192,
    half_period_s: float | None = None,
    damping: float = 10.0,
) -> np.ndarray:
    """f(t) from its Laplace transform F(s), for t >= 0 (f(t < 0) = 0 assumed).

    Fourier series of e^{−a t} f(t) on [0, 2T) (trapezoid rule on the Bromwich
    line Re s = a, spacing π/T):

        f(t) ≈ (e^{a t}/T) [ F(a)/2 + Σ_{k=1}^{K} σ_k Re(F(a + i kπ/T) e^{i kπ t/T}) ],

    σ_k = sinc(k/(K+1)) (Lanczos).  The wrap-around error is
    Σ_j e^{−2 j a T} f(t + 2 j T), about e^{−2 damping}·|f| with a = damping/T;
    T defaults to 2·max(t) so that the truncation error is amplified by at most
    e^{damping/2}.  `transform` must accept a complex array.
    """
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return np.zeros_like(t)
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise InputError("t_s: got a negative or non-finite time; allowed: finite times >= 0")
    t_max = float(np.max(t))
    big_t = half_period_s if half_period_s is not None else 2.0 * max(t_max, 1e-12)
    a = damping / big_t
    k = np.arange(1, terms + 1)
    s = a + 1j * np.pi * k / big_t
    fk = np.asarray(transform(s), dtype=complex) * np.sinc(k / (terms + 1.0))
    f0 = complex(np.asarray(transform(np.array([a + 0j])), dtype=complex)[0]).real
    flat = t.ravel()
    out = np.empty_like(flat)
    chunk = max(1, 2_000_000 // terms)
    w = np.pi * k / big_t
    for i in range(0, flat.size, chunk):
        tt = flat[i : i + chunk]
        series = (np.exp(1j * np.outer(tt, w)) @ fk).real
        out[i : i + chunk] = np.exp(a * tt) / big_t * (0.5 * f0 + series)
    return out.reshape(t.shape)


def step_response(
    t_s,
    length_m: float,
    diameter_m: float,
    mean_pressure_abs_pa: float,
    end_volume_m3: float,
    gas: Gas = AIR,
    *,
    polytropic_index: float | str = "adiabatic",
    terms: int = 8192,
):
    """Normalised end-pressure response (p_end − P̄)/Δp to an inlet step Δp at t = 0."""

    def transform(s):
        return transfer_function(s, length_m, diameter_m, mean_pressure_abs_pa, end_volume_m3, gas, polytropic_index=polytropic_index) / s

    return invert_laplace(transform, t_s, terms=terms)


def first_crossing(t_s, y, level: float) -> float:
    """First time `y` reaches `level` (linear interpolation), NaN if it never does."""
    t = np.asarray(t_s, dtype=float)
    yy = np.asarray(y, dtype=float)
    above = np.nonzero(yy >= level)[0]
    if above.size == 0:
        return float("nan")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - yy[i - 1]) / (yy[i] - yy[i - 1]) * (t[i] - t[i - 1]))
