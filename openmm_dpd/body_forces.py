"""Body forces: a constant force per bead of chosen types (gravity, a pressure gradient), the
periodic (reverse) Poiseuille field of Backer et al. (J. Chem. Phys. 122, 154503, 2005), and
what that field's flow profile says of the viscosity.

This module owns the force descriptions (:class:`ConstantForce`, :class:`PeriodicPoiseuille`),
their checks against the fluid they act on (:func:`check_body_forces`), the one OpenMM force
that applies them all (:func:`body_force`, a ``CustomExternalForce`` in force group
:data:`BODY_FORCE_GROUP`, which the DPD integrator integrates like any group other than the
pair force's 31) and the viscosity from a periodic Poiseuille profile
(:func:`periodic_poiseuille_fit`).  A scene compiles the force only when it asks for one.

* A force on a rigid body's bead acts on a massless virtual site; OpenMM hands it to the
  body's frame particles with the site's own weights, so the body feels exactly the total
  force and the torque of its beads' forces (``tests/test_body_forces.py`` checks both).
* A body force is an external field: it adds no virial to the stress (LAMMPS's ``fix
  addforce`` adds none by default either), and its energy is not meaningful in a periodic
  box (it is −f·x of unwrapped positions); only its forces are used.
* The periodic Poiseuille field pushes +g x̂ on the beads whose y (folded into the box) lies
  in [0, L_y/2) and −g x̂ on those in [L_y/2, L_y), with L_y fixed when it is built: it has
  no Lees–Edwards form and is refused with shear.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import openmm
from openmm import unit

from .errors import InputError, UnknownNameError
from .params import DPDParameters
from .rigid import FRAME_TYPE
from .statistics import estimate
from .units import to_reduced, to_reduced_array

__all__ = [
    "BODY_FORCE_GROUP",
    "ConstantForce",
    "PeriodicPoiseuille",
    "body_force",
    "check_body_forces",
    "periodic_poiseuille_fit",
]

BODY_FORCE_GROUP = 30  # any group but the pair force's 31; its own, so it can be read alone


def _bead_types(names: str | Sequence[str]) -> tuple[str, ...]:
    return (names,) if isinstance(names, str) else tuple(str(n) for n in names)


@dataclass(frozen=True)
class ConstantForce:
    """A constant force per bead ``force`` = (f_x, f_y, f_z) [force] on every bead of
    ``bead_types`` (empty: every bead type), e.g. gravity m g or a pressure gradient −∇p/n."""

    force: Sequence[float] | unit.Quantity
    bead_types: str | Sequence[str] = ()

    def __post_init__(self) -> None:
        force = np.atleast_1d(to_reduced_array(self.force, "force", "force"))
        if force.shape != (3,):
            raise InputError(f"force = {self.force!r}: give three components [f_x, f_y, f_z]")
        if not np.all(np.isfinite(force)):
            raise InputError(f"force = {force.tolist()}: every component must be finite")
        object.__setattr__(self, "force", tuple(float(f) for f in force))
        object.__setattr__(self, "bead_types", _bead_types(self.bead_types))

    @property
    def magnitude(self) -> float:
        return float(np.linalg.norm(self.force))


@dataclass(frozen=True)
class PeriodicPoiseuille:
    """The periodic Poiseuille field: +g x̂ per bead of ``bead_types`` (empty: every bead
    type) whose y lies in the lower half of the box, −g x̂ in the upper half.  Each half
    then carries a Poiseuille flow u_x(y') = ±(n g / 2η) y'(L_y/2 − y'), n the number density
    of the beads pushed (:func:`periodic_poiseuille_fit`)."""

    g: float | unit.Quantity
    bead_types: str | Sequence[str] = ()

    def __post_init__(self) -> None:
        g = to_reduced(self.g, "force", "g")
        if not math.isfinite(g) or g == 0:
            raise InputError(f"g = {g}: the field's force per bead must be finite and not 0")
        object.__setattr__(self, "g", g)
        object.__setattr__(self, "bead_types", _bead_types(self.bead_types))

    @property
    def magnitude(self) -> float:
        return abs(self.g)


BodyForce = ConstantForce | PeriodicPoiseuille


def force_limit(params: DPDParameters, used: Sequence[str]) -> float:
    """The largest force per bead accepted: max(a_max, kT / r_c,min).

    a_max is the largest conservative force one neighbour exerts (a (1 − r/r_c) at full
    overlap): a bead pushed harder than that goes through its neighbours, so the fluid no
    longer holds together against the field, and any flow it drives is far past linear
    response (which needs f r_c ≪ kT; Backer et al. drive the standard fluid with 0.02–0.05).
    kT / r_c serves a fluid with no repulsion: a force that does more than kT of work across
    one cutoff."""
    used = set(used) - {FRAME_TYPE}
    tables = params.tables(used)
    index = [k for k, name in enumerate(params.type_names) if name in used]
    block = np.ix_(index, index)
    return max(
        float(np.max(tables["a"][block])), float(params.kT) / float(np.min(tables["r_cut"][block]))
    )


def check_body_forces(
    forces: Sequence[BodyForce],
    params: DPDParameters,
    used: Sequence[str],
    shear_rate: float = 0.0,
) -> None:
    """Refuse a body force that names a type the fluid does not have, one larger than
    :func:`force_limit`, and the periodic Poiseuille field with Lees–Edwards shear."""
    declared = list(params.type_names)
    limit = force_limit(params, used)
    for force in forces:
        if not isinstance(force, (ConstantForce, PeriodicPoiseuille)):
            raise InputError(f"body force {force!r}: give a ConstantForce or a PeriodicPoiseuille")
        for name in force.bead_types:
            if name not in declared:
                raise UnknownNameError(
                    f"body force on bead type {name!r}, which does not exist (types: "
                    f"{', '.join(declared)}); name a declared type"
                )
        if force.magnitude > limit:
            raise InputError(
                f"body force of {force.magnitude:g} per bead exceeds the limit "
                f"{limit:g} = max(a_max, kT/r_c) of this fluid: past the largest "
                "conservative force a neighbour exerts a bead goes through its neighbours "
                "and the flow is far from linear; use a force well below it (the periodic "
                "Poiseuille viscosity wants g r_c/kT of 0.02-0.05)"
            )
        if isinstance(force, PeriodicPoiseuille) and shear_rate:
            raise InputError(
                "the periodic Poiseuille field with Lees–Edwards shear: its two halves in y "
                "are fixed to the box, which shear slides past itself; measure the viscosity "
                "with one or the other, not both"
            )


def body_force(
    forces: Sequence[BodyForce],
    bead_types: Sequence[str],
    box_lengths: Sequence[float],
) -> openmm.CustomExternalForce | None:
    """One ``CustomExternalForce`` (group :data:`BODY_FORCE_GROUP`) with every force of
    ``forces`` on the particles of ``bead_types`` (the System's order; frames excluded),
    per-particle parameters summed where several act on one bead; None when it would act on
    nothing.  L_y of the periodic Poiseuille field is ``box_lengths[1]``."""
    n = len(bead_types)
    constant = np.zeros((n, 3))
    poiseuille = np.zeros(n)
    types = np.asarray(bead_types)
    beads = types != FRAME_TYPE
    for force in forces:
        chosen = beads & (np.isin(types, force.bead_types) if force.bead_types else True)
        if isinstance(force, ConstantForce):
            constant[chosen] += force.force
        else:
            poiseuille[chosen] += force.g
    acting = np.flatnonzero(np.any(constant != 0, axis=1) | (poiseuille != 0))
    if not len(acting):
        return None
    terms, names = [], []
    if np.any(constant):
        terms.append("-(fx*x + fy*y + fz*z)")
        names += ["fx", "fy", "fz"]
    if np.any(poiseuille):
        ly = float(np.broadcast_to(np.asarray(box_lengths, float), (3,))[1])
        # +g below L_y/2, -g above; step and floor differentiate to 0, so the force is g x̂
        terms.append(f"-g*x*(1 - 2*step(y - {ly!r}*floor(y/{ly!r}) - {ly / 2!r}))")
        names.append("g")
    force = openmm.CustomExternalForce(" ".join(terms))
    for name in names:
        force.addPerParticleParameter(name)
    columns = {"fx": constant[:, 0], "fy": constant[:, 1], "fz": constant[:, 2], "g": poiseuille}
    for i in acting:
        force.addParticle(int(i), [float(columns[name][i]) for name in names])
    force.setForceGroup(BODY_FORCE_GROUP)
    force.setName("body forces")
    return force


def _half_curvature(y: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The row that takes a half's bin velocities to the curvature c2 of its least-squares
    quadratic c0 + c1 y' + c2 y'^2 (y' from the half's start), 0 on the bins left out."""
    design = np.column_stack([np.ones(keep.sum()), y[keep], y[keep] ** 2])
    row = np.zeros(len(y))
    row[keep] = np.linalg.pinv(design)[2]
    return row


def periodic_poiseuille_fit(
    y: np.ndarray,
    velocities: np.ndarray,
    length_y: float,
    density: float,
    g: float,
    exclude: float = 0.0,
    blocks: int = 8,
) -> dict:
    """η from the flow profile of a periodic Poiseuille run.

    ``y`` are the slab centres, ``velocities`` (samples, slabs) the mean u_x of each slab in
    each sample; ``density`` is the number density n of the beads that feel the field ±g.
    Each half of width d = L_y/2 is fitted by least squares with a quadratic
    c0 + c1 y' + c2 y'² (y' from the half's start; c0 and c1 take up an offset, a drift of
    the centre of mass and a slip); Stokes flow gives c2 = −n g/(2η) in the lower half and
    +n g/(2η) in the upper one, so with κ = (c2,upper − c2,lower)/2, η = n g/(2κ).  The bins
    whose centre lies within ``exclude`` of a kink (y' = 0 or d) are left out of the fit.

    The fit is linear in the bins' velocities, so each sample has its own κ: their mean and
    standard error come from :func:`openmm_dpd.estimate` (pymbar's statistical inefficiency
    of that series), and η's error from κ's (σ_η/η = σ_κ/κ, first order).  As a check of
    that error, ``eta_stderr_blocks`` is the spread of η over ``blocks`` consecutive blocks
    of the samples (σ/sqrt(blocks)), which needs no correlation model.
    """
    y = np.asarray(y, dtype=float)
    velocities = np.atleast_2d(np.asarray(velocities, dtype=float))
    d = 0.5 * float(length_y)
    lower = y < d
    local = np.where(lower, y, y - d)
    inside = (local > exclude) & (local < d - exclude)
    if min(np.sum(inside & lower), np.sum(inside & ~lower)) < 3:
        raise InputError(
            f"the periodic Poiseuille fit needs at least 3 profile bins in each half of the "
            f"box away from the kinks (exclude = {exclude:g}); use more output.profile_bins"
        )
    row = 0.5 * (_half_curvature(local, inside & ~lower) - _half_curvature(local, inside & lower))
    series = velocities @ row
    kappa = estimate(series)
    eta = density * g / (2.0 * kappa.mean)
    length = len(series) // blocks
    block_etas = density * g / (2.0 * series[: blocks * length].reshape(blocks, -1).mean(axis=1))
    mean = velocities.mean(axis=0)

    def half_fit(half: np.ndarray) -> np.ndarray:
        keep = inside & half
        design = np.column_stack([np.ones(keep.sum()), local[keep], local[keep] ** 2])
        coefficients = np.linalg.lstsq(design, mean[keep], rcond=None)[0]
        return coefficients[0] + coefficients[1] * local + coefficients[2] * local**2

    fitted = np.where(lower, half_fit(lower), half_fit(~lower))
    return {
        "eta": float(eta),
        "eta_stderr": float(abs(eta) * kappa.stderr / abs(kappa.mean)),
        "eta_stderr_blocks": float(block_etas.std(ddof=1) / math.sqrt(blocks)) if length else None,
        "curvature": kappa.mean,
        "curvature_stderr": kappa.stderr,
        "inefficiency": kappa.inefficiency,
        "samples": kappa.n_samples,
        "g": float(g),
        "density": float(density),
        "exclude": float(exclude),
        "bins_fitted": int(inside.sum()),
        "peak_velocity": float(density * g * d**2 / (8.0 * eta)),
        "kink_shear_rate": float(density * g * d / (2.0 * eta)),
        "fit": fitted.tolist(),
        "method": "periodic Poiseuille (Backer et al. 2005): a quadratic per half by least "
        "squares, eta = n g / (2 kappa); stderr from the per-sample kappa (pymbar)",
    }
