"""``python -m openmm_dpd.bench effects``.

``effects`` runs one scene after another through ``openmm-dpd run``'s own runner, adding one
effect at a time to the standard fluid (box 10, N = 3000, Δt = 0.02), ``--repeats`` rounds
each keeping its best, and prints what each costs per step: a scene pays only for the
effects it calls for.
"""

from __future__ import annotations

import argparse
import json

from .. import _native
from ._timing import GAMMA, machine


def scenes(box: float):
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


def run(args: argparse.Namespace) -> int:
    import tempfile

    from ..runner import run_scene

    print(f"each effect's cost per step, standard fluid box {args.box}; {machine()}")
    chosen = scenes(args.box)
    rows = [{"effect": label, "n_particles": None, "ms_per_step_rounds": []}
            for label, _ in chosen]  # fmt: skip
    with tempfile.TemporaryDirectory() as directory:
        # every scene once per round, --repeats rounds, each keeping its best (as step does):
        # a slow spell of a shared machine then hits one round of every scene, not one scene
        for _ in range(max(1, args.repeats)):
            for row, (_, scene) in zip(rows, chosen, strict=True):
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
            json.dump({"machine": machine(), "box": args.box, "steps": args.steps,
                       "repeats": args.repeats, "rows": rows}, handle, indent=2)  # fmt: skip
    return 0
