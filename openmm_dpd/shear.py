"""Lees–Edwards shear as a deforming box: simple shear flow u_x = γ̇ (y − L_y/2), flow along x,
gradient along y.

The periodic image one box up in y slides with +γ̇ L_y along x and is displaced by the offset
δ(t) = γ̇ L_y t.  Equivalently the box vector b = (tilt, L_y, 0) leans by tilt = δ reduced into
[−L_x/2, L_x/2]: when it passes L_x/2 it is flipped by −L_x, the same lattice, so nothing moves
at a flip.  This module owns what shear adds outside the pair kernel: the box vectors of each
step, the rate limits, the wrap of particles that left the box (rigid bodies whole, decided by
their centre) with v_x remapped by ∓γ̇ L_y, and the flow profile and peculiar velocities
c = v − u(y) x̂ that the temperature and the kinetic stress use.  The kernel reads the tilt
and the shear velocity γ̇ L_y as plain numbers; the DPD thermostat acts on pair velocities, so
it needs no profile (no SLLOD), only the image velocity offset.

Peculiar momentum Σ m c is conserved: between wraps d/dt Σ m γ̇ y = γ̇ P_y = 0, and a wrap
changes v_x and u(y) by the same γ̇ L_y.  A run starts with the profile imposed (u(y) added to
thermal velocities, rigid bodies translating with u at their centre and turning with the flow's
angular velocity −γ̇/2 ẑ), so Σ m c starts, and stays, at zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .errors import InputError

__all__ = [
    "MAX_STRAIN_PER_STEP",
    "OFFSET_VARIABLE",
    "SHEAR_RATE_PARAMETER",
    "START_TILT",
    "WRAP_INTERVAL",
    "LeesEdwards",
    "box_vectors",
    "check_shear",
    "flow_velocity",
    "peculiar",
    "peculiar_velocities",
    "tilt_of",
]

# the pair force's context parameter holding γ̇ (so a Context can change the rate)
SHEAR_RATE_PARAMETER = "dpd_shear_rate"
# the integrator's global holding the offset δ = Σ γ̇ L_y Δt (checkpoints carry it)
OFFSET_VARIABLE = "shear_offset"
# particles are wrapped back into the box every this many steps (a fixed schedule, so that a
# resumed run wraps where the uninterrupted one did); forces do not depend on it
WRAP_INTERVAL = 10
# a sheared System's default box leans by this fraction of L_x: OpenCL and CUDA fix a Context's
# box as rectangular or triclinic when it is made (a leaning box must be triclinic from the
# start), and the integrator's first box update, before the first step, replaces it
START_TILT = 1e-12
# the flow must be resolved by the time step: neighbours one cutoff apart slide by at most this
# fraction of r_c per step
MAX_STRAIN_PER_STEP = 0.05


def tilt_of(offset: float, length_x: float) -> float:
    """The box tilt b_x of the offset δ: δ flipped by whole L_x into [−L_x/2, L_x/2]."""
    return offset - length_x * round(offset / length_x)


def box_vectors(lengths: Sequence[float], tilt: float) -> np.ndarray:
    """Rows a, b, c of the sheared box (OpenMM's reduced form)."""
    lx, ly, lz = (float(x) for x in lengths)
    return np.array([[lx, 0.0, 0.0], [tilt, ly, 0.0], [0.0, 0.0, lz]])


def flow_velocity(y: np.ndarray, rate: float, length_y: float) -> np.ndarray:
    """u_x(y) = γ̇ (y − L_y/2); y unwrapped or not (an image n boxes up moves n γ̇ L_y faster)."""
    return rate * (np.asarray(y) - 0.5 * length_y)


def peculiar(positions: np.ndarray, velocities: np.ndarray, rate: float, length_y: float):
    """Velocities less the flow, c = v − u(y) x̂ (a copy)."""
    out = np.array(velocities, dtype=float)
    out[:, 0] -= flow_velocity(positions[:, 1], rate, length_y)
    return out


def peculiar_velocities(context, state) -> np.ndarray:
    """The peculiar velocities of a State of a sheared Context, at the Context's current
    rate (its parameter ``dpd_shear_rate``) and the State's box."""
    box_y = float(state.getPeriodicBoxVectors(asNumpy=True)._value[1, 1])
    rate = context.getParameter(SHEAR_RATE_PARAMETER)
    positions = state.getPositions(asNumpy=True)._value
    return peculiar(positions, state.getVelocities(asNumpy=True)._value, rate, box_y)


def check_shear(
    rate: float, lengths: Sequence[float], r_cut: float, kT: float, heaviest: float
) -> float:
    """γ̇ as a float, or a ValueError naming what the box or the rate cannot take.

    The box: L_y ≥ 3 r_c (the pair search crosses the sliding face one cell layer at a time)
    and, at the largest tilt L_x/2, the lattice planes across x stay 2 r_c apart (no bead may
    meet its own image).  The rate: the flow's velocity across one cutoff, γ̇ r_c, may not
    exceed the thermal speed sqrt(kT/m) of the heaviest bead: beyond it viscous heating
    outruns the thermostat and the fluid's response is far from the linear one that a
    viscosity measures (the standard fluid: γ̇ ≤ 1).
    """
    rate = float(rate)
    if not math.isfinite(rate):
        raise InputError(f"shear rate = {rate}: must be a finite number (γ̇, 1/time)")
    lx, ly, _ = (float(x) for x in lengths)
    if ly < 3 * r_cut:
        raise InputError(
            f"a box with L_y = {ly:g} cannot shear (gradient along y): it needs L_y >= "
            f"3 r_c = {3 * r_cut:g}; enlarge the box along y"
        )
    width = lx * ly / math.hypot(ly, 0.5 * lx)
    if width < 2 * r_cut:
        raise InputError(
            f"a box with L_x = {lx:g}, L_y = {ly:g} cannot shear (flow along x): at the "
            f"largest tilt L_x/2 its planes across x are {width:.3g} apart, less than "
            f"2 r_c = {2 * r_cut:g}; enlarge the box"
        )
    if kT > 0:
        limit = math.sqrt(kT / heaviest) / r_cut
        if abs(rate) > limit:
            raise InputError(
                f"shear rate = {rate:g} is too large: the flow across one cutoff "
                f"(γ̇ r_c = {abs(rate) * r_cut:.3g}) exceeds the thermal speed sqrt(kT/m) = "
                f"{limit * r_cut:.3g} of the heaviest bead, where viscous heating outruns "
                f"the thermostat and the response is no longer linear; use |rate| <= "
                f"{limit:.3g}"
            )
    return rate


class LeesEdwards:
    """The shear of one System: its box vectors step by step and the wrap of its particles.

    ``masses`` are the particles' masses (massless virtual sites keep no velocity of their
    own, so they are not remapped); ``bodies`` lists each rigid body's particles (frame and
    sites) and ``anchors`` the frame particles whose mean is its centre: a body is wrapped
    whole, by its centre.  The wraps applied so far are kept, so that :meth:`unwrapped` can
    give a continuous trajectory (what the replay's velocity-Verlet inversion needs).
    """

    def __init__(
        self,
        lengths: Sequence[float],
        masses: np.ndarray,
        bodies: Sequence[np.ndarray] = (),
        anchors: Sequence[np.ndarray] = (),
    ) -> None:
        self.lengths = np.array(lengths, dtype=float)
        n_particles = len(masses)
        self._massive = np.asarray(masses) > 0  # sites carry no velocity of their own
        self._bodies = [np.asarray(b, dtype=np.int64) for b in bodies]
        self._anchors = [np.asarray(a, dtype=np.int64) for a in anchors]
        self._shift = np.zeros((n_particles, 3))  # lattice vectors taken off so far
        self._images_y = np.zeros(n_particles)  # net boxes gone up
        self._offsets = np.zeros(n_particles)  # Σ n_y δ at each wrap

    @classmethod
    def of(cls, lengths: Sequence[float], masses: np.ndarray, rigid=None) -> LeesEdwards:
        """The shear bookkeeping of a System with these box lengths and particle masses;
        ``rigid`` its :class:`~openmm_dpd.rigid.RigidBodies`, if any, wrapped whole."""
        bodies, anchors = [], []
        if rigid is not None:
            for b, frame in enumerate(rigid.frames):
                sites = rigid.site_particles[rigid.site_body == b]
                anchors.append(np.asarray(frame.particles))
                bodies.append(np.concatenate([frame.particles, sites]))
        return cls(lengths, masses, bodies, anchors)

    def box_vectors(self, offset: float) -> np.ndarray:
        return box_vectors(self.lengths, tilt_of(offset, self.lengths[0]))

    def with_flow(self, positions: np.ndarray, velocities: np.ndarray, rate: float):
        """Velocities with the flow added: u(y) x̂ on every massive particle, and on a rigid
        body's frame the rigid motion u(Y) x̂ + Ω × d of its centre Y (Ω = −γ̇/2 ẑ, the flow's
        angular velocity), so that its constraints still hold."""
        out = np.array(velocities, dtype=float)
        flow = np.where(self._massive, flow_velocity(positions[:, 1], rate, self.lengths[1]), 0)
        out[:, 0] += flow
        spin = np.array([0.0, 0.0, -0.5 * rate])
        for frame in self._anchors:
            centre = positions[frame].mean(axis=0)
            out[frame] -= np.outer(flow[frame], [1.0, 0.0, 0.0])
            out[frame, 0] += flow_velocity(centre[1], rate, self.lengths[1])
            out[frame] += np.cross(spin, positions[frame] - centre)
        return out

    def wrap(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        box: np.ndarray,
        rate: float,
        offset: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions folded into the box by whole lattice vectors (bodies by their centre)
        and x-velocities remapped by −n_y γ̇ L_y, n_y the boxes a particle went up; ``box``
        is the current box, ``offset`` its unflipped offset δ."""
        lx, ly, lz = self.lengths
        tilt = float(box[1][0])
        anchor = np.array(positions, dtype=float)
        for body, frame in zip(self._bodies, self._anchors, strict=True):
            anchor[body] = positions[frame].mean(axis=0)
        up = np.floor(anchor[:, 1] / ly)
        lean = tilt * (anchor[:, 1] - up * ly) / ly
        along = np.floor((anchor[:, 0] - up * tilt - lean) / lx)
        deep = np.floor(anchor[:, 2] / lz)
        shift = np.stack([along * lx + up * tilt, up * ly, deep * lz], axis=1)
        remap = np.where(self._massive, up * rate * ly, 0.0)
        moved = np.array(positions, dtype=float) - shift
        remapped = np.array(velocities, dtype=float)
        remapped[:, 0] -= remap
        self._shift += shift
        self._images_y += up
        self._offsets += up * offset
        return moved, remapped

    def unwrapped(
        self, positions: np.ndarray, velocities: np.ndarray, rate: float, offset: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The state as if no wrap had been made: each particle n_y boxes up again, at the
        image of the current lattice (offset δ now, not at the wrap: the image slides) with
        the velocity of that image, v_x + n_y γ̇ L_y for massive particles."""
        x = np.array(positions, dtype=float) + self._shift
        x[:, 0] += self._images_y * offset - self._offsets
        v = np.array(velocities, dtype=float)
        v[:, 0] += np.where(self._massive, self._images_y * rate * self.lengths[1], 0.0)
        return x, v
