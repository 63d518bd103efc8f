"""Scenes: reading and writing TOML, errors that name the key and line, and a builder that
compiles only the effects a scene asks for (checked on the built System and integrator)."""

import dataclasses
import textwrap

import numpy as np
import openmm
import pytest

from openmm_dpd._protocol import PAIR_FORCE_GROUP
from openmm_dpd.integrator import DPDVerletIntegrator
from openmm_dpd.scene import (
    BodySpec,
    IntegratorSpec,
    OutputSpec,
    PairSpec,
    PolymerSpec,
    Scene,
    SceneError,
    TypeSpec,
    build,
    load_scene,
    scene_to_toml,
)

BASE = """\
name = "test"
box = 6.0
seed = 3

[types.W]
density = 3.0

[types.C]
mass = 1.0

[pairs.default]
a = 25.0
gamma = 4.5
"""


def _file(tmp_path, text: str):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _everything() -> Scene:
    """A scene with every kind of content: two types, a pair override, polymers, bodies."""
    return Scene(
        name="everything",
        box=[7.0, 7.0, 8.0],
        kT=1.0,
        seed=5,
        types={"W": TypeSpec(density=2.5), "P": TypeSpec(mass=1.5), "C": TypeSpec()},
        pairs={"default": PairSpec(a=25.0, gamma=4.5), "P-W": PairSpec(a=30.0, gamma=3.0)},
        polymers=[PolymerSpec(sequence=["P"] * 5, count=4, k=4.0, r0=0.0)],
        bodies=[BodySpec(shape="sphere", type="C", radius=1.2, count=2)],
        integrator=IntegratorSpec(dt=0.02, lambda_=0.6, steps=10, platform="Reference"),
        output=OutputSpec(observables=["kT", "pressure", "bodies"], trajectory="t.h5"),
    )


def _fingerprint(model) -> str:
    # the PythonForce serialises its pickled kernel tables, so the whole System compares
    return openmm.XmlSerializer.serialize(model.system)


def test_round_trip_through_toml_builds_the_identical_system(tmp_path):
    scene = _everything()
    path = tmp_path / "everything.toml"
    path.write_text(scene_to_toml(scene))
    again = load_scene(path)
    assert again == scene
    first, second = build(scene).model, build(again).model
    assert _fingerprint(first) == _fingerprint(second)
    np.testing.assert_array_equal(first.positions, second.positions)
    assert first.bead_types == second.bead_types
    assert first.bonds == second.bonds and len(first.bonds) == 4 * 4


def test_the_topology_shows_beads_polymers_and_bodies():
    model = build(_everything()).model
    chains = [c.id for c in model.topology.chains()]
    assert chains[:4] == ["polymer0", "polymer1", "polymer2", "polymer3"]
    assert "beads" in chains and chains[-2:] == ["body0", "body1"]
    residues = {r.name for r in model.topology.residues()}
    assert {"PLY", "BDY", "W"} <= residues


@pytest.mark.parametrize(
    "extra, key, line",
    [
        ("[integrator]\ndt = 0.04\nstepz = 10\n", "stepz", 17),
        ("[types.X]\nmas = 2.0\n", "mas", 16),
        ('[output]\nobservables = ["kT", "viscosity"]\n', "viscosity", 16),
        ('[integrator]\ndt = "small"\n', "dt", 16),
        ("[pairs.W-C]\na = -1.0\ngamma = 4.5\n", "a", 16),
        ('[[bodies]]\nshape = "cube"\ntype = "C"\n', "cube", 16),
        ('[[bodies]]\nshape = "sphere"\ntype = "Q"\nradius = 1.0\n', "Q", 17),
        ('[[polymers]]\nsequence = ["W", "Z"]\n', "Z", 16),
        ("[integrator]\nlambda = 1.5\n", "lambda", 16),
    ],
)
def test_bad_keys_and_values_name_the_key_and_its_line(tmp_path, extra, key, line):
    path = _file(tmp_path, BASE + "\n" + extra)
    with pytest.raises(SceneError) as error:
        load_scene(path)
    message = str(error.value)
    assert key in message
    assert f"line {line}" in message


def test_unknown_top_level_key_and_wrong_type_name_the_line(tmp_path):
    with pytest.raises(SceneError, match=r"boxx \(line 1\).*unknown key"):
        load_scene(_file(tmp_path, "boxx = 6.0\n" + BASE))
    with pytest.raises(SceneError, match=r"seed \(line 3\): expected int"):
        load_scene(_file(tmp_path, BASE.replace("seed = 3", "seed = 3.5")))


def test_scene_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_scene(tmp_path / "missing.toml")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(_file(tmp_path, "box = [6.0\n"))
    with pytest.raises(SceneError, match="no parameters for the pair"):
        load_scene(_file(tmp_path, BASE.replace("[pairs.default]", "[pairs.W-W]")))
    with pytest.raises(SceneError, match="needs 'radius'"):
        build(load_scene(_file(tmp_path, BASE + '[[bodies]]\nshape = "sphere"\ntype = "C"\n')))


# -- only the effects asked for ---------------------------------------------------------------


def _computations(integrator: DPDVerletIntegrator) -> str:
    return integrator.pretty_format()


def _fluid(**pair) -> Scene:
    return Scene(
        box=[5.0],
        kT=pair.pop("kT", 1.0),
        types={"W": TypeSpec(density=3.0)},
        pairs={"W-W": PairSpec(**pair)},
    )


def test_no_pair_force_and_no_predictor_without_friction():
    # the one pass evaluates the conservative force alone there: no friction, no noise
    default = build(_fluid(a=25.0, gamma=0.0, kT=0.0)).model.pair
    assert default is None or (default.conservative and not default.thermostat)
    split = _fluid(a=25.0, gamma=0.0, kT=0.0)
    split.integrator.fused_pairs = False
    model = build(split).model
    assert model.pair is None
    assert not any(isinstance(f, openmm.PythonForce) for f in model.system.getForces())
    script = _computations(DPDVerletIntegrator(model.system))
    assert "lambda_" not in script and "dpd_step" not in script
    thermostatted = build(_fluid(a=25.0, gamma=4.5)).model
    script = _computations(DPDVerletIntegrator(thermostatted.system))
    assert "dpd_step" in script and f"f{PAIR_FORCE_GROUP}" in script


def test_no_constraint_steps_and_no_bonds_without_bodies_and_polymers():
    model = build(_fluid(a=25.0, gamma=4.5)).model
    assert model.system.getNumConstraints() == 0
    assert "constrain" not in _computations(DPDVerletIntegrator(model.system))
    kinds = {type(f).__name__ for f in model.system.getForces()}
    pair = "PythonForce" if model.pair.route == "numba" else "Force"  # the plugin's, untyped
    # one System shape: the CustomNonbondedForce that defines C (in a CustomCVForce where the
    # pair kernel evaluates C) and the pair force
    defining = "CustomCVForce" if model.pair.conservative else "CustomNonbondedForce"
    assert kinds == {defining, pair}
    full = build(_everything()).model
    assert "constrain-x" in _computations(DPDVerletIntegrator(full.system))
    assert "HarmonicBondForce" in {type(f).__name__ for f in full.system.getForces()}


def test_bodies_without_friction_keep_a_pair_force_that_evaluates_nothing():
    scene = _everything()
    scene = dataclasses.replace(scene, pairs={"default": PairSpec(a=25.0, gamma=0.0)}, polymers=[])
    model = build(scene).model
    assert model.pair is not None and not model.pair.thermostat


def test_virial_and_constraint_records_only_when_stress_is_asked():
    quiet = _everything()
    quiet = dataclasses.replace(quiet, output=OutputSpec(observables=["kT", "bodies"]))
    built = build(quiet)
    assert not built.needs_virial and not built.needs_constraint_forces
    assert not built.model.pair.compute_virial
    loud = build(_everything())
    assert loud.needs_virial and loud.needs_constraint_forces


def test_validation_of_scene_values():
    with pytest.raises(SceneError, match="box"):
        _fluid(a=25.0, gamma=4.5).__class__(
            box=[0.0], types={"W": TypeSpec()}, pairs={"default": PairSpec()}
        )
    with pytest.raises(SceneError, match="count or density, not both"):
        Scene(box=[5.0], types={"W": TypeSpec(count=3, density=3.0)}, pairs={})
    with pytest.raises(SceneError, match="type name"):
        Scene(box=[5.0], types={"water molecule": TypeSpec()}, pairs={})
    with pytest.raises(SceneError, match="r_cut"):
        Scene(box=[5.0], types={"W": TypeSpec()}, pairs={"W-W": PairSpec(r_cut=0.0)})
    with pytest.raises(SceneError, match="same method"):
        Scene(
            box=[9.0],
            types={"W": TypeSpec(), "C": TypeSpec()},
            pairs={"default": PairSpec()},
            bodies=[
                BodySpec(shape="sphere", type="C", radius=1.0),
                BodySpec(shape="sphere", type="C", radius=1.0, method="quaternion"),
            ],
        )
    with pytest.raises(SceneError, match="'bodies' needs rigid bodies"):
        Scene(
            box=[5.0],
            types={"W": TypeSpec()},
            pairs={"default": PairSpec()},
            output=OutputSpec(observables=["bodies"]),
        )
    with pytest.raises(SceneError, match="one bond law"):
        Scene(
            box=[5.0],
            types={"P": TypeSpec()},
            pairs={"default": PairSpec()},
            polymers=[PolymerSpec(["P", "P"]), PolymerSpec(["P", "P"], k=8.0)],
        )


def test_counts_and_densities_place_the_beads_asked_for():
    built = build(_everything())
    types = built.model.bead_types
    assert types.count("P") == 20
    assert types.count("C") > 0
    # W fills the box at density 2.5, less the beads inside the two spheres
    assert 0.85 * 2.5 * 7 * 7 * 8 < types.count("W") < 2.5 * 7 * 7 * 8
    exact = Scene(box=[5.0], types={"W": TypeSpec(count=123)}, pairs={"default": PairSpec()})
    assert build(exact).model.n_particles == 123


def test_integrator_threads_and_determinism_reach_the_cpu_platform(tmp_path):
    from openmm_dpd.runner import simulation_for

    several = _file(tmp_path, BASE + "\n[integrator]\nthreads = 2\ndeterministic = false\n")
    simulation = simulation_for(build(load_scene(several)))
    assert simulation.context.getPlatform().getPropertyValue(simulation.context, "Threads") == "2"
    # a deterministic run of the split path gives OpenMM's CustomNonbondedForce one thread
    split = BASE + "\n[integrator]\nfused_pairs = false\n"
    simulation = simulation_for(build(load_scene(_file(tmp_path, split))))
    assert simulation.context.getPlatform().getPropertyValue(simulation.context, "Threads") == "1"
    refused = _file(tmp_path, split + "threads = 2\n")
    with pytest.raises(ValueError, match=r"integrator\.deterministic = false"):
        simulation_for(build(load_scene(refused)))
