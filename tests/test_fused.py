"""The fused pair path (conservative + dissipative + random in one kernel pass) against the
split one (OpenMM's CustomNonbondedForce + the kernel): the same forces, the same physics."""

import dataclasses

import numpy as np

from openmm_dpd import build_system, create_simulation, sphere, suspension
from openmm_dpd._protocol import CONSERVATIVE_GROUP
from openmm_dpd.forces import defined_by
from openmm_dpd.observables import ObservableReporter, estimate
from openmm_dpd.scene import IntegratorSpec, OutputSpec, PairSpec, Scene, TypeSpec, build


def _scene(fused, **changes):
    return Scene(
        box=[5.0],
        types={"A": TypeSpec(density=1.5), "B": TypeSpec(density=1.5)},
        pairs={"default": PairSpec(a=25.0, gamma=4.5), "A-B": PairSpec(a=40.0, gamma=3.0)},
        seed=4,
        integrator=IntegratorSpec(dt=0.04, platform="Reference", fused_pairs=fused, **changes),
        output=OutputSpec(),
    )


def _forces(model):
    simulation = create_simulation(model, dt=0.04, platform="Reference")
    simulation.step(3)
    state = simulation.context.getState(getForces=True, getPositions=True)
    return state.getForces(asNumpy=True)._value, state.getPositions(asNumpy=True)._value


def test_fused_and_split_give_the_same_forces():
    split, fused = build(_scene(False)).model, build(_scene(True)).model
    # one System shape: both carry the CustomNonbondedForce that defines C, in its group
    for model in (split, fused):
        defining = [f for f in model.system.getForces() if defined_by(f) is not None]
        assert [f.getForceGroup() for f in defining] == [CONSERVATIVE_GROUP]
    assert fused.pair.conservative and not split.pair.conservative
    # where the kernel evaluates C, the definition sits in a CustomCVForce, out of the reach
    # of the CPU platform's neighbour-list upkeep at every evaluation (forces.defining_force)
    shapes = [
        {type(f).__name__ for f in m.system.getForces() if f.getForceGroup() == CONSERVATIVE_GROUP}
        for m in (split, fused)
    ]
    assert shapes == [{"CustomNonbondedForce"}, {"CustomCVForce"}]
    f_split, x_split = _forces(split)
    f_fused, x_fused = _forces(fused)
    np.testing.assert_allclose(x_fused, x_split, rtol=0, atol=1e-9)  # the same 3 steps
    scale = np.abs(f_split).max()
    assert np.abs(f_fused - f_split).max() < 1e-9 * scale


def test_fused_suspension_matches_the_split_one():
    def model(fused):
        base = suspension(sphere(1.0, "W"), 2, box=6.0, seed=3)
        if not fused:
            return base
        return build_system(
            base.params, base.bead_types[: base.bodies.frame_particles.min()], 6.0, seed=3,
            positions=base.positions[: base.bodies.frame_particles.min()],
            bodies=_placed(base), fused=True,
        )  # fmt: skip

    from openmm_dpd.rigid import place_bodies

    def _placed(base):
        return place_bodies([sphere(1.0, "W")] * 2, np.full(3, 6.0), 3, gap=0.0)

    f_split, _ = _forces(model(False))
    f_fused, _ = _forces(model(True))
    assert np.abs(f_fused - f_split).max() < 1e-9 * np.abs(f_split).max()


def test_fused_path_keeps_temperature_and_pressure():
    # the same scene, both paths, CPU: kT and pressure agree within 4 combined standard errors
    results = {}
    for fused in (False, True):
        scene = dataclasses.replace(_scene(fused), box=[6.0])
        scene.integrator.platform = "CPU"
        model = build(scene).model
        simulation = create_simulation(model, dt=0.04)
        simulation.step(300)
        recorder = ObservableReporter(model, reportInterval=2, pressure=True)
        simulation.reporters.append(recorder)
        simulation.step(1500)
        results[fused] = {k: estimate(v) for k, v in recorder.samples.items()}
    for name in ("kT", "pressure"):
        a, b = results[False][name], results[True][name]
        assert abs(a.mean - b.mean) < 4 * np.hypot(a.stderr, b.stderr), name
