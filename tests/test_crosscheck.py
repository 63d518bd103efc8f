"""The quaternion route against the RATTLE route, from the same state with the same noise.

Both routes integrate one sphere in the standard fluid: the RATTLE route with
DPDVerletIntegrator (frame + constraints), the quaternion route with QuaternionRoute, taking its
forces from a second, identical System (so the same kernel and the same random stream).
"""

import numpy as np
import pytest

import openmm_dpd as dpd
from openmm_dpd.quaternion import QuaternionRoute

LAMBDA = 0.65


def _model():
    return dpd.suspension(dpd.sphere(1.2, "W"), 1, box=6.0, seed=3)


def _state(simulation):
    s = simulation.context.getState(getPositions=True, getVelocities=True)
    return s.getPositions(asNumpy=True)._value, s.getVelocities(asNumpy=True)._value


@pytest.fixture(scope="module")
def routes():
    rattle_model = _model()
    rattle = dpd.create_simulation(rattle_model, dt=0.01, lambda_=LAMBDA, platform="Reference")
    rattle.step(100)
    checkpoint = rattle.context.createCheckpoint()
    quaternion_model = _model()
    quaternion = dpd.create_simulation(
        quaternion_model, dt=0.01, lambda_=LAMBDA, platform="Reference"
    )
    return rattle_model, rattle, checkpoint, quaternion_model, quaternion


def _gaps(routes, dts, time, kT):
    rattle_model, rattle, checkpoint, quaternion_model, quaternion = routes
    sites = rattle_model.bodies.site_particles
    size = 2 * dpd.sphere(1.2, "W").extent
    gaps, iterations = [], []
    for dt in dts:
        rattle.context.loadCheckpoint(checkpoint)
        rattle.integrator.setStepSize(dt)
        for context in (rattle.context, quaternion.context):
            context.setParameter("dpd_kT", kT)
        quaternion.context.setParameter("dpd_dt", dt)
        x, v = _state(rattle)
        route = QuaternionRoute(quaternion_model, quaternion.context, dt, LAMBDA)
        route.start(
            x,
            v,
            np.array(rattle.integrator.getPerDofVariableByName("a")),
            int(rattle.context.getParameter("dpd_step")),
        )
        steps = max(1, round(time / dt))
        for _ in range(steps):
            route.step()
            iterations.append(route.bodies.last_iterations)
        rattle.step(steps)
        gaps.append(np.abs(_state(rattle)[0][sites] - route.positions[sites]).max() / size)
        norm = np.linalg.norm(route.bodies.quaternion, axis=1)
        assert np.max(np.abs(norm - 1)) < 1e-12
    order = np.polyfit(np.log(dts), np.log(gaps), 1)[0]
    return np.array(gaps), order, iterations


def test_one_step_gap_is_third_order(routes):
    gaps, order, iterations = _gaps(routes, (0.01, 0.005, 0.0025), 0.0, kT=1.0)
    assert gaps[0] < 1e-5  # of the body size, at dt = 0.01 (measured 4.9e-9)
    assert 2.7 < order < 3.3, (gaps, order)  # measured 3.17
    assert max(iterations) < 20  # the omega iteration converged to 1e-12


def test_gap_over_unit_time_is_at_least_second_order_without_noise(routes):
    # smooth forces and drag (kT = 0, as in the calibration of the reference): the two
    # second-order schemes drift apart at second order or better (measured 2.8 here).  With
    # the thermal noise the gap grows as dt^1.5: the random force scales as dt^-1/2.
    gaps, order, _ = _gaps(routes, (0.02, 0.01, 0.005), 1.0, kT=0.0)
    assert gaps[1] < 1e-5, gaps
    assert order > 1.7, (gaps, order)


def test_the_route_needs_bodies():
    model = dpd.standard_fluid(box=5.0)
    simulation = dpd.create_simulation(model, platform="Reference")
    with pytest.raises(ValueError, match="rigid bodies"):
        QuaternionRoute(model, simulation.context, 0.01, 0.65)
