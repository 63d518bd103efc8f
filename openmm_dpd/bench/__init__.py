"""Benchmarks, run side by side in one process: ``python -m openmm_dpd.bench step`` and
``python -m openmm_dpd.bench effects``.

``step`` times, on the standard fluid at each size, (a) this package's full DPD step as
``create_simulation(standard_fluid(...))`` makes it by default (``openmm-dpd``: the native
kernel's one pass where it is built), and the split path that OpenMM's
``CustomNonbondedForce`` evaluates the conservative force on (``openmm-dpd/split``,
``fused=False``), and a polymer solution on the default path (``openmm-dpd/polymer``: 20 % of
the beads in chains of 10 with their bonded pairs excluded), (b) OpenMM's ``VerletIntegrator``
with the same conservative force only, and (c) OpenMM's built-in ``DPDIntegrator`` with the
same conservative force and γ, and (d) LAMMPS from the PyPI ``lammps`` package when it is
installed (``pair_style dpd`` with ``fix mvv/dpd``, and with ``fix nve``; 2 OpenMP threads),
and prints ms/step, particle-steps per second, the cost per particle-step (linearity) and the
ratios a/b, split/b, c/a and to LAMMPS; then a ~10 % suspension on both pair paths against
the pure fluid.  All engines of a size stay alive and are timed in turn, ``--repeats``
rounds, each keeping its best round, so that a slow spell of a shared machine cannot favour
one engine.  ``--platform`` (CPU default; OpenCL, CUDA through the native plugin, with
``--precision``) runs the package and OpenMM's peers on that platform (LAMMPS rows only on the
CPU); ``--routes`` adds, on Reference/CPU, the numba route (the fallback where no compiler was
found) beside the default native plugin (``openmm-dpd/numba``, ``openmm-dpd/split-numba``).
The default row runs as ``create_simulation`` makes it (deterministic; the one pass needs
no cut of threads for that); the split rows with OpenMM's default CPU threads
(``deterministic=False``), since ``create_simulation``'s deterministic default gives the split
path's ``CustomNonbondedForce`` one thread; ``--deterministic`` adds that split path
(``openmm-dpd/split-deterministic``) beside the rest, so the row's ratio to
``openmm-dpd/split`` is what determinism costs there.

``profile`` splits one step at N = 24000 into the pair kernel, OpenMM's conservative force
and the rest (the integrator script and the PythonForce round trip), its parts timed in turn,
``--repeats`` rounds, each keeping its best.

``memory`` measures the peak memory per bead of a run (the size limit's rule); one size per
process, ``--json FILE`` adding its row to FILE's.

``effects`` runs one scene after another through ``openmm-dpd run``'s own runner, adding one
effect at a time to the standard fluid (box 10, N = 3000, Δt = 0.02), ``--repeats`` rounds
each keeping its best, and prints what each costs per step: a scene pays only for the
effects it calls for.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform as _platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import openmm

from .. import _native
from ..errors import InputError
from ..integrator import DPDVerletIntegrator
from ..model import DPDModel, build_system, create_simulation, standard_fluid, suspension
from ..rigid import sphere
from ..units import kelvin

__all__ = ["main", "time_steps"]

GAMMA = 4.5


def time_steps(step: Callable[[int], None], n_particles: int, min_seconds: float) -> float:
    """ms per step of ``step(n)``: warm up, then double the step count until it takes
    ``min_seconds``."""
    step(2)
    steps = 2
    while True:
        start = time.perf_counter()
        step(steps)
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds or steps >= 100_000:
            return elapsed * 1e3 / steps
        steps *= 2 if elapsed > 0.1 * min_seconds else 8


def _equilibrated(box: float, seed: int) -> tuple[DPDModel, np.ndarray, np.ndarray]:
    model = standard_fluid(box=box, seed=seed)
    simulation = create_simulation(model, dt=0.04)
    simulation.step(100)
    state = simulation.context.getState(getPositions=True, getVelocities=True)
    return model, state.getPositions(asNumpy=True)._value, state.getVelocities(asNumpy=True)._value


def _polymer_solution(model: DPDModel, positions: np.ndarray, seed: int) -> DPDModel:
    """The fluid with 20 % of its beads in chains of 10 (harmonic k = 4, r0 = 0, the bonded
    pairs' conservative term excluded), each chain laid as a random walk of steps 0.5 from
    its first bead's place: the cost of bonds and exclusions on the default one pass."""
    n = model.n_particles
    chains = [list(range(k, k + 10)) for k in range(0, (n // 5) // 10 * 10, 10)]
    walked = positions.copy()
    rng = np.random.default_rng(seed)
    for chain in chains:
        for a, b in itertools.pairwise(chain):
            walked[b] = walked[a] + rng.normal(scale=0.5 / np.sqrt(3.0), size=3)
    walked %= model.box_lengths
    bonds = [(c[m], c[m + 1]) for c in chains for m in range(9)]
    return build_system(model.params, model.bead_types, model.box_lengths, seed,
                        positions=walked, bonds=bonds, exclude_bonded=True,
                        polymers=chains)  # fmt: skip


def _peer_context(model: DPDModel, integrator: openmm.Integrator, positions, velocities,
                  platform: str = "CPU", precision: str | None = None):  # fmt: skip
    system = openmm.System()
    for _ in range(model.n_particles):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*model.system.getDefaultPeriodicBoxVectors())
    system.addForce(openmm.XmlSerializer.clone(model.conservative))
    context = openmm.Context(
        system, integrator, openmm.Platform.getPlatformByName(platform),
        _native.platform_properties(platform, precision),
    )  # fmt: skip
    if isinstance(integrator, DPDVerletIntegrator):
        integrator.bind(context)
    context.setPositions(positions)
    context.setVelocities(velocities)
    return context


def _round_robin(
    steppers: dict[str, Callable[[int], None]],
    n: int,
    min_seconds: float,
    repeats: int,
    windows: dict[str, float] | None = None,
) -> dict[str, float]:
    """ms per step of each engine: every engine is timed once per round, ``repeats`` rounds,
    and its best round counts, so that a slow spell of a shared machine hits all alike."""
    windows = windows or {}
    best = dict.fromkeys(steppers, float("inf"))
    for _ in range(max(1, repeats)):
        for name, step in steppers.items():
            best[name] = min(best[name], time_steps(step, n, min_seconds * windows.get(name, 1)))
    return best


def _bench_size(
    n_target: int, dt: float, min_seconds: float, seed: int, repeats: int = 3,
    platform: str = "CPU", precision: str | None = None, routes: bool = False,
    deterministic: bool = False,
) -> list[dict]:  # fmt: skip
    box = round((n_target / 3.0) ** (1.0 / 3.0), 6)
    model, positions, velocities = _equilibrated(box, seed)
    n = model.n_particles
    on = dict(platform=platform, precision=precision)
    simulations = {}
    for engine, fused, route in (
        ("openmm-dpd", None, None),
        ("openmm-dpd/split", False, None),
        *((("openmm-dpd/numba", None, "numba"), ("openmm-dpd/split-numba", False, "numba"))
          if routes else ()),
        *((("openmm-dpd/split-deterministic", False, None),) if deterministic else ()),
    ):  # fmt: skip
        built = build_system(model.params, model.bead_types, model.box_lengths, seed,
                             positions=positions, fused=fused)  # fmt: skip
        # the default as create_simulation makes it (deterministic), and the split path's
        # own deterministic row (one OpenMM thread); the other split rows on every thread
        chosen = dict(on, deterministic=fused is None or engine.endswith("deterministic"))
        simulation = create_simulation(built, dt=dt, route=route, **chosen)
        simulation.context.setVelocities(velocities)
        simulations[engine] = simulation
    polymer = create_simulation(_polymer_solution(model, positions, seed), dt=dt, **on)
    polymer.step(20)  # the walks' first steps relax the chains
    simulations["openmm-dpd/polymer"] = polymer
    verlet = openmm.VerletIntegrator(dt)
    dpd = openmm.DPDIntegrator(kelvin(model.params.kT), GAMMA, 1.0, dt)
    contexts = [_peer_context(model, integrator, positions, velocities, platform, precision)
                for integrator in (verlet, dpd)]  # fmt: skip
    steppers = {engine: sim.integrator.step for engine, sim in simulations.items()}
    steppers.update({"openmm-verlet": verlet.step, "openmm-dpdintegrator": dpd.step})
    lammps = _lammps_instances(n_target, dt, seed) if platform == "CPU" else {}
    steppers.update({engine: lmp.step for engine, lmp in lammps.items()})
    # the built-in integrator is single-threaded and slow: a shorter window is enough
    ms = _round_robin(steppers, n, min_seconds, repeats, {"openmm-dpdintegrator": 0.25})
    for lmp in lammps.values():
        lmp.close()
    del contexts, simulations
    out = []
    for engine, ms_per_step in ms.items():
        out.append(
            {
                "engine": engine,
                "n_particles": n,
                "ms_per_step": ms_per_step,
                "particle_steps_per_s": n / ms_per_step * 1e3,
                "ratio_to_openmm_dpd": ms_per_step / ms["openmm-dpd"],
            }
        )
    for row in out:
        row["platform"] = platform
        if platform in _native.NATIVE_PLATFORMS:
            row["precision"] = precision or "mixed"
    out[0]["ratio_a_over_b"] = ms["openmm-dpd"] / ms["openmm-verlet"]
    out[1]["ratio_split_over_b"] = ms["openmm-dpd/split"] / ms["openmm-verlet"]
    out[0]["ratio_c_over_a"] = ms["openmm-dpdintegrator"] / ms["openmm-dpd"]
    if "lammps" in ms:
        for row in out[:2]:
            row["ratio_to_lammps"] = ms["lammps"] / row["ms_per_step"]
    polymer_row = next(row for row in out if row["engine"] == "openmm-dpd/polymer")
    polymer_row["ratio_per_bead_to_openmm_dpd"] = polymer_row["ratio_to_openmm_dpd"]
    return out


def _lammps(threads: int = 2):
    """A LAMMPS instance from the PyPI ``lammps`` package with the OPENMP package on
    ``threads`` threads, or None when it is not installed (the benchmark installs nothing)."""
    from .. import _kernels
    from ..export.lammps_run import open_lammps

    # LAMMPS loads its own OpenMP runtime, which reads GOMP_SPINCOUNT as it loads: it gets
    # the environment the user gave, not the package's bound (measured: 2-5 % slower with it)
    ours = os.environ.pop("GOMP_SPINCOUNT") if _kernels.spin_count_is_ours() else None
    try:
        return open_lammps(["-log", "none", "-screen", "none", "-sf", "omp", "-pk", "omp",
                            str(threads)])  # fmt: skip
    finally:
        if ours is not None:
            os.environ["GOMP_SPINCOUNT"] = ours


class _LammpsRun:
    """One LAMMPS instance: ``step(k)`` runs k steps, ``close()`` frees it."""

    def __init__(self, lmp) -> None:
        self._lmp = lmp

    def step(self, k: int) -> None:
        self._lmp.command(f"run {k}")

    def close(self) -> None:
        self._lmp.close()


def _lammps_instances(n_target: int, dt: float, seed: int) -> dict[str, _LammpsRun]:
    """LAMMPS on the same fluid: ``pair_style dpd`` with ``fix mvv/dpd`` (λ = 0.65, the
    same scheme) and with ``fix nve`` (skin 0.5), both on 2 OpenMP threads; none when the
    ``lammps`` package is missing."""
    box = round((n_target / 3.0) ** (1.0 / 3.0), 6)
    n = round(3.0 * box**3)
    runs = {}
    for engine, style, fix, skin in (
        ("lammps", "mdpd", "mvv/dpd 0.65", 0.3),
        ("lammps/nve", "atomic", "nve", 0.5),
    ):
        lmp = _lammps()
        if lmp is None:
            return {}
        for command in (
            "units lj", f"atom_style {style}", "comm_modify vel yes",
            f"region box block 0 {box} 0 {box} 0 {box}", "create_box 1 box",
            f"create_atoms 1 random {n} {seed + 12345} box", "mass 1 1.0",
            f"pair_style dpd 1.0 1.0 {seed + 34387}", f"pair_coeff 1 1 25.0 {GAMMA} 1.0",
            f"neighbor {skin} bin", "neigh_modify every 1 delay 0 check yes",
            f"timestep {dt}", f"fix 1 all {fix}", "thermo 0", "run 100",
        ):  # fmt: skip
            lmp.command(command)
        runs[engine] = _LammpsRun(lmp)
    return runs


def _bench_suspension(
    n_target: int, dt: float, min_seconds: float, seed: int, repeats: int = 3,
    platform: str = "CPU", precision: str | None = None,
) -> list[dict]:  # fmt: skip
    """Spheres of R = 2 at ~10 % volume fraction in the box of ``n_target`` fluid beads,
    on each pair path, against the same box of pure fluid, timed side by side."""
    box = round((n_target / 3.0) ** (1.0 / 3.0), 6)
    template = sphere(2.0, "W")
    n_bodies = max(1, round(0.10 * box**3 / (4.0 / 3.0 * np.pi * 2.0**3)))
    models = {
        "openmm-dpd": standard_fluid(box=box, seed=seed),
        "openmm-dpd/suspension": suspension(template, n_bodies, box=box, seed=seed),
        "openmm-dpd/split-suspension": suspension(
            template, n_bodies, box=box, seed=seed, fused=False
        ),
    }
    simulations = {
        engine: create_simulation(
            model, dt=dt, deterministic=False, platform=platform, precision=precision
        )
        for engine, model in models.items()
    }
    for simulation in simulations.values():
        simulation.step(50)
    steppers = {engine: sim.integrator.step for engine, sim in simulations.items()}
    ms = _round_robin(steppers, 0, min_seconds, repeats)
    del simulations
    return [
        {
            "engine": engine,
            "n_particles": models[engine].n_particles,
            "ms_per_step": ms[engine],
            "particle_steps_per_s": models[engine].n_particles / ms[engine] * 1e3,
            "bodies": 0 if engine == "openmm-dpd" else n_bodies,
            "beads_per_body": 0 if engine == "openmm-dpd" else len(template.positions),
            "ratio_to_fluid": ms[engine] / ms["openmm-dpd"],
        }
        for engine in models
    ]


def _machine() -> str:
    return f"{_cpu()}, {os.cpu_count()} cores, " + (
        f"openmm {openmm.__version__}, python {_platform.python_version()}"
    )


def _cpu() -> str:
    """The CPU's model name where Linux gives it (and whether it is a virtual machine's)."""
    arch = _platform.processor() or _platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            info = handle.read()
    except OSError:
        return arch
    names = [line.split(":", 1)[1].strip() for line in info.splitlines()
             if line.startswith("model name")]  # fmt: skip
    guest = ", virtual machine" if " hypervisor" in info else ""
    return f"{names[0]} ({arch}{guest})" if names else arch


def _print_table(rows: list[dict]) -> None:
    print(
        f"{'engine':<24}{'N':>8}{'ms/step':>12}{'Mparticle-steps/s':>20}"
        f"{'us/particle-step':>18}{'x openmm-dpd':>14}"
    )
    for row in rows:
        print(
            f"{row['engine']:<24}{row['n_particles']:>8}{row['ms_per_step']:>12.2f}"
            f"{row['particle_steps_per_s'] / 1e6:>20.3f}"
            f"{1e6 / row['particle_steps_per_s']:>18.3f}{row['ratio_to_openmm_dpd']:>14.2f}"
        )
    if not any(row["engine"] == "lammps" for row in rows) and rows[0]["platform"] == "CPU":
        print("lammps: not installed (pip install 'lammps[mpi]'), its rows are skipped")
    for row in rows:
        if "ratio_to_lammps" in row:
            print(
                f"N = {row['n_particles']}: {row['engine']} throughput / lammps (mvv/dpd) = "
                f"{row['ratio_to_lammps']:.2f}"
            )
    for row in rows:
        if "ratio_per_bead_to_openmm_dpd" in row:
            print(
                f"N = {row['n_particles']}: openmm-dpd/polymer (20 % in chains of 10, bonded "
                f"pairs excluded) costs {row['ratio_per_bead_to_openmm_dpd']:.2f}x the fluid "
                "per bead"
            )
    sizes = sorted({row["n_particles"] for row in rows})
    for engine in ("openmm-dpd", "openmm-dpd/split"):
        cost = {r["n_particles"]: 1 / r["particle_steps_per_s"] for r in rows
                if r["engine"] == engine}  # fmt: skip
        if len(sizes) >= 2 and all(n in cost for n in sizes[-2:]):
            small, large = sizes[-2:]
            print(
                f"{engine}: cost per particle-step at N = {large} is "
                f"{cost[large] / cost[small]:.2f}x that at N = {small} (linearity)"
            )
    for row in rows:
        if "ratio_a_over_b" in row:
            print(
                f"N = {row['n_particles']}: a/b (openmm-dpd / openmm-verlet) = "
                f"{row['ratio_a_over_b']:.2f}, c/a (openmm-dpdintegrator / openmm-dpd) = "
                f"{row['ratio_c_over_a']:.1f}"
            )
        if "ratio_split_over_b" in row:
            print(
                f"N = {row['n_particles']}: openmm-dpd/split / openmm-verlet = "
                f"{row['ratio_split_over_b']:.2f}"
            )


def _step_command(args: argparse.Namespace) -> int:
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if not sizes or min(sizes) < 100:
        raise InputError(f"--sizes {args.sizes!r}: give particle counts >= 100, e.g. 3000,24000")
    _native.route_for(args.platform)  # a platform the build lacks: say what to install
    if args.routes and args.platform not in _native.NUMBA_PLATFORMS:
        raise InputError(
            f"--routes compares the two routes on Reference or CPU, not {args.platform}"
        )
    if args.routes and _native.default_route() != "native":
        raise InputError(
            "--routes times the numba route beside the native plugin, which this install has "
            f"not built: {_native.availability(args.platform)}"
        )
    where = args.platform
    if args.platform in _native.NATIVE_PLATFORMS:
        where += f" ({args.precision or 'mixed'} precision, device: {_device(args.platform)})"
    print(f"standard DPD fluid, dt = {args.dt}, {where} platform; {_machine()}")
    rows = []
    for n in sizes:
        rows.extend(_bench_size(n, args.dt, args.min_seconds, args.seed, args.repeats,
                                args.platform, args.precision, args.routes,
                                args.deterministic))  # fmt: skip
    _print_table(rows)
    if args.suspension:
        suspended = _bench_suspension(
            args.suspension, args.dt, args.min_seconds, args.seed, args.repeats,
            args.platform, args.precision,
        )  # fmt: skip
        fluid = suspended[0]
        for bodies in suspended[1:]:
            print(
                f"{bodies['engine']}: {bodies['bodies']} spheres of {bodies['beads_per_body']} "
                f"beads (~10 % volume) in the N = {fluid['n_particles']} box: "
                f"{bodies['ms_per_step']:.2f} ms/step vs {fluid['ms_per_step']:.2f} for pure "
                f"fluid (the default, one pass), ratio {bodies['ratio_to_fluid']:.2f}"
            )
        rows.extend(suspended)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"machine": _machine(), "platform": where, "dt": args.dt, "rows": rows},
                      handle, indent=2)  # fmt: skip
    return 0


def _device(platform: str) -> str:
    """The device OpenMM picks for ``platform`` (e.g. PoCL's CPU device for OpenCL here)."""
    system = openmm.System()
    system.addParticle(1.0)
    context = openmm.Context(system, openmm.VerletIntegrator(0.01),
                             openmm.Platform.getPlatformByName(platform))  # fmt: skip
    name = {"OpenCL": "OpenCLDeviceName", "CUDA": "CudaDeviceName", "HIP": "DeviceName"}[platform]
    return context.getPlatform().getPropertyValue(context, name)


def _effect_scenes(box: float):
    """(label, scene) pairs: the standard fluid with one effect added at a time."""
    import dataclasses

    from ..scene import (
        BodySpec,
        ForceSpec,
        OutputSpec,
        PairSpec,
        PolymerSpec,
        ShearSpec,
        TypeSpec,
        WallsSpec,
        standard_fluid_scene,
    )

    base = standard_fluid_scene()
    base = dataclasses.replace(
        base,
        box=[box],
        integrator=dataclasses.replace(base.integrator, dt=0.02, equilibration=20),
        output=OutputSpec(observables=["kT"], interval=10, csv="", summary=""),
    )

    def output(**changes):
        return dataclasses.replace(base.output, **changes)

    split = dataclasses.replace(
        base, integrator=dataclasses.replace(base.integrator, fused_pairs=False)
    )
    n_chains = round(0.2 * 3.0 * box**3 / 10)
    polymers = dataclasses.replace(
        base,
        types={"W": TypeSpec(count=round(0.8 * 3.0 * box**3)), "P": TypeSpec()},
        pairs={"default": PairSpec(a=25.0, gamma=GAMMA)},
        polymers=[PolymerSpec(sequence=["P"] * 10, count=n_chains)],
    )
    bodies = dataclasses.replace(
        base,
        types={"W": TypeSpec(density=3.0), "C": TypeSpec()},
        pairs={"default": PairSpec(a=25.0, gamma=GAMMA)},
        bodies=[BodySpec(shape="sphere", type="C", radius=1.5, count=round(8 * (box / 10) ** 3))],
    )
    pushed = dataclasses.replace(base, forces=[ForceSpec(force=[0.02, 0.0, 0.0])])
    # the same fluid between two walls 1 thick: the box 2 taller, its 600 frozen beads added
    walled = dataclasses.replace(
        base,
        box=[box, box + 2.0, box],
        types={"W": TypeSpec(density=3.0), "Wl": TypeSpec()},
        pairs={"default": PairSpec(a=25.0, gamma=GAMMA)},
        walls=WallsSpec(type="Wl"),
    )
    couette = dataclasses.replace(walled, walls=WallsSpec(type="Wl", lower_speed=-1.0,
                                                          upper_speed=1.0))  # fmt: skip
    walls = [  # walls act in the native plugin only: a machine without it has no such rows
        ("+ walls at rest (+ their frozen beads)", walled),
        ("+ walls: a Couette cell (walls at -1 and +1)", couette),
    ] if _native.default_route() == "native" else []  # fmt: skip
    return [
        ("conservative only (gamma = 0)", dataclasses.replace(
            base, pairs={"W-W": PairSpec(a=25.0, gamma=0.0)})),
        ("+ thermostat (gamma = 4.5): the one pass", base),
        ("the split path (OpenMM evaluates C)", split),
        ("+ pressure every step", dataclasses.replace(
            base, output=output(observables=["kT", "pressure"], interval=1))),
        ("+ trajectory every 10 steps (.h5)", dataclasses.replace(
            base, output=output(trajectory="bench.h5", trajectory_interval=10))),
        ("+ shear (Lees-Edwards, rate 0.2)", dataclasses.replace(
            base, shear=ShearSpec(rate=0.2))),
        ("+ shear and its stress every 10 steps", dataclasses.replace(
            base, shear=ShearSpec(rate=0.2), output=output(observables=["kT", "stress"]))),
        ("+ a body force on every bead", pushed),
        *walls,
        ("+ bonds (20 % of beads in chains of 10)", polymers),
        ("+ rigid bodies (spheres R = 1.5, ~10 %)", bodies),
        ("+ bodies' stress every 10 steps", dataclasses.replace(
            bodies, output=output(observables=["kT", "stress"], interval=10))),
        ("+ bodies' stress every step", dataclasses.replace(
            bodies, output=output(observables=["kT", "stress"], interval=1))),
    ]  # fmt: skip


def _effects_command(args: argparse.Namespace) -> int:
    import tempfile

    from ..runner import run_scene

    print(f"each effect's cost per step, standard fluid box {args.box}; {_machine()}")
    scenes = _effect_scenes(args.box)
    rows = [{"effect": label, "n_particles": None, "ms_per_step_rounds": []}
            for label, _ in scenes]  # fmt: skip
    with tempfile.TemporaryDirectory() as directory:
        # every scene once per round, --repeats rounds, each keeping its best (as step does):
        # a slow spell of a shared machine then hits one round of every scene, not one scene
        for _ in range(max(1, args.repeats)):
            for row, (_, scene) in zip(rows, scenes, strict=True):
                result = run_scene(scene, steps=args.steps, output_dir=directory, progress=False)
                row["n_particles"] = result.summary["n_particles"]
                row["ms_per_step_rounds"].append(result.summary["ms_per_step"])
    for row in rows:
        row["ms_per_step"] = min(row["ms_per_step_rounds"])
    base = rows[1]["ms_per_step"]
    print(f"{'scene':<52}{'N':>7}{'ms/step':>10}{'x thermostatted fluid':>23}")
    for row in rows:
        row["ratio_to_thermostatted_fluid"] = row["ms_per_step"] / base
        print(
            f"{row['effect']:<52}{row['n_particles']:>7}{row['ms_per_step']:>10.2f}"
            f"{row['ratio_to_thermostatted_fluid']:>23.2f}"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"machine": _machine(), "box": args.box, "steps": args.steps,
                       "repeats": args.repeats, "rows": rows}, handle, indent=2)  # fmt: skip
    return 0


def _profile_command(args: argparse.Namespace) -> int:
    """Where one step's time goes: the pair kernel alone (split: D + R; fused: C + D + R) on
    the route the whole step runs (the native plugin where it was built, else numba),
    OpenMM's conservative force alone and its conservative-only step, and the whole step; the
    rest is the integrator script's per-DOF passes and OpenMM's other per-step work (for the
    split path: beyond the conservative-only step)."""
    from .. import _kernels
    from .._protocol import DT_PARAMETER, PAIR_FORCE_GROUP, STEP_PARAMETER

    box = round((args.n / 3.0) ** (1.0 / 3.0), 6)
    model, positions, velocities = _equilibrated(box, args.seed)
    n = model.n_particles
    tables = model.params.tables({"W"})
    sigma = np.sqrt(2.0 * tables["gamma"] * model.params.kT)
    types = np.zeros(n, np.int64)
    bodies = np.full(n, -1, np.int64)
    route = _native.default_route()

    def numba_kernel(fused: bool):
        def run(k: int) -> None:
            for _ in range(k):
                _kernels.pair_forces(positions, velocities, types, bodies, model.box_lengths,
                                     tables["gamma"], sigma, tables["a"], tables["r_cut"],
                                     1, 1, args.dt, False, fused)  # fmt: skip

        return run

    def native_kernel(fused: bool):
        # a new dpd_step each call, so each is a full evaluation; forces only, as the step
        # asks for them (the State holds them in C++: no array crosses into Python)
        built = build_system(model.params, model.bead_types, model.box_lengths, args.seed,
                             positions=positions, fused=fused)  # fmt: skip
        context = create_simulation(built, dt=args.dt, deterministic=False).context
        context.setVelocities(velocities)
        context.setParameter(DT_PARAMETER, args.dt)
        calls = [0]

        def run(k: int) -> None:
            for _ in range(k):
                calls[0] += 1
                context.setParameter(STEP_PARAMETER, calls[0])
                context.getState(getForces=True, groups={PAIR_FORCE_GROUP})

        return run

    kernel = native_kernel if route == "native" else numba_kernel

    verlet = openmm.VerletIntegrator(args.dt)
    context = _peer_context(model, verlet, positions, velocities)

    def conservative(k: int) -> None:
        for _ in range(k):
            context.getState(getForces=True)

    stepping = openmm.VerletIntegrator(args.dt)
    moving = _peer_context(model, stepping, positions, velocities)
    passes, passes_context, count = _script_passes(n, model.box_lengths, args.dt)
    plural = "es" if count != 1 else ""
    passes_label = f"the fused script's {count} per-DOF pass{plural} alone (no force)"
    check_label = "the state kept and checked: the split path's two evaluations (marks 5, 6)"
    check, check_context = _state_check(model, positions, velocities, args.dt)

    parts = {
        "pair kernel, split (D + R)": kernel(False),
        "pair kernel, fused (C + D + R)": kernel(True),
        "OpenMM conservative force alone": conservative,
        # as beads move, the CustomNonbondedForce also rebuilds its neighbour list
        "OpenMM conservative-only step (VerletIntegrator)": stepping.step,
        passes_label: passes.step,
    }
    if check is not None:
        parts[check_label] = check.step
    simulations = []
    for label, fused in (("whole step, split", False), ("whole step, fused", True)):
        built = build_system(model.params, model.bead_types, model.box_lengths, args.seed,
                             positions=positions, fused=fused)  # fmt: skip
        simulation = create_simulation(built, dt=args.dt, deterministic=False)
        simulation.context.setVelocities(velocities)
        simulations.append(simulation)
        parts[label] = simulation.integrator.step
    # every part once per round, --repeats rounds, each keeping its best (as step does)
    timings = _round_robin(parts, n, args.min_seconds, args.repeats)
    del moving, simulations, passes_context, check_context
    split_rest = (
        timings["whole step, split"]
        - timings["pair kernel, split (D + R)"]
        - timings["OpenMM conservative-only step (VerletIntegrator)"]
    )
    fused_rest = timings["whole step, fused"] - timings["pair kernel, fused (C + D + R)"]
    timings["rest of the split step (integrator script, OpenMM's per-step work)"] = split_rest
    timings["rest of the fused step (integrator script, OpenMM's per-step work)"] = fused_rest
    print(f"standard DPD fluid, N = {n}, dt = {args.dt}, CPU platform, {route} route; {_machine()}")
    for label, ms in timings.items():
        print(f"{label:<64}{ms:>9.2f} ms")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"machine": _machine(), "n_particles": n, "route": route,
                       "repeats": args.repeats, "ms": timings}, handle, indent=2)  # fmt: skip
    return 0


def _state_check(model, positions, velocities, dt: float):
    """A CustomIntegrator of the fused fluid's native pair force that only ends a step and
    checks the state at the next one, as DPDVerletIntegrator's script does (the native
    force's energy at the marks END and CHECK: the state kept, compared, no forces): what the
    check costs a step (the kernel's forms keep the state in their kick instead of the
    evaluation marked END).  None on the numba route, whose check runs in Python per call."""
    from .._protocol import (
        CHECK_MARK,
        CONSERVATIVE_GROUP,
        END_MARK,
        EVALUATION_PARAMETER,
        PAIR_FORCE_GROUP,
        PLAIN_MARK,
        STATE_GROUP,
        STEPS_DONE_PARAMETER,
    )

    if _native.default_route() != "native":
        return None, None
    built = build_system(model.params, model.bead_types, model.box_lengths, 1,
                         positions=positions, fused=True)  # fmt: skip
    integrator = openmm.CustomIntegrator(dt)
    integrator.addGlobalVariable("steps_done", 0.0)
    integrator.addGlobalVariable("changed", 0.0)
    integrator.setIntegrationForceGroups({PAIR_FORCE_GROUP, CONSERVATIVE_GROUP})
    for mark in (END_MARK, CHECK_MARK):
        integrator.addComputeGlobal(
            "steps_done", "steps_done + 1" if mark == END_MARK else "steps_done"
        )
        integrator.addComputeGlobal(STEPS_DONE_PARAMETER, "steps_done")
        integrator.addComputeGlobal(EVALUATION_PARAMETER, str(mark))
        integrator.addComputeGlobal("changed", f"energy{STATE_GROUP}")
    integrator.addComputeGlobal(EVALUATION_PARAMETER, str(PLAIN_MARK))
    context = openmm.Context(built.system, integrator, openmm.Platform.getPlatformByName("CPU"))
    context.setPositions(positions)
    context.setVelocities(velocities)
    return integrator, context


def _script_passes(n: int, box, dt: float) -> tuple[openmm.CustomIntegrator, openmm.Context, int]:
    """A CustomIntegrator of the per-DOF passes that the fused fluid's own script runs every
    step (those outside its if-blocks, read from a DPDVerletIntegrator of the fused fluid,
    with the pair force's f/m replaced by a per-DOF variable) on ``n`` free particles with no
    force, on the CPU platform: what those passes cost alone, and how many there are.  OpenMM
    runs a CustomIntegrator on the CPU platform with its Reference code, one thread, which
    draws a uniform and a Gaussian random number for every degree of freedom of every per-DOF
    step whether or not the expression uses them (ReferenceCustomDynamics)."""
    from .._protocol import PAIR_FORCE_GROUP

    fused = DPDVerletIntegrator(standard_fluid(box=4.0, fused=True).system, dt=dt)
    steps, depth = [], 0
    for k in range(fused.getNumComputations()):
        kind, variable, expression = fused.getComputationStep(k)
        if kind in (openmm.CustomIntegrator.IfBlockStart, openmm.CustomIntegrator.WhileBlockStart):
            depth += 1
        elif kind == openmm.CustomIntegrator.BlockEnd:
            depth -= 1
        elif kind == openmm.CustomIntegrator.ComputePerDof and depth == 0:
            steps.append((variable, expression.replace(f"f{PAIR_FORCE_GROUP}/m", "b")))
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag(box)))
    integrator = openmm.CustomIntegrator(dt)
    for name in ("a", "b"):  # b stands for f/m: no force to evaluate
        integrator.addPerDofVariable(name, 0.0)
    for variable, expression in steps:
        integrator.addComputePerDof(variable, expression)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"))
    context.setPositions(np.random.default_rng(1).random((n, 3)) * np.asarray(box))
    return integrator, context, len(steps)


def _memory_command(args: argparse.Namespace) -> int:
    """Peak resident memory per bead of a standard fluid run, the measurement behind the
    size limit of :mod:`openmm_dpd._memory` (one size per process: the peak of one run
    would hide another's)."""

    def peak() -> int:
        with open("/proc/self/status") as handle:
            return next(int(line.split()[1]) * 1024 for line in handle if "VmHWM" in line)

    from ..observables import ObservableReporter

    before = peak()
    model = standard_fluid(box=args.box)
    if args.fused:
        model = build_system(model.params, model.bead_types, model.box_lengths, 1,
                             positions=model.positions, fused=True)  # fmt: skip
    simulation = create_simulation(model, dt=0.04)
    simulation.reporters.append(ObservableReporter(model, reportInterval=1, pressure=True))
    simulation.step(5)
    grown = peak() - before
    n = model.n_particles
    path = "fused" if args.fused else "split"
    print(f"N = {n} ({path} path): peak {grown / 2**20:.0f} MiB over the imports, "
          f"{grown / n:.0f} bytes per bead; {_machine()}")  # fmt: skip
    if args.json:  # one size per process: each run adds (or replaces) its own row
        row = {"box": args.box, "n_particles": n, "path": path, "peak_bytes": grown,
               "bytes_per_bead": grown / n}  # fmt: skip
        try:
            with open(args.json) as handle:
                rows = json.load(handle)["rows"]
        except FileNotFoundError:
            rows = []
        rows = [r for r in rows if (r["n_particles"], r["path"]) != (n, path)] + [row]
        rows.sort(key=lambda r: (r["path"], r["n_particles"]))
        with open(args.json, "w") as handle:
            json.dump({"machine": _machine(), "rows": rows}, handle, indent=2)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m openmm_dpd.bench")
    commands = parser.add_subparsers(dest="command", required=True)
    step = commands.add_parser("step", help="time one full DPD step against OpenMM's peers")
    step.add_argument(
        "--sizes", default="3000,24000,192000", help="particle counts (3000,24000,192000)"
    )
    step.add_argument("--dt", type=float, default=0.04, help="time step (0.04)")
    step.add_argument("--min-seconds", type=float, default=1.5, help="timing window per row")
    step.add_argument("--seed", type=int, default=1)
    step.add_argument(
        "--repeats", type=int, default=3, help="rounds over all engines; each keeps its best (3)"
    )
    step.add_argument(
        "--suspension",
        type=int,
        default=24000,
        metavar="N",
        help="also time a ~10%% suspension in the box of N fluid beads (0: skip; 24000)",
    )
    step.add_argument(
        "--platform",
        default="CPU",
        choices=_native.NUMBA_PLATFORMS + _native.NATIVE_PLATFORMS,
        help="OpenMM platform of the package and OpenMM's peers (CPU)",
    )
    step.add_argument(
        "--precision", choices=_native.PRECISIONS, help="OpenCL/CUDA precision (mixed)"
    )
    step.add_argument(
        "--routes",
        action="store_true",
        help="also time the numba route on Reference/CPU beside the native plugin",
    )
    step.add_argument(
        "--deterministic",
        action="store_true",
        help="also time the deterministic split path (create_simulation's default)",
    )
    step.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    step.set_defaults(run=_step_command)
    profile = commands.add_parser("profile", help="where one DPD step's time goes")
    profile.add_argument("--n", type=int, default=24000, help="particle count (24000)")
    profile.add_argument("--dt", type=float, default=0.04, help="time step (0.04)")
    profile.add_argument("--min-seconds", type=float, default=2.0, help="timing window")
    profile.add_argument("--seed", type=int, default=1)
    profile.add_argument(
        "--repeats", type=int, default=3, help="rounds over all parts; each keeps its best (3)"
    )
    profile.add_argument("--json", metavar="FILE", help="write the timings as JSON")
    profile.set_defaults(run=_profile_command)
    effects = commands.add_parser("effects", help="what each effect of a scene costs per step")
    effects.add_argument("--box", type=float, default=10.0, help="box edge (10: N = 3000)")
    effects.add_argument("--steps", type=int, default=300, help="timed steps per scene (300)")
    effects.add_argument(
        "--repeats", type=int, default=3, help="rounds over all scenes; each keeps its best (3)"
    )
    effects.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    effects.set_defaults(run=_effects_command)
    memory = commands.add_parser("memory", help="peak memory per bead of a run")
    memory.add_argument("--box", type=float, default=40.0, help="box edge (40: N = 192000)")
    memory.add_argument("--fused", action="store_true", help="the fused pair path")
    memory.add_argument(
        "--json", metavar="FILE", help="add this size's row to FILE (made if missing)"
    )
    memory.set_defaults(run=_memory_command)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
