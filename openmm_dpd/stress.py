"""The stress tensor and its parts (reduced units; OpenMM's kJ/mol/nm³).

    σ_αβ = −(1/V) [ Σ_i m_i v_iα v_iβ + Σ_{i<j} r_ij,α F_ij,β (pairs: C + D + R)
                    + Σ_bonds r_ij,α F_ij,β ]

with r_ij the minimum-image pair vector and F_ij the force on i due to j.  Sign convention:
tension positive, so the pressure is p = −tr σ / 3.  The constraint part of suspensions
(reference §3–4) is not here yet: a pressure or stress of a System with constraints is refused
rather than silently missing it.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from .model import DPDModel
from .rigid import FRAME_TYPE

__all__ = [
    "bond_virial",
    "configurational_virial",
    "infer_constraint_forces",
    "kinetic_tensor",
    "stress_tensor",
]

VOIGT = ("xx", "yy", "zz", "xy", "xz", "yz")


def kinetic_tensor(masses: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """Σ m v ⊗ v (massless virtual sites contribute nothing)."""
    return np.einsum("i,ia,ib->ab", masses, velocities, velocities)


def bond_virial(model: DPDModel, positions: np.ndarray) -> np.ndarray:
    """Σ_bonds r_ij ⊗ F_ij for the model's harmonic or FENE bonds."""
    if not model.bonds:
        return np.zeros((3, 3))
    i, j = np.asarray(model.bonds).T
    d = positions[i] - positions[j]
    d -= model.box_lengths * np.round(d / model.box_lengths)
    r = np.linalg.norm(d, axis=1)
    spec = model.bond_spec
    if spec["kind"] == "harmonic":
        # F_ij = -k (r - r0) e, so r_ij ⊗ F_ij = -k (r - r0) r e ⊗ e = -k (r - r0)/r d ⊗ d
        scale = -spec["k"] * (r - spec["r0"]) / np.where(r > 0, r, 1.0)
    else:
        scale = -spec["k"] / (1.0 - (r / spec["r_max"]) ** 2)
    return np.einsum("p,pa,pb->ab", scale, d, d)


def _pair_virial_now(model: DPDModel, positions: np.ndarray) -> np.ndarray:
    """Conservative pair virial by a kernel pass (for Systems without a pair force)."""
    params = model.params
    beads = [t for t in model.bead_types if t != FRAME_TYPE]
    tables = params.tables(set(beads))
    zeros = np.zeros_like(tables["gamma"])
    n = len(beads)
    _, virial = _kernels.pair_forces(
        positions,
        np.zeros((n, 3)),
        params.type_index(beads),
        np.full(n, -1, np.int64),
        model.box_lengths,
        zeros,
        zeros,
        tables["a"],
        tables["r_cut"],
        0,
        0,
        1.0,
        True,
    )
    return virial[0]


def configurational_virial(model: DPDModel, positions: np.ndarray, step: int | None) -> np.ndarray:
    """Pair (C + D + R) plus bond virial of the current state.

    With a pair force, the pair part is the one its kernel stored during the step's own force
    evaluation (``step`` must be that step); without one, a conservative-only kernel pass.
    """
    if model.system.getNumConstraints():
        raise ValueError(
            "the stress of a System with constraints (rigid bodies) needs the constraint part, "
            "which is not implemented yet; leave out stress and pressure for such scenes"
        )
    pair = model.pair
    if pair is None:
        pairs = _pair_virial_now(model, positions)
    else:
        if pair.last_virial is None or pair.last_step != step:
            raise RuntimeError(
                f"the pair virial belongs to step {pair.last_step}, the state to step {step}; "
                "set pair.compute_virial = True before the step and read right after it"
            )
        pairs = pair.last_virial.sum(axis=0)
    return pairs + bond_virial(model, positions)


def stress_tensor(
    masses: np.ndarray, velocities: np.ndarray, virial: np.ndarray, volume: float
) -> np.ndarray:
    """σ = −(Σ m v ⊗ v + W)/V, tension positive."""
    return -(kinetic_tensor(masses, velocities) + virial) / volume


def infer_constraint_forces(
    masses: np.ndarray,
    x0: np.ndarray,
    v0: np.ndarray,
    x1: np.ndarray,
    v1: np.ndarray,
    a0: np.ndarray,
    a1: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Constraint forces of one step inferred from its trajectory (reference §3, MM).

    The velocity-Verlet relations give the total force at each end of the step; less the
    non-constraint force m a they leave the constraint force:

        position half:  F^c(0)  = 2 m [x(Δt) − x(0) − v(0) Δt] / Δt² − m a(0)
        velocity half:  F^c(Δt) = 2 m [v(Δt) − (x(Δt) − x(0))/Δt] / Δt − m a(Δt)

    (x(Δt) − x(0))/Δt is the half-step velocity.  Positions must be unwrapped (as the
    integrator keeps them).  Applied to a RATTLE step these return its own corrections.
    """
    m = np.asarray(masses, float)[:, None]
    position_half = 2.0 * m * (x1 - x0 - v0 * dt) / dt**2 - m * a0
    velocity_half = 2.0 * m * (v1 - (x1 - x0) / dt) / dt - m * a1
    return position_half, velocity_half
