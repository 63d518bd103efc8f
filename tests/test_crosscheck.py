"""The quaternion route against the RATTLE route, from the same state with the same noise.

Both routes integrate one sphere in the standard fluid: the RATTLE route with
DPDVerletIntegrator (frame + constraints), the quaternion route with QuaternionRoute, taking its
forces from a second, identical System (so the same kernel and the same random stream).
"""

import numpy as np
import pytest

import openmm_dpd as dpd
from openmm_dpd.quaternion import QuaternionRoute
from openmm_dpd.stress import body_constraint_virial, infer_constraint_forces, kinetic_tensor

LAMBDA = 0.65


def _model():
    return dpd.suspension(dpd.sphere(1.2, "W"), 1, box=6.0, seed=3)


def _state(simulation):
    s = simulation.context.getState(getPositions=True, getVelocities=True)
    return s.getPositions(asNumpy=True)._value, s.getVelocities(asNumpy=True)._value


@pytest.fixture(scope="module")
def routes():
    rattle_model = _model()
    rattle = dpd.create_simulation(
        rattle_model, dt=0.01, lambda_=LAMBDA, platform="Reference", record_constraint_forces=True
    )
    rattle.step(100)
    checkpoint = rattle.context.createCheckpoint()
    quaternion_model = _model()
    quaternion = dpd.create_simulation(
        quaternion_model, dt=0.01, lambda_=LAMBDA, platform="Reference"
    )
    return rattle_model, rattle, checkpoint, quaternion_model, quaternion


def _start(routes, dt, kT=1.0):
    """Both routes at the checkpointed state with step length dt and thermal energy kT;
    returns the quaternion route and the start state."""
    _, rattle, checkpoint, quaternion_model, quaternion = routes
    rattle.context.loadCheckpoint(checkpoint)
    rattle.integrator.setStepSize(dt)
    for context in (rattle.context, quaternion.context):
        context.setParameter("dpd_kT", kT)
    quaternion.context.setParameter("dpd_dt", dt)
    x, v = _state(rattle)
    route = QuaternionRoute(quaternion_model, quaternion.context, dt, LAMBDA)
    a = np.array(rattle.integrator.getPerDofVariableByName("a"))
    route.start(x, v, a, int(rattle.context.getParameter("dpd_step")))
    return route, x, v, a


def _gaps(routes, dts, time, kT):
    rattle_model, rattle = routes[:2]
    sites = rattle_model.bodies.site_particles
    size = 2 * dpd.sphere(1.2, "W").extent
    gaps, iterations = [], []
    for dt in dts:
        route, *_ = _start(routes, dt, kT)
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


def test_step_averaged_stress_agrees_at_second_order(routes):
    """One step of each route from the same state: the step-averaged stress (kinetic and pair
    parts at the end, half the position-half constraint part at the start plus half the
    velocity-half part at the end), RATTLE's from its corrections, the quaternion route's
    inferred from its trajectory."""
    rattle_model, rattle, checkpoint, quaternion_model, quaternion = routes
    masses = dpd.particle_masses(rattle_model.system)
    volume = rattle_model.volume
    frame = rattle_model.bodies.frames[0].particles
    for model in (rattle_model, quaternion_model):
        model.pair.compute_virial = True
    # the hand-over term at the start state needs that state's own pair forces: take them
    # from the RATTLE route's step into it
    rattle.context.loadCheckpoint(checkpoint)
    rattle.step(1)
    checkpoint = rattle.context.createCheckpoint()
    start_x, _ = _state(rattle)
    start_a = np.array(rattle.integrator.getPerDofVariableByName("a"))
    hand_over = body_constraint_virial(
        rattle_model, start_x, masses[:, None] * start_a, np.zeros_like(start_x)
    )
    shifted = (rattle_model, rattle, checkpoint, quaternion_model, quaternion)

    def lever(x, forces):
        d = x[frame] - x[frame].mean(axis=0)
        return d.T @ forces[frame]

    def stress(model, v1, x1, a1, f_position, f_velocity):
        w_start = hand_over + lever(start_x, f_position)
        w_end = body_constraint_virial(model, x1, masses[:, None] * a1, f_velocity)
        pair = model.pair.last_virial.sum(axis=0)
        return -(kinetic_tensor(masses, v1) + pair + 0.5 * (w_start + w_end)) / volume

    dts = (0.02, 0.01, 0.005)
    total, constraint, asymmetry = [], [], []
    for dt in dts:
        route, x0, v0, a0 = _start(shifted, dt)
        rattle.step(1)
        x1, v1 = _state(rattle)
        a1 = np.array(rattle.integrator.getPerDofVariableByName("a"))
        f_position, f_velocity = rattle.integrator.constraint_forces(masses)
        sigma_rattle = stress(rattle_model, v1, x1, a1, f_position, f_velocity)
        route.step()
        xq, vq, aq = route.positions, route.velocities, route.accelerations
        i_position, i_velocity = infer_constraint_forces(masses, x0, v0, xq, vq, a0, aq, dt)
        sigma_quaternion = stress(quaternion_model, vq, xq, aq, i_position, i_velocity)
        total.append(np.abs(sigma_rattle - sigma_quaternion).max() / np.abs(sigma_rattle).max())
        w_r = hand_over + lever(x0, f_position)
        w_q = hand_over + lever(x0, i_position)
        constraint.append(np.abs(w_r - w_q).max() / np.abs(w_r).max())
        for sigma in (sigma_rattle, sigma_quaternion):
            asymmetry.append(np.abs(sigma - sigma.T).max() / np.linalg.norm(sigma))
    order = np.polyfit(np.log(dts), np.log(total), 1)[0]
    assert total[1] < 2e-4, total  # measured 1.6e-9 at dt = 0.01
    assert constraint[1] < 1e-3, constraint  # position half, measured ~1e-7
    assert 1.7 < order < 2.3 + 0.3, (total, order)  # measured 2.28
    assert max(asymmetry) < 1e-12, asymmetry
