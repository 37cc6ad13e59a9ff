"""The linear (Nichols/Brown) line theory, its Laplace inversion and the FOPTD fit."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, special

from pneumri.errors import InputError
from pneumri.line import (
    AIR,
    fit_foptd,
    first_crossing,
    foptd_step,
    frequency_response,
    invert_laplace,
    step_response,
    transfer_function,
)

L = 9.0
D = 3.175e-3
AREA = np.pi * D * D / 4


@pytest.mark.parametrize("p_mean", [101325.0, 4e5])
@pytest.mark.parametrize("volume", [0.0, 20e-6, 50e-6])
@pytest.mark.parametrize("n", ["isothermal", "adiabatic", 1.2])
def test_low_frequency_gain_is_one(p_mean, volume, n):
    mag, phase = frequency_response([1e-3, 1e-2], L, D, p_mean, volume, polytropic_index=n)
    assert np.allclose(mag, 1.0, atol=2e-3)
    assert np.all(np.abs(phase) < 1.0)
    assert transfer_function(0.0, L, D, p_mean, volume) == 1.0


def _lossless(f_hz, p_mean, volume, n):
    """1/(cos θ − (ρ c ω V/(A n P̄)) sin θ), θ = ωL/c, c the adiabatic sound speed."""
    c = AIR.sound_speed_m_s
    rho = p_mean / (AIR.gas_constant_j_kg_k * AIR.temperature_k)
    w = 2 * np.pi * np.asarray(f_hz)
    th = w * L / c
    return 1.0 / (np.cos(th) - rho * c * w * volume / (AREA * n * p_mean) * np.sin(th))


def test_vanishing_viscosity_gives_the_lossless_line():
    gas = replace(AIR, viscosity_pa_s=1e-12)
    f = np.array([0.5, 2.0, 5.0, 7.0, 12.0, 20.0, 25.0])  # away from the resonances
    for volume in (1e-7, 20e-6):
        h = transfer_function(2j * np.pi * f, L, D, 4e5, volume, gas, polytropic_index="adiabatic")
        ref = _lossless(f, 4e5, volume, AIR.heat_capacity_ratio)
        assert np.allclose(h, ref, rtol=2e-3), (volume, h, ref)


def test_first_resonance_is_the_quarter_wave_for_a_small_end_volume():
    c = AIR.sound_speed_m_s
    quarter = c / (4 * L)
    assert quarter == pytest.approx(9.53, abs=0.01)
    f = np.linspace(5.0, 15.0, 2001)
    # nearly lossless: the peak is at the root of θ tan θ = A L/V
    volume = 1e-7
    theta = optimize.brentq(lambda x: x * np.tan(x) - AREA * L / volume, 1.0, np.pi / 2 - 1e-12)
    mag, _ = frequency_response(f, L, D, 4e5, volume, replace(AIR, viscosity_pa_s=1e-9))
    assert f[np.argmax(mag)] == pytest.approx(theta * c / (2 * np.pi * L), rel=2e-3)
    assert f[np.argmax(mag)] == pytest.approx(quarter, rel=0.01)
    # real air: at 8-10 Hz the gas is nearly isothermal (c → √(R T)) and the
    # viscous inertance is up to 4/3: the peak falls towards the isothermal
    # quarter-wave frequency
    mag, _ = frequency_response(f, L, D, 4e5, volume)
    f_peak = f[np.argmax(mag)]
    quarter_isothermal = quarter / np.sqrt(AIR.heat_capacity_ratio)
    assert 0.95 * quarter_isothermal < f_peak < quarter
    assert mag.max() > 2.0


def test_inversion_of_first_order_with_delay():
    tau, p = 0.0265, 32.0
    t = np.linspace(0.0, 0.3, 301)

    smooth = invert_laplace(lambda s: p * np.exp(-tau * s) / (s * (s + p)), t)
    exact = np.where(t >= tau, 1 - np.exp(-p * (t - tau)), 0.0)
    assert np.max(np.abs(smooth - exact)) < 2e-3

    g = 0.25  # the paper's eq. (5): a jump of g at the delay
    jump = invert_laplace(lambda s: (g * s + p) * np.exp(-tau * s) / (s * (s + p)), t)
    exact = foptd_step(t, tau, p, g)
    away = np.abs(t - tau) > 3e-3
    assert np.max(np.abs(jump[away] - exact[away])) < 5e-3
    assert np.max(np.abs(jump[t < tau - 3e-3])) < 5e-3


@pytest.mark.parametrize("p_mean,volume", [(101325.0, 20e-6), (4e5, 50e-6)])
def test_step_response_is_causal_and_settles(p_mean, volume):
    t_wave = L / AIR.sound_speed_m_s
    t = np.concatenate([np.linspace(0.0, 0.95 * t_wave, 40), np.linspace(0.9, 1.0, 5)])
    y = step_response(t, L, D, p_mean, volume, terms=4096)
    assert np.max(np.abs(y[:40])) < 1e-3
    assert np.allclose(y[40:], 1.0, atol=5e-3)
    # and it does rise soon after L/c
    tt = np.linspace(0.0, 0.2, 401)
    yy = step_response(tt, L, D, p_mean, volume, terms=4096)
    t10 = first_crossing(tt, yy, 0.1)
    assert t_wave < t10 < 1.3 * t_wave


def test_bad_inputs_are_rejected():
    with pytest.raises(InputError, match="line.length_m"):
        transfer_function(1j, -1.0, D, 1e5, 0.0)
    with pytest.raises(InputError, match="line.end_volume_m3"):
        transfer_function(1j, L, D, 1e5, -1.0)
    with pytest.raises(InputError, match="polytropic_index"):
        transfer_function(1j, L, D, 1e5, 0.0, polytropic_index="hot")
    with pytest.raises(InputError, match="t_s"):
        step_response([-1.0], L, D, 1e5, 0.0)


def test_fit_foptd_recovers_parameters_within_uncertainty():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 0.3, 601)
    true = (0.0265, 32.0, 0.25)
    noise = 0.01
    y = foptd_step(t, *true) + noise * rng.standard_normal(t.size)
    fit = fit_foptd(t, y)
    for est, std, tru in [
        (fit.delay_s, fit.delay_std_s, true[0]),
        (fit.pole_rad_s, fit.pole_std_rad_s, true[1]),
        (fit.hf_gain, fit.hf_gain_std, true[2]),
    ]:
        assert 0 < std < 0.1 * abs(tru)
        assert abs(est - tru) < 3 * std, (est, std, tru)
    assert fit.rms_residual == pytest.approx(noise, rel=0.15)

    # noise-free: p exact; τ only to within its sampling interval, g accordingly
    exact = fit_foptd(t, foptd_step(t, *true))
    dt = t[1] - t[0]
    assert exact.pole_rad_s == pytest.approx(true[1], rel=1e-6)
    assert abs(exact.delay_s - true[0]) <= 0.5 * dt + 1e-12
    assert exact.delay_std_s == pytest.approx(dt / np.sqrt(12))
    assert abs(exact.hf_gain - true[2]) < 2 * exact.hf_gain_std

    # a delay between samples, a larger gain, a slower pole
    other = (0.0401234, 12.0, 0.6)
    y = foptd_step(t, *other) + noise * rng.standard_normal(t.size)
    fit = fit_foptd(t, y)
    assert abs(fit.delay_s - other[0]) < 3 * fit.delay_std_s
    assert abs(fit.pole_rad_s - other[1]) < 3 * fit.pole_std_rad_s
    assert abs(fit.hf_gain - other[2]) < 3 * fit.hf_gain_std


def test_fit_foptd_rejects_bad_input():
    with pytest.raises(InputError):
        fit_foptd([0, 1, 2], [0, 1])
    with pytest.raises(InputError):
        fit_foptd(np.arange(10.0)[::-1], np.zeros(10))


RUST = Path(__file__).resolve().parents[2] / "crates" / "pneumri-core" / "src" / "line_distributed.rs"


@pytest.mark.skipif(not RUST.exists(), reason="the Rust source is not next to the tests")
def test_rust_unsteady_friction_fits_the_bessel_viscous_factor():
    """The distributed model's unsteady-friction terms reproduce the linear theory's
    viscous factor Φ(ŝ) = (−J0/J2(i√ŝ) − 1) ŝ/8 on ŝ = iω̂ (ω̂ = ω r²/ν)."""
    src = RUST.read_text()

    def array(name):
        m = re.search(rf"const {name}: \[f64; UNSTEADY_TERMS\] = \[([^\]]*)\]", src)
        assert m, name
        return np.array([float(x) for x in m.group(1).split(",")])

    n, m = array("UNSTEADY_N"), array("UNSTEADY_M")
    w = np.logspace(-2, 4, 200)
    sh = 1j * w
    z = 1j * np.sqrt(sh)
    exact = (-special.jve(0, z) / special.jve(2, z) - 1) * sh / 8
    fit = 1 + (m[None, :] * sh[:, None] / (sh[:, None] + n[None, :])).sum(axis=1)
    assert np.max(np.abs(fit / exact - 1)) < 0.015
