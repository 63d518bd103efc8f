"""Body forces (:mod:`openmm_dpd.body_forces`): the momentum they add, exactly; the periodic
Poiseuille field's two halves; a rigid body's share through its virtual sites; the scene keys
and their refusals; the periodic Poiseuille fit on a profile of known viscosity; the LAMMPS
deck; and ``openmm-dpd viscosity --method``.

The fit's tolerance is 3 of its own standard errors (pymbar's statistical inefficiency of the
per-sample curvature), with a fixed seed; the momentum checks are exact to rounding.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import openmm_dpd as dpd
from openmm_dpd.body_forces import (
    BODY_FORCE_GROUP,
    check_body_forces,
    force_limit,
    periodic_poiseuille_fit,
)
from openmm_dpd.cli import main
from openmm_dpd.errors import InputError, UnknownNameError
from openmm_dpd.scene import (
    BodySpec,
    ForceSpec,
    IntegratorSpec,
    OutputSpec,
    PairSpec,
    Scene,
    SceneError,
    TypeSpec,
    build,
    load_scene,
    scene_from_dict,
    scene_to_toml,
    simulation_for,
)


def mixture(forces=(), box=4.0, platform="Reference", **types) -> Scene:
    """W at density 3 and 20 beads of B, a = 25 everywhere; ``types``: B's TypeSpec keys."""
    return Scene(
        box=[box],
        types={"W": TypeSpec(density=3.0), "B": TypeSpec(count=20, mass=2.0, **types)},
        pairs={"default": PairSpec()},
        forces=list(forces),
        integrator=IntegratorSpec(dt=0.02, platform=platform),
    )


def momentum(simulation, masses):
    v = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    return masses @ v


def test_a_constant_force_on_one_type_adds_exactly_its_momentum():
    """No walls: pair forces cancel in pairs, so Σ m v grows by N_B f t, to rounding."""
    f = np.array([0.3, 0.0, -0.1])
    built = build(mixture(force=f.tolist()))
    simulation = simulation_for(built)
    masses = dpd.particle_masses(built.model.system)
    before = momentum(simulation, masses)
    simulation.step(100)
    expected = before + 20 * f * 100 * 0.02
    np.testing.assert_allclose(momentum(simulation, masses), expected, atol=1e-9 * masses.size)
    assert any("net force" in w for w in built.warnings)


def test_the_fused_path_integrates_the_body_force_too():
    scene = mixture([ForceSpec(force=[0.2, 0.0, 0.0])], platform="CPU")
    scene.integrator.fused_pairs = True
    built = build(scene)
    simulation = simulation_for(built)
    masses = dpd.particle_masses(built.model.system)
    before = momentum(simulation, masses)
    simulation.step(50)
    n = len(built.model.bead_types)
    expected = before + np.array([n * 0.2 * 50 * 0.02, 0.0, 0.0])
    np.testing.assert_allclose(momentum(simulation, masses), expected, atol=1e-9 * n)


def test_the_periodic_poiseuille_field_pushes_each_half_its_way():
    built = build(mixture([ForceSpec(kind="periodic-poiseuille", g=0.05, types=["W"])]))
    simulation = simulation_for(built)
    context = simulation.context
    x = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    x[:5, 1] += np.array([-4.0, 4.0, 8.0, -8.0, 12.0])  # images in y: folded back
    context.setPositions(x)
    forces = context.getState(getForces=True, groups={BODY_FORCE_GROUP}).getForces(asNumpy=True)
    forces = forces._value
    is_w = np.array(built.model.bead_types) == "W"
    lower = np.mod(x[:, 1], 4.0) < 2.0
    np.testing.assert_array_equal(forces[is_w, 0], np.where(lower[is_w], 0.05, -0.05))
    assert not np.any(forces[~is_w]) and not np.any(forces[:, 1:])
    # the momentum it adds is Σ ±g over the beads where they stand, step by step
    masses = dpd.particle_masses(built.model.system)
    before = momentum(simulation, masses)
    added = 0.0
    for _ in range(20):
        f = context.getState(getForces=True, groups={BODY_FORCE_GROUP}).getForces(asNumpy=True)
        first = f._value[:, 0].sum()
        simulation.step(1)
        f = context.getState(getForces=True, groups={BODY_FORCE_GROUP}).getForces(asNumpy=True)
        added += 0.5 * 0.02 * (first + f._value[:, 0].sum())
    assert momentum(simulation, masses)[0] - before[0] == pytest.approx(added, abs=1e-9 * 200)


def test_a_force_on_a_rigid_bodys_beads_reaches_its_frame_whole():
    """The sites are virtual: OpenMM hands their forces to the frame particles, which then
    carry exactly the total force and the torque of the beads' forces."""
    scene = Scene(
        box=[8.0],
        types={"W": TypeSpec(density=1.0), "C": TypeSpec(force=[0.1, -0.2, 0.05])},
        pairs={"default": PairSpec()},
        bodies=[BodySpec(shape="sphere", type="C", radius=1.5)],
        integrator=IntegratorSpec(platform="Reference"),
    )
    built = build(scene)
    context = simulation_for(built).context
    state = context.getState(getPositions=True, getForces=True, groups={BODY_FORCE_GROUP})
    x, forces = state.getPositions(asNumpy=True)._value, state.getForces(asNumpy=True)._value
    bodies = built.model.bodies
    frame = np.asarray(bodies.frames[0].particles)
    sites = bodies.site_particles
    f = np.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(forces[frame].sum(axis=0), len(sites) * f, atol=1e-12)
    origin = x[frame].mean(axis=0)
    torque_frame = np.cross(x[frame] - origin, forces[frame]).sum(axis=0)
    torque_sites = np.cross(x[sites] - origin, np.broadcast_to(f, (len(sites), 3))).sum(axis=0)
    np.testing.assert_allclose(torque_frame, torque_sites, atol=1e-10)
    assert not np.any(forces[: len(x) - len(frame) - len(sites)])  # the solvent: no force


@pytest.mark.parametrize("method", ["rattle", "quaternion"])
def test_a_force_on_a_bodys_beads_adds_exactly_its_momentum_on_either_route(method):
    scene = Scene(
        box=[8.0],
        types={"W": TypeSpec(density=1.0), "C": TypeSpec(force=[0.1, 0.0, 0.0])},
        pairs={"default": PairSpec()},
        bodies=[BodySpec(shape="sphere", type="C", radius=1.5, method=method)],
        integrator=IntegratorSpec(platform="Reference", dt=0.02),
    )
    built = build(scene)
    simulation = simulation_for(built)
    masses = dpd.particle_masses(built.model.system)

    def total():  # the quaternion route holds its own velocities (the Context's are scratch)
        if method == "quaternion":
            return masses @ simulation.route.velocities
        return momentum(simulation, masses)

    before = total()
    simulation.step(10)
    sites = len(built.model.bodies.site_particles)
    expected = before + np.array([sites * 0.1 * 10 * 0.02, 0.0, 0.0])
    np.testing.assert_allclose(total(), expected, atol=1e-9 * masses.size)


def test_the_scene_keys_round_trip_through_toml(tmp_path):
    scene = mixture(
        [ForceSpec(kind="periodic-poiseuille", g=0.04, types=["W"])], force=[0.0, 0.0, -0.5]
    )
    path = tmp_path / "forces.toml"
    path.write_text(scene_to_toml(scene))
    again = load_scene(path)
    assert again.forces == scene.forces and again.types["B"].force == [0.0, 0.0, -0.5]
    kinds = [type(f).__name__ for f in again.body_forces()]
    assert kinds == ["ConstantForce", "PeriodicPoiseuille"]
    assert again.poiseuille.g == 0.04 and again.poiseuille.bead_types == ("W",)


def test_a_scene_without_forces_builds_no_body_force():
    built = build(mixture())
    assert not built.model.body_forces
    groups = {f.getForceGroup() for f in built.model.system.getForces()}
    assert BODY_FORCE_GROUP not in groups


def base() -> dict:
    return {
        "box": 4.0,
        "types": {"W": {"density": 3.0}},
        "pairs": {"default": {}},
        "integrator": {"platform": "Reference"},
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"forces": [{"force": [0.0, math.inf, 0.0]}]}, "must be finite"),
        ({"forces": [{"force": [30.0, 0.0, 0.0]}]}, "exceeds the limit 25"),
        ({"forces": [{"force": [1.0, 2.0]}]}, "three components"),
        ({"forces": [{"kind": "periodic-poiseuille"}]}, "needs g"),
        ({"forces": [{"kind": "periodic-poiseuille", "g": 0.05, "force": [1, 0, 0]}]},
         "belongs to the other kind"),
        ({"forces": [{"kind": "periodic-poiseuille", "g": math.nan}]}, "must be finite"),
        ({"forces": [{"kind": "gravity", "force": [0, 0, -1]}]}, "use one of constant"),
        ({"forces": [{"force": [0, 0, -1], "types": ["X"]}]}, "unknown bead type 'X'"),
        ({"forces": [{"kind": "periodic-poiseuille", "g": 0.05}], "shear": {"rate": 0.1}},
         "with Lees–Edwards shear"),
        ({"forces": [{"kind": "periodic-poiseuille", "g": 0.05}],
          "output": {"observables": ["profile"], "profile_bins": 11}}, "even number of bins"),
        ({"output": {"observables": ["profile"]}}, "periodic-poiseuille"),
        ({"types": {"W": {"density": 3.0, "force": 1.0}}}, "three components"),
    ],
)  # fmt: skip
def test_bad_forces_are_refused_naming_the_key(change, message):
    data = base() | change
    with pytest.raises(SceneError, match=message):
        scene_from_dict(data)


def test_a_toml_error_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        'box = 4.0\n[types.W]\ndensity = 3.0\n[pairs.default]\n\n[[forces]]\nkind = "constant"\n'
        "force = [0.0, 0.0, 1e9]\n"
    )
    with pytest.raises(SceneError, match=r"forces\[0\] \(line 6\).*exceeds the limit"):
        load_scene(path)


def test_the_limit_is_the_largest_repulsion_or_kT_per_cutoff():
    params = dpd.DPDParameters(kT=1.0)
    params.add_type("A")
    params["A", "A"] = dict(a=0.0, gamma=4.5, r_cut=0.5)
    assert force_limit(params, ["A"]) == 2.0  # an ideal gas: kT / r_c
    params.add_type("B")
    params["A", "B"] = dict(a=40.0, gamma=4.5, r_cut=1.0)
    params["B", "B"] = dict(a=25.0, gamma=4.5, r_cut=1.0)
    assert force_limit(params, ["A", "B"]) == 40.0
    with pytest.raises(UnknownNameError, match="'Z', which does not exist"):
        check_body_forces([dpd.ConstantForce([0, 0, 1], "Z")], params, ["A"])
    with pytest.raises(InputError, match="Lees–Edwards"):
        check_body_forces([dpd.PeriodicPoiseuille(0.05)], params, ["A"], shear_rate=0.1)


def test_build_system_refuses_the_field_with_shear():
    params = dpd.DPDParameters(types={"W": 1.0})
    params["W", "W"] = dict(a=25.0, gamma=4.5, r_cut=1.0)
    rng = np.random.default_rng(1)
    with pytest.raises(InputError, match="Lees–Edwards"):
        dpd.build_system(params, ["W"] * 200, 4.0, 1, positions=rng.random((200, 3)) * 4,
                         shear_rate=0.1, body_forces=[dpd.PeriodicPoiseuille(0.05)])  # fmt: skip


def test_the_fit_recovers_the_viscosity_of_a_known_profile():
    """Exact parabolas of η = 0.87 (with an offset and a drift per half) plus white noise:
    η within 3 of the fit's standard errors, and that error matching the noise's."""
    length, bins, n, g, eta = 10.0, 20, 3.0, 0.05, 0.87
    y = (np.arange(bins) + 0.5) * length / bins
    d = length / 2
    local = np.where(y < d, y, y - d)
    sign = np.where(y < d, 1.0, -1.0)
    exact = sign * n * g / (2 * eta) * local * (d - local) + 0.01 + 0.002 * local
    rng = np.random.default_rng(7)
    samples = exact + rng.normal(scale=0.05, size=(4000, bins))
    fit = periodic_poiseuille_fit(y, samples, length, n, g)
    assert abs(fit["eta"] - eta) < 3 * fit["eta_stderr"]
    assert 0.5 < fit["eta_stderr_blocks"] / fit["eta_stderr"] < 2.0
    assert fit["bins_fitted"] == bins
    np.testing.assert_allclose(
        fit["fit"], samples.mean(axis=0), atol=4 * 0.05 / math.sqrt(4000) * 3
    )
    excluded = periodic_poiseuille_fit(y, samples, length, n, g, exclude=1.0)
    assert excluded["bins_fitted"] == 12 and excluded["eta_stderr"] > fit["eta_stderr"]
    with pytest.raises(InputError, match="at least 3 profile bins"):
        periodic_poiseuille_fit(y, samples, length, n, g, exclude=2.0)


def poiseuille_scene(tmp_path, steps=600) -> Scene:
    return Scene(
        box=[6.0],
        types={"W": TypeSpec(density=3.0)},
        pairs={"W-W": PairSpec()},
        forces=[ForceSpec(kind="periodic-poiseuille", g=0.1)],
        integrator=IntegratorSpec(fused_pairs=True, steps=steps, equilibration=300),
        output=OutputSpec(directory=str(tmp_path), observables=["kT", "profile"], profile_bins=12),
    )


def test_a_periodic_poiseuille_run_reports_its_viscosity(tmp_path):
    from openmm_dpd.runner import run_scene

    result = run_scene(poiseuille_scene(tmp_path), progress=False)
    summary = result.summary["poiseuille"]
    for key in ("eta", "eta_stderr", "eta_stderr_blocks", "kT_peculiar"):
        assert summary[key] is not None
    assert summary["kinks_excluded"] is None  # 6 bins a half: too few a cutoff from a kink
    profile = np.loadtxt(result.files["profile"], delimiter=",", skiprows=1)
    lower = profile[:, 0] < 3.0
    # the flow runs with the field: +x below L_y/2, -x above, each well past its error
    assert np.all(profile[lower, 1][1:-1] > 3 * profile[lower, 2][1:-1])
    assert np.all(-profile[~lower, 1][1:-1] > 3 * profile[~lower, 2][1:-1])
    assert summary["kT_flow"] > 0 and summary["kT_peculiar"] < summary["kT"]


def test_the_lammps_deck_adds_the_forces(tmp_path):
    from openmm_dpd.export import export_lammps

    scene = mixture([ForceSpec(kind="periodic-poiseuille", g=0.05, types=["W"])],
                    force=[0.0, 0.0, -0.5])  # fmt: skip
    scene.output.observables = ["kT", "profile"]
    export = export_lammps(scene, tmp_path / "deck")
    text = export.input_file.read_text()
    assert "group pushed0 type 2\nfix push0 pushed0 addforce 0.0 0.0 -0.5" in text
    assert 'variable poiseuille1 atom "0.05*(1-2*((y-4.0*floor(y/4.0))>=2.0))"' in text
    assert "fix push1 pushed1 addforce v_poiseuille1 0.0 0.0" in text
    meta = json.loads((tmp_path / "deck" / "export.json").read_text())
    assert meta["poiseuille"] == {"g": 0.05, "density": pytest.approx(3.0)}


def test_viscosity_method_with_equilibrium_is_refused_by_name(capsys):
    code = main(["viscosity", "--method", "all", "--equilibrium"])
    assert code == 2 and "leave out" in capsys.readouterr().err


def test_viscosity_methods_make_one_table(tmp_path):
    """Short (box 6): Lees–Edwards at one rate, then periodic Poiseuille; each row has η ±
    stderr, the second says how far it lies from the first, the profile and picture exist."""
    scene = poiseuille_scene(tmp_path)
    scene.forces = []  # the study adds the field itself
    scene.output.observables = ["kT"]
    path = tmp_path / "fluid.toml"
    path.write_text(scene_to_toml(scene))
    argv = ["viscosity", str(path), "--method", "lees-edwards", "--rates", "0.4", "--steps",
            "300", "--method", "periodic-poiseuille", "--g", "0.1", "--poiseuille-steps",
            "1000", "--equilibrate", "300", "--no-progress", "--output-dir",
            str(tmp_path / "out"), "--json", str(tmp_path / "m.json")]  # fmt: skip
    assert main(argv) == 0
    first, second = json.loads((tmp_path / "m.json").read_text())["methods"]
    assert first["method"] == "lees-edwards" and [r["rate"] for r in first["rates"]] == [0.4]
    assert second["method"] == "periodic-poiseuille" and second["g"] == 0.1
    for row in (first, second):
        assert row["eta"] > 0 and row["eta_stderr"] > 0
    combined = math.hypot(first["eta_stderr"], second["eta_stderr"])
    apart = (second["eta"] - first["eta"]) / combined
    assert second["sigmas_from_lees-edwards"] == pytest.approx(apart)
    assert second["steps"] == 1000 and (tmp_path / "out" / second["file"]).is_file()
    assert (tmp_path / "out" / second["picture"]).stat().st_size > 0


def _lammps_missing() -> str | None:
    from openmm_dpd.export import LammpsNotFoundError, find_lammps

    try:
        find_lammps()
    except LammpsNotFoundError as missing:
        return str(missing)
    return None


@pytest.mark.skipif(_lammps_missing() is not None, reason="LAMMPS is not installed")
def test_lammps_runs_the_forces_and_its_summary_fits_the_field(tmp_path):
    """Short (LAMMPS, 1 rank): the deck with the field runs, and the summary fits the W
    beads' profile as openmm-dpd fits its own."""
    from openmm_dpd.export import export_lammps, run_lammps, summarize_lammps

    scene = mixture([ForceSpec(kind="periodic-poiseuille", g=0.1, types=["W"])], box=6.0)
    scene.integrator.steps, scene.integrator.equilibration = 600, 200
    scene.output.observables, scene.output.profile_bins = ["kT", "profile"], 12
    export = export_lammps(scene, tmp_path / "deck")
    run_lammps(export.directory, export.files["input"], ranks=1, timeout=300)
    fit = summarize_lammps(export.directory)["poiseuille"]
    assert fit["eta"] > 0 and fit["eta_stderr"] > 0 and fit["density"] == pytest.approx(3.0)
