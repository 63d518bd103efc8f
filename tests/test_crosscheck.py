"""The quaternion route against the RATTLE route (``openmm_dpd.studies.crosscheck``).

Both routes integrate one sphere of R = 1.2 in the standard fluid from the same state with
the same noise; the bounds are the issue's (calibrated on an independent NumPy experiment),
and each comment gives the value measured here.
"""

import json

import numpy as np
import pytest

import openmm_dpd as dpd
from openmm_dpd.cli import main
from openmm_dpd.quaternion import QuaternionRoute
from openmm_dpd.studies.crosscheck import _Routes, _table, crosscheck

ROW_KEYS = {
    "dt",
    "position_diff_1step",
    "position_diff_T",
    "stress_rel_diff",
    "stress_rel_diff_T",
    "stress_rel_diff_end",
    "asymmetry_rattle",
    "asymmetry_quaternion",
}


@pytest.fixture(scope="module")
def table():
    return crosscheck(dts=(0.02, 0.01, 0.005), time=1.0)


def _at(rows, dt):
    return next(r for r in rows if r["dt"] == dt)


def test_positions_one_step_third_order(table):
    assert _at(table["rows"], 0.01)["position_diff_1step"] < 1e-5  # of the body size: 6.6e-9
    assert 2.7 < table["order_position_1step"] < 3.3  # 3.24
    assert 2.7 < table["gentle"]["order_position_1step"] < 3.3  # 3.05


# Over unit time the thermal case's parting order is one draw of a chaotic quantity: over
# the seeds 1-12 it spread from 1.18 to 2.90 (mean 2.12, sample sd 0.51; seed 3, the table's,
# gave 2.49, another CPU's rounding 2.49 too).  So the test takes the mean over those 12 seeds,
# whose standard error is sd/sqrt(12) = 0.15, and holds it to that measured mean within 4 of
# its standard errors (a window a CPU whose rounding changes every draw still meets)
ORDER_SEEDS = range(1, 13)
ORDER_MEAN, ORDER_SD = 2.12, 0.51


def test_positions_over_unit_time(table):
    # without noise to speak of (the gentle case) the routes part at second order (2.01)
    assert 1.7 < table["gentle"]["order_position_T"] < 2.3
    assert _at(table["rows"], 0.01)["position_diff_T"] < 1e-5  # 7.0e-7
    orders = [
        _table(_Routes(lambda s=seed: _sphere(s), 0.65, 100), (0.02, 0.01, 0.005), 1.0)[
            "order_position_T"
        ]
        for seed in ORDER_SEEDS
    ]
    window = 4.0 * ORDER_SD / np.sqrt(len(orders))
    assert abs(np.mean(orders) - ORDER_MEAN) < window, orders


def _sphere(seed: int):
    return dpd.suspension(dpd.sphere(1.2, "W"), 1, box=6.0, seed=seed)


def test_step_averaged_stress_second_order(table):
    row = _at(table["rows"], 0.01)
    assert row["stress_rel_diff"] < 2e-4  # 1.6e-9
    assert row["stress_rel_diff_T"] < 1e-3  # 1.4e-8
    assert 1.7 < table["order_stress"] < 2.6  # 2.28
    assert 1.7 < table["order_stress_T"]  # 2.79


def test_end_of_step_stress_is_only_first_order(table):
    # the inferred force 2 m dx/dt^2 turns a dt^3 position gap into a dt force gap
    assert 0.7 < table["gentle"]["order_stress_end"] < 1.5  # 1.01


def test_gentle_motion_agrees_to_six_figures(table):
    # Martys & Mountain's six significant figures: slow rotation and weak forces
    assert _at(table["gentle"]["rows"], 0.01)["stress_rel_diff"] < 1e-6  # 7.7e-11


def test_asymmetries(table):
    for rows in (table["rows"], table["gentle"]["rows"]):
        for row in rows:
            assert row["asymmetry_rattle"] < 1e-12  # <= 1.1e-13
            assert row["asymmetry_quaternion"] < 2e-4  # <= 1.4e-12


def test_crosscheck_command_writes_the_named_json(tmp_path, capsys):
    path = tmp_path / "cross.json"
    assert main(["crosscheck", "--quick", "--dts", "0.02,0.01", "--json", str(path)]) == 0
    result = json.loads(path.read_text())
    for table in (result, result["gentle"]):
        assert len(table["rows"]) == 2
        assert all(ROW_KEYS <= set(row) for row in table["rows"])
        for key in ("order_position_1step", "order_position_T", "order_stress"):
            assert np.isfinite(table[key])
    assert "orders: position 1 step" in capsys.readouterr().out
    assert main(["crosscheck", "scene.toml"]) == 2


def test_the_route_needs_bodies():
    model = dpd.standard_fluid(box=5.0)
    simulation = dpd.create_simulation(model, platform="Reference")
    with pytest.raises(ValueError, match="rigid bodies"):
        QuaternionRoute(model, simulation.context, 0.01, 0.65)


def test_crosscheck_reads_a_scene_and_needs_its_bodies(tmp_path, capsys):
    fluid = tmp_path / "fluid.toml"
    fluid.write_text("box = 5.0\n[types.W]\ndensity = 3.0\n[pairs.W-W]\na = 25.0\ngamma = 4.5\n")
    assert main(["crosscheck", str(fluid)]) == 2
    assert "needs rigid bodies" in capsys.readouterr().err


def test_rattle_holds_its_constraints_to_the_residual_the_comparison_needs(table):
    # a residual delta becomes a force error of about 2 delta / dt^2 in the inferred stress
    for rows in (table["rows"], table["gentle"]["rows"]):
        assert max(r["constraint_residual"] for r in rows) <= 1e-11  # measured ~1.4e-13
        assert all(r["omega_iterations"] >= 1 for r in rows)
