"""The harder plant's rig options (issue 11 item 2) from Python and the CLI:
the built-in `desai2011-stress`, bad values named, the default rig untouched."""

import pytest

import pneumri
from pneumri import InputError


def test_the_stress_rig_is_built_in_with_every_option_on():
    rig = pneumri.load_rig("desai2011-stress")
    assert rig["friction.model"] == "lugre"
    assert rig["friction.breakaway_spread"] > 0 and rig["valve.deadband_pa"] > 0 and rig["valve.hysteresis_pa"] > 0
    assert rig["supply.pressure_noise_pa"] > 0
    # σ0 = (Fc + Fs)/z_break with 20 µm, σ1 = 2 √(σ0 M) (docs/rig.md)
    assert rig["friction.bristle_stiffness_n_per_m"] == pytest.approx(1.6 / 20e-6, rel=0.01)
    assert rig["friction.bristle_damping_n_s_per_m"] == pytest.approx(2 * (rig["friction.bristle_stiffness_n_per_m"] * rig["piston.mass_kg"]) ** 0.5, rel=0.01)
    nominal = pneumri.load_rig("desai2011")
    assert nominal["friction.model"] == "stribeck" and nominal["supply.pressure_noise_pa"] == 0 and nominal["simulation.seed"] == 0


@pytest.mark.parametrize("key, value", [
    ("friction.model", '"dahl"'),
    ("friction.breakaway_spread", "0.9"),
    ("friction.bristle_stiffness_n_per_m", "0"),
    ("valve.deadband_pa", "-1"),
    ("valve.hysteresis_pa", "1e6"),
    ("supply.pressure_noise_pa", "nan"),
    ("simulation.seed", "-1"),
])
def test_bad_stress_values_name_the_key(key, value):
    with pytest.raises(InputError) as e:
        pneumri.load_rig("desai2011-stress", [f"{key}={value}"])
    assert key.split(".")[-1] in str(e.value)


def test_simulate_cli_runs_the_stress_rig(cli, tmp_path, capsys):
    out = tmp_path / "run"
    prof = tmp_path / "steps.csv"
    prof.write_text("t_s,setpoint_mm\n0.5,20\n")
    assert cli("simulate", "--rig", "desai2011-stress", "--profile", prof, "--hold-s", "4", "--out", out) == 0
    assert 'model = "lugre"' in (out / "rig.toml").read_text()
