"""`pneumri.simulate_robot`: the axes of a robot on one clock, per-axis signals named as
in a robot's log (`pneumri.read_log`)."""

from __future__ import annotations

import numpy as np
import pytest

import pneumri
from pneumri.errors import InputError
from pneumri.navigation.robot import load_robot
from pneumri.profiles import step_profile


def test_axes_on_one_clock_reach_the_point_and_each_axis_is_its_own_plant():
    robot = load_robot("cartesian-xyz", ["axis.2.piston.mass_kg=4.0"])
    # every axis steps 0 -> 40 mm at 0.1 s; axis 2 carries six times the nominal 0.675 kg
    tr = pneumri.simulate_robot(robot, "smc1", step_profile(0, 40, 0.1, 2.0))
    rate = robot.rigs[0]["control.rate_hz"]
    assert np.allclose(np.diff(tr["t"]), 1.0 / rate), "one clock at the axes' control rate"
    assert {f"axis{i}/position" for i in range(3)} <= set(tr.signals) and "position" not in tr.signals
    assert tr.units["axis1/position"] == "m"
    q = np.array([tr[f"axis{i}/position"][-1] for i in range(3)])
    # the tip (forward kinematics of the encoders) at the commanded point, within the
    # controller's final band (0.5 mm: the paper's SMC rests within a few tenths of a mm)
    tip = robot.kinematics().tip(q)
    assert np.linalg.norm(tip - [0.040, 0.040, 0.040]) < 0.5e-3 * np.sqrt(3), tip
    # identical plants under identical commands move identically; the heavier one
    # (more inertia under the same pressure force) arrives later
    assert np.array_equal(tr["axis0/position"], tr["axis1/position"])
    arrive = [tr["t"][np.argmax(tr[f"axis{i}/position"] > 0.036)] for i in range(3)]
    assert arrive[2] > arrive[0] + 0.02, arrive
    m = tr.metrics()
    assert len(m.steps) == 3 and m.all_settled and m.max_final_error_m == max(abs(x - 0.040) for x in q)
    cols = tr.to_pandas().columns
    assert "t_s" in cols and "axis2/position_mm" in cols and "axis2/error_mm" in cols and "position_mm" not in cols


def test_per_axis_profiles_and_errors_name_the_axis():
    tr = pneumri.simulate_robot("cartesian-xyz", "smc1", [step_profile(0, 10, 0.1, 1.5), step_profile(0, 20, 0.1, 1.5), step_profile(0, 30, 0.1, 1.5)])
    assert np.allclose([tr[f"axis{i}/setpoint"][-1] for i in range(3)], [0.010, 0.020, 0.030])
    with pytest.raises(InputError, match="profiles: got 2"):
        pneumri.simulate_robot("cartesian-xyz", "smc1", ["fig6", "fig6"])
    with pytest.raises(InputError, match="profile of axis 1: lasts"):
        pneumri.simulate_robot("cartesian-xyz", "smc1", [step_profile(0, 10, 0.1, 1.5), step_profile(0, 10, 0.1, 2.5), step_profile(0, 10, 0.1, 1.5)])
    with pytest.raises(InputError, match="axis 1: control.rate_hz"):
        pneumri.simulate_robot("cartesian-xyz", "smc1", step_profile(0, 10, 0.1, 1.5), overrides=["axis.1.control.rate_hz=250"])
