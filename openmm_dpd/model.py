"""Assembling an OpenMM System of DPD beads: particles, box, topology and the DPD forces.

Only the effects present are compiled: the dissipative/random pair force is left out when
every used pair has γ = 0 (then the integrator needs no predictor either).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import openmm
from openmm import app

from .forces import SUPPORTED_PLATFORMS, PairForce, conservative_force
from .integrator import DPDVerletIntegrator
from .params import DPDParameters
from .units import kelvin, to_reduced

__all__ = ["DPDModel", "build_system", "create_simulation", "particle_masses", "standard_fluid"]


@dataclass
class DPDModel:
    """A built DPD System with what belongs to it."""

    system: openmm.System
    topology: app.Topology
    params: DPDParameters
    bead_types: list[str]
    box_lengths: np.ndarray
    conservative: openmm.CustomNonbondedForce
    pair: PairForce | None
    positions: np.ndarray | None = None
    seed: int = 0

    @property
    def n_particles(self) -> int:
        return len(self.bead_types)

    @property
    def volume(self) -> float:
        return float(np.prod(self.box_lengths))


def particle_masses(system: openmm.System) -> np.ndarray:
    """Masses of all particles [mass]; virtual sites have 0."""
    return np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])


def _box(box_lengths, r_cut_max: float) -> np.ndarray:
    given = [to_reduced(x, "length") for x in np.atleast_1d(box_lengths)]
    if len(given) not in (1, 3):
        raise ValueError(f"box_lengths must be one number (cubic) or three, got {len(given)}")
    lengths = np.broadcast_to(np.asarray(given, float), (3,)).copy()
    if not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
        raise ValueError(f"box lengths {lengths.tolist()} must be finite and > 0")
    if np.any(lengths < 2 * r_cut_max):
        raise ValueError(
            f"box {lengths.tolist()} is smaller than 2 r_cut = {2 * r_cut_max} in some "
            "dimension: a bead would meet its own periodic image; enlarge the box"
        )
    return lengths


def _topology(bead_types: Sequence[str], box_lengths: np.ndarray) -> app.Topology:
    topology = app.Topology()
    chain = topology.addChain("beads")
    for name in bead_types:
        residue = topology.addResidue(name, chain)
        topology.addAtom(name, None, residue)
    topology.setPeriodicBoxVectors(np.diag(box_lengths) * openmm.unit.nanometer)
    return topology


def build_system(
    params: DPDParameters,
    bead_types: Sequence[str],
    box_lengths: float | Sequence[float],
    seed: int,
    exclusions: Iterable[tuple[int, int]] = (),
) -> DPDModel:
    """A periodic System of DPD beads with the conservative and (if γ > 0) pair forces.

    ``exclusions`` lists bead pairs without conservative repulsion.
    """
    bead_types = list(bead_types)
    if not bead_types:
        raise ValueError("a DPD system needs at least one bead")
    used = set(bead_types)
    params.type_index(bead_types)  # unknown type names raise here, naming the type
    box = _box(box_lengths, params.max_cutoff(used))
    system = openmm.System()
    for name in bead_types:
        system.addParticle(params.mass(name))
    system.setDefaultPeriodicBoxVectors(*(np.diag(box) * openmm.unit.nanometer))
    conservative = conservative_force(params, bead_types, exclusions)
    system.addForce(conservative)
    pair = None
    if np.any(params.tables(used)["gamma"] > 0):
        pair = PairForce(params, bead_types, seed)
        system.addForce(pair.force)
    return DPDModel(
        system=system,
        topology=_topology(bead_types, box),
        params=params,
        bead_types=bead_types,
        box_lengths=box,
        conservative=conservative,
        pair=pair,
        seed=seed,
    )


def standard_fluid(
    box: float = 10.0,
    density: float = 3.0,
    a: float = 25.0,
    gamma: float = 4.5,
    kT: float = 1.0,
    seed: int = 1,
) -> DPDModel:
    """Groot & Warren's standard fluid (ρ = 3, a = 25, γ = 4.5) of one bead type ``W``.

    Beads start at uniformly random positions (the soft repulsion allows overlaps).
    """
    density = float(density)
    if not density > 0:
        raise ValueError(f"density = {density} must be > 0 (the standard fluid has 3)")
    params = DPDParameters(kT=kT)
    params.add_type("W", mass=1.0)
    params["W", "W"] = dict(a=a, gamma=gamma, r_cut=1.0)
    lengths = _box(box, 1.0)
    n = round(density * float(np.prod(lengths)))
    model = build_system(params, ["W"] * n, lengths, seed)
    rng = np.random.default_rng(seed)
    model.positions = rng.random((n, 3)) * lengths
    return model


def create_simulation(
    model: DPDModel,
    dt: float = 0.04,
    lambda_: float = 0.65,
    platform: str = "CPU",
    threads: int | None = None,
    velocity_seed: int | None = None,
) -> app.Simulation:
    """An ``openmm.app.Simulation`` of ``model`` with :class:`DPDVerletIntegrator`.

    Positions come from ``model.positions``; velocities are drawn at k_BT (centre-of-mass
    motion removed) with ``velocity_seed`` (default: the model's seed).
    """
    if platform not in SUPPORTED_PLATFORMS:
        raise ValueError(
            f"platform {platform!r} is not supported; use one of {SUPPORTED_PLATFORMS} "
            "(the pair force reads the Context mid-step, which GPU platforms do not allow)"
        )
    integrator = DPDVerletIntegrator(model.system, dt=dt, lambda_=lambda_)
    properties = {"Threads": str(threads)} if (threads and platform == "CPU") else {}
    simulation = app.Simulation(
        model.topology,
        model.system,
        integrator,
        openmm.Platform.getPlatformByName(platform),
        properties,
    )
    integrator.bind(simulation.context)
    if model.positions is not None:
        simulation.context.setPositions(model.positions)
    seed = model.seed if velocity_seed is None else velocity_seed
    context = simulation.context
    # OpenMM's velocity seed is a C int; 0 would mean "pick one at random"
    context.setVelocitiesToTemperature(kelvin(model.params.kT), int(seed) % (2**31 - 2) + 1)
    masses = particle_masses(model.system)
    velocities = context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    momentum = masses @ velocities
    context.setVelocities(velocities - momentum / masses.sum())
    return simulation
