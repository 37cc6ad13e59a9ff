"""Tests of pneumri.force: PI hysteresis, its inverse, identification, sensor
calibration and the `pneumri force` CLI."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest

from pneumri.errors import InputError
from pneumri.force import _reference as ref
from pneumri.force import _toml
from pneumri.force.identify import fit_pi, threshold_grid
from pneumri.force.model import ModifiedPrandtlIshlinskii, PrandtlIshlinskii, backend
from pneumri.force.sensor import calibrate


# -- helpers -----------------------------------------------------------------

def random_params(rng, n=None):
    n = n or int(rng.integers(1, 15))
    r = np.r_[0.0, np.cumsum(rng.uniform(0.01, 0.5, n - 1))]
    w = [rng.uniform(0.2, 2.0)]
    total = w[0]
    for _ in range(n - 1):
        wi = rng.uniform(-0.9 * total, 1.0)  # negative weights, positive partial sums
        total += wi
        w.append(wi)
    return r, np.array(w)


def admissible_state(rng, r, x0):
    z = [x0]
    for i in range(1, r.size):
        d = r[i] - r[i - 1]
        z.append(z[-1] + rng.uniform(-d, d))
    return np.array(z)


def random_walk(rng, n):
    return rng.uniform(-2, 2) + np.cumsum(rng.uniform(-0.5, 0.5, n))


def varied_input(n, amplitude=5.0, period=400, beat=1700, mean=0.0):
    k = np.arange(n)
    return mean + amplitude * np.sin(2 * np.pi * k / period) * (0.55 + 0.45 * np.sin(2 * np.pi * k / beat))


# -- model and inverse --------------------------------------------------------

def test_zero_threshold_play_is_identity():
    rng = np.random.default_rng(0)
    x = random_walk(rng, 200)
    np.testing.assert_array_equal(ref.play_outputs(x, [0.0], [5.0])[:, 0], x)
    np.testing.assert_array_equal(PrandtlIshlinskii([0.0], [1.0], initial_state=3.0).apply(x), x)


def test_periodic_input_settles_to_closed_loop_after_first_cycle():
    r, w = np.array([0.0, 0.3, 0.8, 1.5]), np.array([1.0, 0.5, -0.3, 0.4])
    period = 100
    x = 2.0 * np.sin(2 * np.pi * np.arange(4 * period) / period)
    y = PrandtlIshlinskii(r, w).apply(x)
    cycles = y.reshape(4, period)
    np.testing.assert_allclose(cycles[2], cycles[1], atol=1e-12)
    np.testing.assert_allclose(cycles[3], cycles[1], atol=1e-12)
    assert np.max(np.abs(cycles[0] - cycles[1])) > 1e-3  # initial loading curve differs
    # a real loop: different outputs on the rising and falling passes through x = 0
    assert abs(cycles[1][0] - cycles[1][period // 2]) > 0.1


@pytest.mark.parametrize("state_kind", ["zero", "first", "scalar", "array"])
def test_inverse_composed_with_model_is_identity(state_kind):
    rng = np.random.default_rng(abs(hash(state_kind)) % 2**32)
    for _ in range(20):
        r, w = random_params(rng)
        x = random_walk(rng, 300)
        state = {"zero": None, "first": "first", "scalar": rng.uniform(-2, 2),
                 "array": admissible_state(rng, r, rng.uniform(-2, 2))}[state_kind]
        pi = PrandtlIshlinskii(r, w, state, offset=rng.uniform(-1, 1))
        y = pi.apply(x)
        np.testing.assert_allclose(pi.inverse().apply(y), x, rtol=0, atol=1e-9)
        # the other order, and the inverse of the inverse
        np.testing.assert_allclose(pi.apply(pi.inverse().apply(y)), y, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pi.inverse().inverse().apply(x), y, rtol=0, atol=1e-9)


def test_inverse_parameters_are_the_published_formula():
    r, w = np.array([0.0, 0.2, 0.5, 1.0]), np.array([1.0, 0.5, -0.3, 0.4])
    inv = PrandtlIshlinskii(r, w).inverse()
    big_w = np.cumsum(w)
    np.testing.assert_allclose(inv.thresholds, [sum(w[j] * (r[i] - r[j]) for j in range(i + 1)) for i in range(4)])
    np.testing.assert_allclose(inv.weights, np.r_[1 / w[0], -w[1:] / (big_w[1:] * big_w[:-1])])


def test_continuing_from_final_state_matches_one_run():
    rng = np.random.default_rng(3)
    r, w = random_params(rng, 6)
    x = random_walk(rng, 200)
    pi = PrandtlIshlinskii(r, w, "first")
    y1, z = pi.apply(x[:120], return_state=True)
    y2 = pi.with_state(z).apply(x[120:])
    np.testing.assert_allclose(np.r_[y1, y2], pi.apply(x), atol=1e-12)


def test_modified_pi_inverse():
    rng = np.random.default_rng(4)
    r, w = random_params(rng, 8)
    m = ModifiedPrandtlIshlinskii(r, w, [-1.5, -0.4, 0.0, 0.7, 2.0], [0.3, -0.2, 1.0, 0.5, -0.6],
                                  initial_state=admissible_state(rng, r, 0.5))
    x = random_walk(rng, 300)
    y = m.apply(x)
    assert m.inverse().deadzones_first
    np.testing.assert_allclose(m.inverse().apply(y), x, atol=1e-9)
    # asymmetric: dead zones change the output for large inputs only
    base = PrandtlIshlinskii(r, w, m.pi.initial_state).apply(x)
    assert np.max(np.abs(y - base)) > 0.1


@pytest.mark.parametrize("kwargs, field", [
    (dict(thresholds=[0.0, 0.5, 0.4], weights=[1, 1, 1]), "thresholds[2]"),
    (dict(thresholds=[0.0, -0.1], weights=[1, 1]), "thresholds[1]"),
    (dict(thresholds=[0.2, 0.5], weights=[1, 1]), "thresholds[0]"),
    (dict(thresholds=[0.0, 0.5], weights=[1.0]), "weights"),
    (dict(thresholds=[0.0, 0.5], weights=[0.0, 1.0]), "weights[0]"),
    (dict(thresholds=[0.0, 0.5, 1.0], weights=[1.0, -0.6, -0.5]), "weights[2]"),
    (dict(thresholds=[0.0, 0.5], weights=[1.0, float("nan")]), "weights[1]"),
    (dict(thresholds=[0.0, 0.5], weights=[1.0, 1.0], initial_state=[0.0, 0.7]), "initial_state[1]"),
    (dict(thresholds=[0.0, 0.5], weights=[1.0, 1.0], initial_state=[0.0]), "initial_state"),
])
def test_invalid_parameters_name_the_field(kwargs, field):
    with pytest.raises(InputError, match="^" + re.escape(field) + ": got"):
        PrandtlIshlinskii(**kwargs)


def test_invalid_input_and_deadzones():
    pi = PrandtlIshlinskii([0.0, 0.5], [1.0, 1.0])
    with pytest.raises(InputError, match=r"x\[2\]"):
        pi.apply([0.0, 1.0, np.inf])
    with pytest.raises(InputError, match="deadzone_thresholds"):
        ModifiedPrandtlIshlinskii([0.0], [1.0], [0.5, 1.0], [1.0, 1.0])
    with pytest.raises(InputError, match=r"deadzone_weights\[0\]"):
        ModifiedPrandtlIshlinskii([0.0], [1.0], [-1.0, 0.0], [-1.5, 1.0])


@pytest.mark.skipif(backend() != "rust", reason="compiled core not built")
def test_rust_and_numpy_reference_agree():
    from pneumri import _core

    rng = np.random.default_rng(5)
    for _ in range(10):
        r, w = random_params(rng)
        z0 = admissible_state(rng, r, rng.uniform(-1, 1))
        x = random_walk(rng, 500)
        obj = _core.PlayHysteresis(list(r), list(w), list(z0), 0.25)
        y_rust = obj.apply(x)
        y_ref, z_ref = ref.pi_apply(x, r, w, z0, 0.25)
        np.testing.assert_allclose(y_rust, y_ref, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(obj.state, z_ref, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(_core.play_outputs(x, list(r), list(z0)), ref.play_outputs(x, r, z0), atol=1e-13)
        inv = _core.PlayHysteresis(list(r), list(w), list(z0), 0.25).inverse()
        r_inv, w_inv = ref.pi_inverse_parameters(r, w)
        np.testing.assert_allclose(inv.thresholds, r_inv, atol=1e-13)
        np.testing.assert_allclose(inv.weights, w_inv, rtol=1e-12)
        np.testing.assert_allclose(inv.state, ref.pi_inverse_state(w, z0, 0.25), atol=1e-12)
        dz = _core.ModifiedPlayHysteresis(list(r), list(w), [-1.0, 0.0, 0.8], [0.5, 1.0, -0.4], list(z0))
        np.testing.assert_allclose(dz.apply(x), ref.deadzones_apply(y_ref - 0.25, [-1.0, 0.0, 0.8], [0.5, 1.0, -0.4]),
                                   atol=1e-12)
    with pytest.raises(InputError, match=r"weights\[0\]"):
        _core.PlayHysteresis([0.0], [-1.0])


# -- identification -------------------------------------------------------------

def _known_model(x, n_fit, m=8):
    r = threshold_grid(x[:n_fit], m)
    w = np.array([1.0, 0.5, -0.2, 0.3, 0.15, 0.2, -0.1, 0.05])[:m]
    return PrandtlIshlinskii(r, w, "first", offset=0.7)


def test_identification_recovers_known_model_from_noise_free_data():
    x = varied_input(3000, mean=2.0)
    true = _known_model(x, 2100)
    res = fit_pi(x, true.apply(x), 8, holdout=0.3)
    np.testing.assert_allclose(res.model.thresholds, true.thresholds, atol=1e-12)
    np.testing.assert_allclose(res.model.weights, true.weights, atol=1e-8)
    assert res.model.offset == pytest.approx(0.7, abs=1e-8)
    assert res.fit_rmse < 1e-8 and res.holdout_rmse < 1e-8
    assert set(res.to_dict()) >= {"model", "fit_rmse", "holdout_rmse", "operators"}


def test_identification_with_noise_degrades_gracefully():
    rng = np.random.default_rng(6)
    x = varied_input(3000, mean=2.0)
    true = _known_model(x, 2100)
    sigma = 0.05
    y = true.apply(x) + rng.normal(0, sigma, x.size)
    res = fit_pi(x, y, "auto", holdout=0.3)
    assert 0.85 * sigma < res.holdout_rmse < 1.25 * sigma
    assert res.fit_rmse < 1.1 * sigma
    assert len(res.candidates) > 3
    assert 6 <= res.operators <= 20
    # the fitted model is invertible by construction, and its inverse works
    np.testing.assert_allclose(res.model.inverse().apply(res.model.apply(x)), x, atol=1e-9)


def test_identification_nonnegative_and_bad_input():
    x = varied_input(1000)
    y = PrandtlIshlinskii(threshold_grid(x[:700], 4), [1.0, 0.3, 0.2, 0.1], "first").apply(x)
    res = fit_pi(x, y, 4, nonnegative=True)
    assert np.all(res.model.weights >= 0) and res.holdout_rmse < 1e-8
    with pytest.raises(InputError, match="input"):
        fit_pi(np.ones(100), np.ones(100), 3)
    with pytest.raises(InputError, match="output"):
        fit_pi(x, y[:-1], 3)
    with pytest.raises(InputError, match="operators"):
        fit_pi(x, y, 0)


# -- sensor calibration -------------------------------------------------------------

def synthetic_sensor(n=3000, channels=4, noise=1e-5, seed=7):
    """Known loads, per-axis frame hysteresis, a channel mixing matrix and noise."""
    rng = np.random.default_rng(seed)
    loads = np.column_stack([varied_input(n, 3.0 + a, period=p, beat=b)
                             for a, (p, b) in enumerate([(397, 1703), (263, 2311), (611, 1201)])])
    frame = np.column_stack([
        PrandtlIshlinskii(threshold_grid(loads[:, a], 5), np.array([1.0, 0.4, 0.3, 0.2, 0.1]) * (1 + 0.1 * a),
                          "first").apply(loads[:, a])
        for a in range(3)])
    mixing = rng.normal(0, 0.2, (channels, 3))
    v = frame @ mixing.T + rng.uniform(0.5, 1.5, channels) + rng.normal(0, noise, (n, channels))
    return v, loads


def write_cal_csv(path, v, loads):
    import pandas as pd

    df = pd.DataFrame(v, columns=[f"ch{i}_v" for i in range(v.shape[1])])
    df.insert(0, "t_s", np.arange(len(v)) * 1e-3)
    for a, name in enumerate(["fx_n", "fy_n", "fz_n"]):
        df[name] = loads[:, a]
    df.to_csv(path, index=False)


def test_calibration_compensates_hysteresis():
    v, loads = synthetic_sensor()
    sensor = calibrate(v, loads, operators=5)
    for rep in sensor.report:
        assert rep.holdout_rmse_n < 0.05 * rep.linear_rmse_n
        assert rep.holdout_rmse_n < 0.01
    forces = sensor.convert(v)
    assert np.sqrt(np.mean((forces - loads) ** 2)) < 0.01
    # round trip through the file format
    again = type(sensor).from_dict(tomllib.loads(_toml.dumps(sensor.to_dict())))
    np.testing.assert_allclose(again.convert(v), forces, atol=1e-9)


def test_bad_calibration_data_is_rejected():
    v, loads = synthetic_sensor(n=600)
    with pytest.raises(InputError, match="rows"):
        calibrate(v[:15], loads[:15], operators=2)
    singular = loads.copy()
    singular[:, 1] = 0.0
    with pytest.raises(InputError, match="fy_n"):
        calibrate(v, singular, operators=2)
    dependent = loads.copy()
    dependent[:, 2] = loads[:, 0] + 2 * loads[:, 1]
    with pytest.raises(InputError, match="fx_n, fy_n, fz_n"):
        calibrate(v, dependent, operators=2)
    with pytest.raises(InputError, match="channel"):
        calibrate(v[:, :2], loads, operators=2)


# -- CLI ------------------------------------------------------------------------

def run_cli(*argv):
    from pneumri.cli import main
    return main(list(map(str, argv)))


def test_cli_fit_writes_model(tmp_path, capsys):
    import pandas as pd

    x = varied_input(1500, mean=1.0)
    true = _known_model(x, 1050, m=4)
    pd.DataFrame({"input": x, "output": true.apply(x)}).to_csv(tmp_path / "d.csv", index=False)
    assert run_cli("force", "fit", tmp_path / "d.csv", "--operators", 4, "--out", tmp_path / "m.toml") == 0
    doc = tomllib.loads((tmp_path / "m.toml").read_text())
    assert doc["fit"]["holdout_rmse"] < 1e-8
    model = PrandtlIshlinskii.from_dict(doc["model"])
    np.testing.assert_allclose(model.apply(x), true.apply(x), atol=1e-8)
    assert "held-out RMSE" in capsys.readouterr().out


def test_cli_calibrate_and_convert(tmp_path):
    import pandas as pd

    v, loads = synthetic_sensor(n=1500)
    write_cal_csv(tmp_path / "cal.csv", v, loads)
    assert run_cli("force", "calibrate", tmp_path / "cal.csv", "--operators", 5,
                   "--out", tmp_path / "s.toml") == 0
    raw = pd.read_csv(tmp_path / "cal.csv").drop(columns=["fx_n", "fy_n", "fz_n"])
    raw.to_csv(tmp_path / "raw.csv", index=False)
    assert run_cli("force", "convert", tmp_path / "s.toml", tmp_path / "raw.csv", "--out", tmp_path / "f.csv") == 0
    out = pd.read_csv(tmp_path / "f.csv")
    assert list(out.columns) == ["t_s", "fx_n", "fy_n", "fz_n"]
    assert np.sqrt(np.mean((out[["fx_n", "fy_n", "fz_n"]].to_numpy() - loads) ** 2)) < 0.02


@pytest.mark.parametrize("problem, words", [
    ("missing", "column fz_n"),
    ("few", "rows"),
    ("singular", "fx_n"),
])
def test_cli_bad_calibration_returns_2_and_writes_nothing(tmp_path, capsys, problem, words):
    v, loads = synthetic_sensor(n=400)
    write_cal_csv(tmp_path / "cal.csv", v, loads)
    import pandas as pd

    df = pd.read_csv(tmp_path / "cal.csv")
    if problem == "missing":
        df = df.drop(columns=["fz_n"])
    elif problem == "few":
        df = df.iloc[:10]
    else:
        df["fx_n"] = 1.0
    df.to_csv(tmp_path / "cal.csv", index=False)
    assert run_cli("force", "calibrate", tmp_path / "cal.csv", "--operators", 2, "--out", tmp_path / "s.toml") == 2
    assert words in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.csv"]
