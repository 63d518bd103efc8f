"""Lees–Edwards shear as a deforming box: simple shear flow u_x = γ̇ (y − L_y/2), flow along x,
gradient along y.

The periodic image one box up in y slides with +γ̇ L_y along x and is displaced by the offset
δ(t) = γ̇ L_y t.  Equivalently the box vector b = (tilt, L_y, 0) leans by tilt = δ reduced into
[−L_x/2, L_x/2]: when it passes L_x/2 it is flipped by −L_x, the same lattice, so nothing moves
at a flip.  This module owns what shear adds outside the pair kernel: the rate limits, the
start in the steady flow, the flow profile and peculiar velocities c = v − u(y) x̂ that the
temperature and the kinetic stress use, the continuation of a wrapped run (for a record of
every step), and, for the numba route, the box of each step and the wrap of particles that
left the box (rigid bodies whole, decided by their centre) with v_x remapped by ∓γ̇ L_y.  The
native pair force does those two between steps itself, in C++, by the same rule
(``DPDPairForceImpl::updateContextState``), so that any driver of OpenMM's step shears.  The
kernel reads the tilt and the shear velocity γ̇ L_y as plain numbers; the DPD thermostat acts
on pair velocities, so it needs no profile (no SLLOD), only the image velocity offset.

Peculiar momentum Σ m c is conserved: between wraps d/dt Σ m γ̇ y = γ̇ P_y = 0, and a wrap
changes v_x and u(y) by the same γ̇ L_y.  A run starts with the profile imposed (u(y) added to
thermal velocities, rigid bodies translating with u at their centre and turning with the flow's
angular velocity −γ̇/2 ẑ), so Σ m c starts, and stays, at zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._protocol import SHEAR_RATE_PARAMETER, WRAP_INTERVAL
from .errors import InputError

__all__ = [
    "MAX_STRAIN_PER_STEP",
    "SHEAR_RATE_PARAMETER",
    "START_TILT",
    "WRAP_INTERVAL",
    "LeesEdwards",
    "box_vectors",
    "check_shear",
    "flow_velocity",
    "next_tilt",
    "peculiar",
    "peculiar_velocities",
]

# the pair force's context parameter holding γ̇ (so a Context can change the rate), and the
# wrap's schedule (every WRAP_INTERVAL steps, so a resumed run wraps where the uninterrupted one
# did; forces do not depend on it): the step's protocol (openmm_dpd._protocol)
# a sheared System's default box leans by this fraction of L_x: OpenCL and CUDA fix a Context's
# box as rectangular or triclinic when it is made (a leaning box must be triclinic from the
# start), and the integrator's first box update, before the first step, replaces it
START_TILT = 1e-12
# the flow must be resolved by the time step: neighbours one cutoff apart slide by at most this
# fraction of r_c per step
MAX_STRAIN_PER_STEP = 0.05


def next_tilt(tilt: float, rate: float, length_x: float, length_y: float, dt: float) -> float:
    """The tilt of the next step: γ̇ L_y Δt more, flipped by −L_x past L_x/2 (half to even).
    The box is the shear's whole state (checkpoints carry it); the native pair force's
    ``DPDPairForceImpl::shear`` does the same arithmetic."""
    tilt = tilt + rate * length_y * dt
    return tilt - length_x * float(np.rint(tilt / length_x))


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
    whole, by its centre.  It drives the numba route's shear (the native pair force leans
    and wraps in C++, ``DPDPairForceImpl::updateContextState``, the same rule).
    """

    def __init__(
        self,
        lengths: Sequence[float],
        masses: np.ndarray,
        bodies: Sequence[np.ndarray] = (),
        anchors: Sequence[np.ndarray] = (),
    ) -> None:
        self.lengths = np.array(lengths, dtype=float)
        self._massive = np.asarray(masses) > 0  # sites carry no velocity of their own
        self._bodies = [np.asarray(b, dtype=np.int64) for b in bodies]
        self._anchors = [np.asarray(a, dtype=np.int64) for a in anchors]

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
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions folded into the box by whole lattice vectors (bodies by their centre)
        and x-velocities remapped by −n_y γ̇ L_y, n_y the boxes a particle went up; ``box``
        is the current box."""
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
        return moved, remapped

    def continued(
        self,
        previous: np.ndarray | None,
        positions: np.ndarray,
        velocities: np.ndarray,
        rate: float,
        tilt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The state as if no wrap had been made, continuing ``previous`` (the unwrapped
        positions of the step before; None: start here): each particle at the image of the
        current lattice (the box's ``tilt`` now: the image slides) nearest to where it was,
        n_y boxes up with the velocity of that image, v_x + n_y γ̇ L_y for a massive particle.
        Holds while no particle moves half a box between the two states."""
        x = np.array(positions, dtype=float)
        v = np.array(velocities, dtype=float)
        if previous is None:
            return x, v
        lx, ly, lz = self.lengths
        up = np.rint((previous[:, 1] - x[:, 1]) / ly)
        along = np.rint((previous[:, 0] - x[:, 0] - up * tilt) / lx)
        deep = np.rint((previous[:, 2] - x[:, 2]) / lz)
        x += np.stack([along * lx + up * tilt, up * ly, deep * lz], axis=1)
        v[:, 0] += np.where(self._massive, up * rate * ly, 0.0)
        return x, v
