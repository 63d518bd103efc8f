"""Export to LAMMPS (issue 13): the deck is the built System (read back, and as LAMMPS reads
it), bad input is refused by name, and each example scene run under LAMMPS on 2 MPI ranks
agrees with our run within the combined standard errors.

The scenes are the four examples made small (box 6, the suspension box 8 with 4 spheres:
the same volume fraction) and short, so that all of this stays well under a minute and a
half on 2 cores.  The LAMMPS tests need the ``lammps[mpi]`` wheel (``pip install -e
".[lammps]"``; CI installs it) and are skipped with that reason where it is missing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from openmm_dpd.cli import main
from openmm_dpd.export import (
    INSTALL_HINT,
    ExportError,
    LammpsNotFoundError,
    export_lammps,
    find_lammps,
    initial_state,
    load_trajectory,
    open_lammps,
    read_data,
    run_lammps,
    summarize_lammps,
)
from openmm_dpd.model import create_simulation, particle_masses
from openmm_dpd.observables import degrees_of_freedom, kinetic_temperature
from openmm_dpd.rigid import FRAME_TYPE
from openmm_dpd.scene import build, load_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCENES = ["standard_fluid", "binary_mixture", "polymer_solution", "suspension"]

try:
    find_lammps()
    LAMMPS = None
except LammpsNotFoundError as missing:
    LAMMPS = str(missing)
needs_lammps = pytest.mark.skipif(LAMMPS is not None, reason=f"{LAMMPS}")


def small_scene(name: str, steps: int = 1500, equilibration: int = 300):
    """An example scene in a small box, its bead counts scaled with the volume."""
    scene = load_scene(EXAMPLES / f"{name}.toml")
    box = 8.0 if name == "suspension" else 6.0
    scale = box**3 / float(np.prod(scene.box_lengths))
    types = {
        key: dataclasses.replace(t, count=None if t.count is None else round(t.count * scale))
        for key, t in scene.types.items()
    }
    polymers = [dataclasses.replace(p, count=round(p.count * scale)) for p in scene.polymers]
    bodies = [dataclasses.replace(b, count=round(b.count * scale)) for b in scene.bodies]
    output = dataclasses.replace(
        scene.output,
        rdf_interval=100,
        trajectory=scene.output.trajectory if name == "suspension" else "",
        plot="",
    )
    integrator = dataclasses.replace(scene.integrator, steps=steps, equilibration=equilibration)
    return dataclasses.replace(
        scene,
        box=[box],
        types=types,
        polymers=polymers,
        bodies=bodies,
        output=output,
        integrator=integrator,
    )


# -- the export is the built System ------------------------------------------------------------


@pytest.mark.parametrize("name", SCENES)
def test_the_data_file_and_pair_table_are_the_built_system(name, tmp_path):
    scene = small_scene(name)
    deck = export_lammps(scene, tmp_path, name=name)
    built = build(scene)  # the same scene builds the same System (seeded)
    model = built.model
    positions, velocities = initial_state(built)
    beads = np.array([i for i, t in enumerate(model.bead_types) if t != FRAME_TYPE])
    data = read_data(tmp_path / f"data.{name}")

    assert data.type_names == list(model.params.type_names)
    assert data.masses.tolist() == [model.params.mass(t) for t in data.type_names]
    assert [data.type_names[t - 1] for t in data.types] == [model.bead_types[i] for i in beads]
    assert np.all((data.positions >= 0) & (data.positions < model.box_lengths))
    np.testing.assert_allclose(data.unwrapped, positions[beads], rtol=0, atol=1e-12)
    # and those are the built positions (the bodies' beads as placed, to the constraint
    # solver's tolerance)
    np.testing.assert_allclose(data.unwrapped, model.positions[beads], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(data.velocities, velocities[beads])
    # the beads carry the kinetic energy of our massive particles (a body's frame has the
    # body's mass and inertia): the velocities of the body beads are its rigid motion
    masses = particle_masses(model.system)
    ours = kinetic_temperature(velocities, masses, degrees_of_freedom(model.system))
    theirs = np.einsum("i,ij,ij->", data.masses[data.types - 1], data.velocities, data.velocities)
    assert theirs / degrees_of_freedom(model.system) == pytest.approx(ours, rel=1e-12)
    assert np.abs(data.masses[data.types - 1] @ data.velocities).max() < 1e-9

    lammps_id = {int(i): k + 1 for k, i in enumerate(beads)}
    if model.bonds:
        expected = {(lammps_id[i], lammps_id[j]) for i, j in model.bonds}
        assert {(int(i), int(j)) for _, i, j in data.bonds} == expected
        assert set(data.bonds[:, 0]) == {1}
    if model.bodies is not None and len(model.bodies):
        site_ids = [lammps_id[int(i)] - 1 for i in model.bodies.site_particles]
        body_molecules = data.molecules[site_ids]
        for b in range(len(model.bodies)):
            ids = set(body_molecules[model.bodies.site_body == b])
            assert len(ids) == 1 and 0 not in ids  # one non-zero molecule ID per body
        assert len(set(body_molecules)) == len(model.bodies)
        others = np.setdiff1d(np.arange(len(beads)), site_ids)
        assert not set(data.molecules[others]) & set(body_molecules)  # solvent outside

    script = (tmp_path / f"in.{name}").read_text()
    coefficients = {}
    for line in script.splitlines():
        if line.startswith("pair_coeff"):
            i, j, a, gamma, r_cut = line.split("#")[0].split()[1:]
            assert (int(i), int(j)) not in coefficients  # each pair once
            coefficients[int(i), int(j)] = (float(a), float(gamma), float(r_cut))
    names = data.type_names
    expected = {}
    for i in range(len(names)):
        for j in range(i, len(names)):
            p = model.params[names[i], names[j]]
            expected[i + 1, j + 1] = (p.a, p.gamma, p.r_cut)
    assert coefficients == expected  # every i <= j, no mixing rule
    assert f"pair_style dpd {model.params.kT!r} " in script
    assert f"fix dpd {'free' if model.bodies else 'all'} mvv/dpd {scene.integrator.lambda_!r}" in (
        script
    )
    if model.bonds:
        k = scene.polymers[0].k
        assert f"bond_coeff 1 {k / 2!r} {scene.polymers[0].r0!r}" in script  # K = k/2
        assert "special_bonds lj 1.0 1.0 1.0" in script  # bonded beads keep their DPD forces
    if model.bodies:
        assert "fix rigid bodies rigid/nve/small molecule" in script
        assert "neigh_modify exclude molecule/intra bodies" in script
    for difference in ("seed + rank",) + (("NO_SQUISH", "lambda = 1/2") if model.bodies else ()):
        assert difference in script
    assert deck.files["input"] == f"in.{name}"


def fene_excluded_scene():
    """The polymer solution with FENE bonds whose bonded beads lose their repulsion."""
    scene = small_scene("polymer_solution")
    polymers = [
        dataclasses.replace(p, bond="fene", k=10.0, r_max=2.0, exclude_bonded=True)
        for p in scene.polymers
    ]
    return dataclasses.replace(scene, polymers=polymers)


@needs_lammps
@pytest.mark.parametrize("name", ["polymer_solution", "polymer_fene", "suspension"])
def test_lammps_reads_the_deck_as_the_built_system(name, tmp_path, monkeypatch):
    """LAMMPS itself reads the deck (``run 0``): its potential energy is our conservative
    and bond energy (pair coefficients, K = k/2, FENE with epsilon = 0, bonded pairs without
    repulsion under exclude_bonded, intra-body pairs excluded), its kT at step 0 ours
    (velocities, masses, degrees of freedom), its bodies our bodies' masses and principal
    moments."""
    scene = fene_excluded_scene() if name == "polymer_fene" else small_scene(name)
    export_lammps(scene, tmp_path, name=name)
    built = build(scene)
    model = built.model
    spec = scene.integrator
    # Reference: double precision (the CPU platform sums the nonbonded energy in float)
    simulation = create_simulation(model, dt=spec.dt, lambda_=spec.lambda_, platform="Reference")
    state = simulation.context.getState(getEnergy=True, getVelocities=True, groups=set(range(31)))
    energy = state.getPotentialEnergy()._value
    masses = particle_masses(model.system)
    velocities = state.getVelocities(asNumpy=True)._value
    kT = kinetic_temperature(velocities, masses, degrees_of_freedom(model.system))

    monkeypatch.chdir(tmp_path)
    lmp = open_lammps(["-log", "none", "-screen", "none", "-var", "equilibration", "0",
                       "-var", "steps", "0"])  # fmt: skip
    try:
        from lammps import LMP_STYLE_GLOBAL, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY, LMP_TYPE_SCALAR

        lmp.file(f"in.{name}")
        pe = lmp.extract_compute("thermo_pe", LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR)
        assert pe == pytest.approx(energy, rel=1e-10)
        assert lmp.get_thermo("temp") == pytest.approx(kT, rel=1e-10)
        if model.bodies:
            lmp.command("compute body bodies rigid/local rigid mass inertiax inertiay inertiaz")
            lmp.command("run 0 post no")
            local = lmp.numpy.extract_compute("body", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
            theirs = np.column_stack([local[:, 0], np.sort(local[:, 1:], axis=1)])
            ours = np.array([[f.mass, *np.sort(f.moments)] for f in model.bodies.frames])
            order = np.lexsort(theirs.T[::-1]), np.lexsort(ours.T[::-1])
            theirs, ours = theirs[order[0]], ours[order[1]]
            np.testing.assert_allclose(theirs, ours, rtol=1e-9)
    finally:
        lmp.close()


@needs_lammps
def test_a_run_the_watchdog_stops_is_summarised_with_its_error(tmp_path, capsys):
    scene = small_scene("standard_fluid", steps=200, equilibration=0)
    scene = dataclasses.replace(scene, integrator=dataclasses.replace(scene.integrator, max_kT=0.5))
    deck = export_lammps(scene, tmp_path)
    with pytest.raises(RuntimeError, match="Fix halt"):
        run_lammps(deck.directory, deck.files["input"])
    assert main(["summarize-lammps", str(tmp_path)]) == 2
    assert "integrator.max_kT" in capsys.readouterr().err


# -- bad input ---------------------------------------------------------------------------------


def test_a_scheme_lammps_cannot_run_is_refused_by_name(tmp_path, capsys):
    scene = small_scene("standard_fluid")
    scene = dataclasses.replace(
        scene, integrator=dataclasses.replace(scene.integrator, scheme="self-consistent")
    )
    with pytest.raises(ExportError, match=r'integrator\.scheme = "self-consistent".*lambda'):
        export_lammps(scene, tmp_path / "deck")
    assert not (tmp_path / "deck").exists()  # refused before anything is written
    path = tmp_path / "scene.toml"
    text = (EXAMPLES / "standard_fluid.toml").read_text()
    path.write_text(text.replace("lambda = 0.65", 'lambda = 0.65\nscheme = "self-consistent"'))
    code = main(["export", str(path), "--to", "lammps", "--output-dir", str(tmp_path / "d")])
    assert code == 2
    assert "integrator.scheme" in capsys.readouterr().err


def test_an_existing_folder_is_not_overwritten_without_force(tmp_path, capsys):
    scene_file = str(EXAMPLES / "standard_fluid.toml")
    out = tmp_path / "deck"
    argv = ["export", scene_file, "--to", "lammps", "--output-dir", str(out), "--seed", "3"]
    assert main(argv) == 0
    assert "mpiexec -n 2 lmp -in in.standard_fluid" in capsys.readouterr().out
    script = (out / "in.standard_fluid").read_text()
    (out / "observables.csv").write_text("step,time,kT\n")  # an earlier run's output
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "observables.csv").exists()
    assert main([*argv, "--force", "--seed", "5"]) == 0
    assert not (out / "observables.csv").exists()  # a stale output cannot be summarised
    assert (out / "in.standard_fluid").read_text() != script
    assert "variable seed index 6" in (out / "in.standard_fluid").read_text()


def test_without_lammps_the_export_works_and_the_comparison_says_how_to_install(
    tmp_path, monkeypatch, capsys
):
    import shutil
    import sys

    monkeypatch.setattr(sys, "prefix", str(tmp_path / "empty"))
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(LammpsNotFoundError, match=re.escape('pip install -e ".[lammps]"')):
        find_lammps()
    scene_file = str(EXAMPLES / "standard_fluid.toml")
    assert main(["export", scene_file, "--to", "lammps", "--output-dir", str(tmp_path / "d")]) == 0
    argv = ["compare-lammps", scene_file, "--output-dir", str(tmp_path / "c"), "--no-progress"]
    assert main(argv) == 2
    assert INSTALL_HINT in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="run the deck first"):
        summarize_lammps(tmp_path / "d")


# -- the LAMMPS run agrees with ours -------------------------------------------------------------


@pytest.fixture(scope="module", params=SCENES)
def compared(request, tmp_path_factory):
    """Our run and the LAMMPS run (2 MPI ranks) of one small example scene."""
    if LAMMPS is not None:
        pytest.skip(LAMMPS)
    from openmm_dpd.studies.lammps import compare_with_lammps

    directory = tmp_path_factory.mktemp(request.param)
    return request.param, compare_with_lammps(small_scene(request.param), directory, ranks=2)


# The tolerance is 4 combined standard errors, sqrt(s_ours^2 + s_lammps^2), each s from the
# run's own samples with its correlation time (pymbar's statistical inefficiency).  For a
# Gaussian difference 4 sigma is exceeded with probability 6e-5 per row; the ~25 rows of the
# four scenes then fail together with probability about 0.2 %, and a little more because a
# short run's standard error is itself uncertain by ~20 %.  Both runs are seeded (LAMMPS on a
# fixed rank count repeats itself), so CI sees the same numbers every time.
Z = 4.0


@needs_lammps
def test_the_lammps_run_agrees_with_ours(compared):
    name, result = compared
    rows = {row["observable"]: row for row in result["rows"]}
    expected = {"kT", "pressure", "g(r < r_c) all"}
    if name == "suspension":
        expected |= {"body_kT_translational", "body_kT_rotational"}
    assert expected <= set(rows)
    for row in rows.values():
        assert row["combined_stderr"] > 0, row
        assert abs(row["difference"]) <= Z * row["combined_stderr"], row


@needs_lammps
def test_the_lammps_summary_has_our_keys(compared, tmp_path):
    name, result = compared
    ours, theirs = result["openmm_dpd"], result["lammps"]
    assert set(theirs["observables"]) == set(ours["observables"])
    for entry in theirs["observables"].values():
        assert {"mean", "stderr", "units", "n_samples", "inefficiency"} <= set(entry)
    assert theirs["observables"]["kT"]["n_samples"] == ours["observables"]["kT"]["n_samples"]
    assert theirs["mpi_ranks"] == 2 and not theirs["interrupted"] and theirs["error"] is None
    assert set(theirs["rdf"]) == set(ours["rdf"])
    deck = Path(result["directory"]) / "lammps"
    summary = tmp_path / "elsewhere.json"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["summarize-lammps", str(deck), "--summary", str(summary)]) == 0
    assert json.loads(summary.read_text())["observables"] == theirs["observables"]
    assert json.loads((deck / "summary.json").read_text())["observables"].keys() == (
        ours["observables"].keys()
    )
    rdf = np.loadtxt(deck / "rdf.csv", delimiter=",", skiprows=1)
    ours_dir = Path(result["directory"]) / "openmm-dpd"
    ours_rdf = np.loadtxt(ours_dir / ours["rdf"]["file"], delimiter=",", skiprows=1)
    assert rdf.shape == ours_rdf.shape  # the same curves on the same grid
    np.testing.assert_allclose(rdf[:, 0], ours_rdf[:, 0], atol=1e-6)
    assert math.isclose(rdf[-1, 1], 1.0, abs_tol=0.05)  # g -> 1 at r = 3
    if name == "suspension":
        trajectory = load_trajectory(deck)
        assert trajectory.n_atoms == theirs["n_beads"]
        np.testing.assert_allclose(trajectory.unitcell_lengths, 8.0, rtol=1e-6)
        data = read_data(deck / f"data.{result['name']}")
        assert len(trajectory.top.select("resname BDY")) == np.count_nonzero(data.molecules)
        assert trajectory.n_frames == result["steps"] // 100 + 1  # every 100, from the start


@needs_lammps
def test_a_sheared_fluid_exports_with_its_leaning_box_and_agrees_on_eta(tmp_path):
    """Shear: the data file's box is triclinic, the deck leans it by fix deform (remap v,
    fix nve: lambda = 1/2, as the deck says) and measures its own profile; η on the rate
    the fluid really has agrees with ours within Z combined standard errors.  kT is not
    compared: LAMMPS runs at lambda = 1/2 under shear, hotter by design (docs/lammps.md)."""
    from openmm_dpd.scene import ShearSpec
    from openmm_dpd.studies.lammps import compare_with_lammps

    scene = small_scene("standard_fluid", steps=2000, equilibration=300)
    scene = dataclasses.replace(
        scene,
        shear=ShearSpec(rate=0.5),
        integrator=dataclasses.replace(scene.integrator, dt=0.02),
        output=dataclasses.replace(scene.output, observables=["kT", "stress", "profile"]),
    )
    result = compare_with_lammps(scene, tmp_path, ranks=2)
    deck = tmp_path / "lammps"
    data = read_data(deck / f"data.{result['name']}")
    assert data.triclinic
    script = (deck / f"in.{result['name']}").read_text()
    assert "fix shear all deform 1 xy erate 0.5 remap v flip yes" in script
    assert "fix dpd all nve" in script and "compute peculiar all temp/deform" in script
    rows = {row["observable"]: row for row in result["rows"]}
    assert {"eta", "profile slope", "eta (measured rate)"} <= set(rows)
    row = rows["eta (measured rate)"]
    assert abs(row["difference"]) <= Z * row["combined_stderr"], row
    theirs = result["lammps"]["shear"]
    assert theirs["rate"] == 0.5 and theirs["profile"]["samples"] > 100
    assert (deck / "profile.csv").is_file()


def test_a_sheared_suspension_is_refused_by_name(tmp_path):
    from openmm_dpd.scene import load_scene

    scene = load_scene(EXAMPLES / "sheared_suspension.toml")
    with pytest.raises(ExportError, match=r"shear\.rate = 0\.1 with rigid bodies.*remap v"):
        export_lammps(scene, tmp_path / "deck")
