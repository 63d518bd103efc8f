"""Benchmarks, run side by side in one process: ``python -m openmm_dpd.bench step``.

``step`` times, on the standard fluid at each size, (a) this package's full DPD step,
(b) OpenMM's ``VerletIntegrator`` with the same conservative force only, and (c) OpenMM's
built-in ``DPDIntegrator`` with the same conservative force and γ, and prints ms/step,
particle-steps per second and the ratios a/b and c/a.  Every engine runs with OpenMM's
default (non-deterministic) CPU force summation; ``create_simulation``'s deterministic default
costs about 4 % more.
"""

from __future__ import annotations

import argparse
import json
import os
import platform as _platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import openmm

from .model import DPDModel, create_simulation, standard_fluid, suspension
from .rigid import sphere
from .units import kelvin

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


def _peer_context(model: DPDModel, integrator: openmm.Integrator, positions, velocities):
    system = openmm.System()
    for _ in range(model.n_particles):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*model.system.getDefaultPeriodicBoxVectors())
    system.addForce(openmm.XmlSerializer.clone(model.conservative))
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"))
    context.setPositions(positions)
    context.setVelocities(velocities)
    return context


def _bench_size(n_target: int, dt: float, min_seconds: float, seed: int) -> list[dict]:
    box = round((n_target / 3.0) ** (1.0 / 3.0), 6)
    model, positions, velocities = _equilibrated(box, seed)
    n = model.n_particles
    rows = []
    simulation = create_simulation(model, dt=dt, deterministic=False)
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(velocities)
    rows.append(("openmm-dpd", time_steps(simulation.integrator.step, n, min_seconds)))
    del simulation
    verlet = openmm.VerletIntegrator(dt)
    context = _peer_context(model, verlet, positions, velocities)
    rows.append(("openmm-verlet", time_steps(verlet.step, n, min_seconds)))
    del context
    dpd = openmm.DPDIntegrator(kelvin(model.params.kT), GAMMA, 1.0, dt)
    context = _peer_context(model, dpd, positions, velocities)
    # the built-in integrator is single-threaded and slow: a shorter window is enough
    rows.append(("openmm-dpdintegrator", time_steps(dpd.step, n, min_seconds / 4)))
    del context
    ms = dict(rows)
    out = []
    for engine, ms_per_step in rows:
        out.append(
            {
                "engine": engine,
                "n_particles": n,
                "ms_per_step": ms_per_step,
                "particle_steps_per_s": n / ms_per_step * 1e3,
                "ratio_to_openmm_dpd": ms_per_step / ms["openmm-dpd"],
            }
        )
    out[0]["ratio_a_over_b"] = ms["openmm-dpd"] / ms["openmm-verlet"]
    out[0]["ratio_c_over_a"] = ms["openmm-dpdintegrator"] / ms["openmm-dpd"]
    return out


def _bench_suspension(n_target: int, dt: float, min_seconds: float, seed: int) -> list[dict]:
    """Spheres of R = 2 at ~10 % volume fraction in the box of ``n_target`` fluid beads,
    against the same box of pure fluid, timed side by side."""
    box = round((n_target / 3.0) ** (1.0 / 3.0), 6)
    template = sphere(2.0, "W")
    n_bodies = max(1, round(0.10 * box**3 / (4.0 / 3.0 * np.pi * 2.0**3)))
    timings = []
    for engine, model in (
        ("openmm-dpd", standard_fluid(box=box, seed=seed)),
        ("openmm-dpd/suspension", suspension(template, n_bodies, box=box, seed=seed)),
    ):
        simulation = create_simulation(model, dt=dt, deterministic=False)
        simulation.step(50)
        timings.append(
            (engine, model.n_particles, time_steps(simulation.integrator.step, 0, min_seconds))
        )
        del simulation
    fluid_ms = timings[0][2]
    return [
        {
            "engine": engine,
            "n_particles": n,
            "ms_per_step": ms,
            "particle_steps_per_s": n / ms * 1e3,
            "bodies": 0 if k == 0 else n_bodies,
            "beads_per_body": 0 if k == 0 else len(template.positions),
            "ratio_to_fluid": ms / fluid_ms,
        }
        for k, (engine, n, ms) in enumerate(timings)
    ]


def _machine() -> str:
    return f"{_platform.processor() or _platform.machine()}, {os.cpu_count()} cores, " + (
        f"openmm {openmm.__version__}, python {_platform.python_version()}"
    )


def _print_table(rows: list[dict]) -> None:
    print(f"{'engine':<24}{'N':>8}{'ms/step':>12}{'Mparticle-steps/s':>20}{'x openmm-dpd':>14}")
    for row in rows:
        print(
            f"{row['engine']:<24}{row['n_particles']:>8}{row['ms_per_step']:>12.2f}"
            f"{row['particle_steps_per_s'] / 1e6:>20.3f}{row['ratio_to_openmm_dpd']:>14.2f}"
        )
    for row in rows:
        if "ratio_a_over_b" in row:
            print(
                f"N = {row['n_particles']}: a/b (openmm-dpd / openmm-verlet) = "
                f"{row['ratio_a_over_b']:.2f}, c/a (openmm-dpdintegrator / openmm-dpd) = "
                f"{row['ratio_c_over_a']:.1f}"
            )


def _step_command(args: argparse.Namespace) -> int:
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if not sizes or min(sizes) < 100:
        raise ValueError(f"--sizes {args.sizes!r}: give particle counts >= 100, e.g. 3000,24000")
    print(f"standard DPD fluid, dt = {args.dt}, CPU platform; {_machine()}")
    rows = []
    for n in sizes:
        rows.extend(_bench_size(n, args.dt, args.min_seconds, args.seed))
    _print_table(rows)
    if args.suspension:
        suspended = _bench_suspension(args.suspension, args.dt, args.min_seconds, args.seed)
        fluid, bodies = suspended
        print(
            f"suspension: {bodies['bodies']} spheres of {bodies['beads_per_body']} beads "
            f"(~10 % volume) in the N = {fluid['n_particles']} box: "
            f"{bodies['ms_per_step']:.2f} ms/step vs {fluid['ms_per_step']:.2f} for pure fluid, "
            f"ratio {bodies['ratio_to_fluid']:.2f}"
        )
        rows.extend(suspended)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"machine": _machine(), "dt": args.dt, "rows": rows}, handle, indent=2)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m openmm_dpd.bench")
    commands = parser.add_subparsers(dest="command", required=True)
    step = commands.add_parser("step", help="time one full DPD step against OpenMM's peers")
    step.add_argument("--sizes", default="3000,24000", help="particle counts (3000,24000)")
    step.add_argument("--dt", type=float, default=0.04, help="time step (0.04)")
    step.add_argument("--min-seconds", type=float, default=3.0, help="timing window per row")
    step.add_argument("--seed", type=int, default=1)
    step.add_argument(
        "--suspension",
        type=int,
        default=24000,
        metavar="N",
        help="also time a ~10%% suspension in the box of N fluid beads (0: skip; 24000)",
    )
    step.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    step.set_defaults(run=_step_command)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
