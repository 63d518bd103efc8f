"""Planar walls normal to y (a channel, a Couette cell), and what the flows between them say.

Geometry, in a periodic box of height L_y: the lower wall fills 0 <= y < t, the upper one
L_y − t < y < L_y (t the ``thickness``), and the fluid lives between the planes y = t and
y = L_y − t, a channel of width H = L_y − 2t.  Each wall is a layer of frozen beads (mass 0,
so no integrator moves them) cut from an equilibrated fluid of the wall type at the wall's
density: ``build_system`` equilibrates a periodic slab of thickness 2t and cuts it at y = t,
so the two walls meet across the box face with the bulk's structure, and the fluid by a wall
sees a fluid's density and structure (Pivkin & Karniadakis 2005: a thinner or sparser layer
lets the density next to the wall dip and the no-slip condition fail).  The wall beads do
not interact with one another (the wall type's own pair has a = γ = 0 in the run): they are
frozen, and the two walls, adjacent across the box face, must exchange no force that a wall
stress would count.  Their pairs with the fluid types are the scene's.

Reflection: a bead that crossed a plane is bounced back — y mirrored in the plane and
v → 2U − v (U the wall's velocity), all three components.  Specular reflection (v_y → −v_y
only) keeps the tangential momentum and lets the fluid slip along a wall whose frozen beads'
friction alone does not hold it; Revenga, Zúñiga & Español (1998) compared specular,
bounce-back and Maxwellian reflection in DPD and found bounce-back the one that gives no
slip.  A rigid body is kept off a wall whole: its frame's centre stays its reach (to its
farthest bead) inside the planes, and a body past that is moved back by the mirror of its
overshoot with its centre-of-mass velocity bounced back (rotation kept), so no bead of a body
ever crosses.  The walls move (x += U Δt, v = U) and reflect in the native ``DPDPairForce``
(``setWalls``), between a step's drift and its force evaluation; the numba route lacks them
and refuses walls.

This module owns the description (:class:`Walls`), its checks (:func:`check_walls`), the
built walls' indices (:class:`WallLayers`) and the fits of the flows: Poiseuille flow in a
channel (:func:`channel_poiseuille_fit`, η and the slip length) and Couette flow
(:func:`couette_fit`, η from the wall stress over the bulk rate).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from openmm import unit

from .errors import InputError, UnknownNameError
from .params import DPDParameters
from .statistics import estimate
from .units import to_reduced

__all__ = [
    "MAX_WALL_SPEED",
    "WallLayers",
    "Walls",
    "channel_poiseuille_fit",
    "check_walls",
    "couette_fit",
]

_DIMENSIONS = {
    "thickness": "length",
    "density": "density",
    "lower_speed": "velocity",
    "upper_speed": "velocity",
}
# |U| / sqrt(kT/m) above this is refused: the standard fluid's speed of sound is ~4 sqrt(kT/m)
MAX_WALL_SPEED = 5.0
MIN_CHANNEL_CUTOFFS = 3.0  # the channel must be this many cutoffs wide


@dataclass(frozen=True)
class Walls:
    """Two planar walls normal to y at the box faces, of bead type ``type`` (a type of its
    own: no free bead, polymer or body uses it), ``thickness`` t each (>= the largest cutoff
    of the wall type's pairs, so that the fluid sees a full wall), beads at ``density``;
    ``lower_speed`` and ``upper_speed`` move them along x (a Couette cell: one at rest, one
    moving, or both in opposite directions)."""

    type: str
    thickness: float | unit.Quantity = 1.0
    density: float | unit.Quantity = 3.0
    lower_speed: float | unit.Quantity = 0.0
    upper_speed: float | unit.Quantity = 0.0

    def __post_init__(self) -> None:
        for name, dimension in _DIMENSIONS.items():
            object.__setattr__(self, name, to_reduced(getattr(self, name), dimension, name))

    def planes(self, length_y: float) -> tuple[float, float]:
        """The two planes y = t and y = L_y − t that bound the fluid."""
        return float(self.thickness), float(length_y) - float(self.thickness)

    @property
    def speeds(self) -> tuple[float, float]:
        return float(self.lower_speed), float(self.upper_speed)

    @property
    def shears(self) -> bool:
        """Whether the walls move against each other (a Couette cell)."""
        return self.lower_speed != self.upper_speed


@dataclass
class WallLayers:
    """The walls of a built System: their spec, the planes bounding the fluid, the particle
    indices of each wall's beads, and each rigid body's reach (centre of its frame to its
    farthest bead), which keeps the body off the walls."""

    walls: Walls
    planes: tuple[float, float]
    lower: np.ndarray
    upper: np.ndarray
    body_reach: list[float] = field(default_factory=list)

    @property
    def particles(self) -> np.ndarray:
        return np.concatenate([self.lower, self.upper])

    @property
    def width(self) -> float:
        return self.planes[1] - self.planes[0]

    def inside(self, y: np.ndarray, length_y: float) -> np.ndarray:
        """Mask of y (folded into the box) within the channel, planes included."""
        folded = np.mod(y, length_y)
        return (folded >= self.planes[0]) & (folded <= self.planes[1])

    def velocities(self, n: int) -> np.ndarray:
        """(n, 3) zeros with each wall bead's velocity (U, 0, 0) in its row."""
        v = np.zeros((n, 3))
        v[self.lower, 0], v[self.upper, 0] = self.walls.speeds
        return v


def check_walls(
    walls: Walls,
    params: DPDParameters,
    box: np.ndarray,
    used: Sequence[str],
    shear_rate: float = 0.0,
) -> None:
    """Refuse walls the run cannot honour: an unknown or shared wall type, a wall thinner
    than a cutoff, a channel narrower than 3 cutoffs, a speed that is not finite or past
    :data:`MAX_WALL_SPEED` sqrt(kT/m), and walls with Lees–Edwards shear."""
    if not isinstance(walls, Walls):
        raise InputError(f"walls = {walls!r}: give an openmm_dpd.Walls")
    if walls.type not in params.type_names:
        raise UnknownNameError(
            f"walls of bead type {walls.type!r}, which does not exist (types: "
            f"{', '.join(params.type_names)}); declare the wall type with its pairs"
        )
    if walls.type in used:
        raise InputError(
            f"bead type {walls.type!r} forms the walls and cannot also be a free bead, polymer "
            "or body bead (its own pair is switched off between wall beads); declare another "
            "type for the walls"
        )
    if shear_rate:
        raise InputError(
            "walls with Lees–Edwards shear: the shear's box slides the y faces that the walls "
            "hold; shear a fluid between walls by moving them (lower_speed, upper_speed: a "
            "Couette cell) instead of [shear]"
        )
    for name in _DIMENSIONS:
        value = getattr(walls, name)
        if not math.isfinite(value):
            raise InputError(f"walls.{name} = {value}: must be a finite number")
    if not walls.density > 0:
        raise InputError(f"walls.density = {walls.density}: must be > 0 (the fluid's, e.g. 3)")
    touching = [walls.type, *sorted(set(used))]
    r_cut = params.max_cutoff(touching)
    if walls.thickness < r_cut:
        raise InputError(
            f"walls.thickness = {walls.thickness:g} is thinner than the largest cutoff "
            f"{r_cut:g}: a bead at the wall would see past it; use thickness >= {r_cut:g}"
        )
    width = float(box[1]) - 2.0 * walls.thickness
    if width < MIN_CHANNEL_CUTOFFS * r_cut:
        raise InputError(
            f"the channel between the walls is {width:g} wide (L_y = {float(box[1]):g} less two "
            f"walls of {walls.thickness:g}), narrower than {MIN_CHANNEL_CUTOFFS:g} cutoffs "
            f"({MIN_CHANNEL_CUTOFFS * r_cut:g}): no bulk is left between the walls' layers; "
            "make the box taller in y or the walls thinner"
        )
    lightest = min(params.mass(t) for t in used) if used else 1.0
    thermal = math.sqrt(params.kT / lightest) if params.kT > 0 else 1.0
    for name, speed in zip(("lower_speed", "upper_speed"), walls.speeds, strict=True):
        if abs(speed) > MAX_WALL_SPEED * thermal:
            raise InputError(
                f"walls.{name} = {speed:g} exceeds {MAX_WALL_SPEED:g} sqrt(kT/m) = "
                f"{MAX_WALL_SPEED * thermal:.3g}, past the fluid's speed of sound: the flow "
                "would not be a Couette flow; use a slower wall"
            )


def structure_parameters(params: DPDParameters, wall_type: str) -> DPDParameters:
    """The tables of the slab run that gives the walls their structure: the wall type alone,
    with its own pair's a and r_c and a thermostat (γ = 4.5 where its pair has none)."""
    pair = params[wall_type, wall_type]
    slab = DPDParameters(kT=params.kT)
    slab.add_type(wall_type, params.mass(wall_type))
    slab[wall_type, wall_type] = dict(a=pair.a, gamma=pair.gamma or 4.5, r_cut=pair.r_cut)
    return slab


def frozen_parameters(params: DPDParameters, wall_type: str) -> DPDParameters:
    """``params`` with the wall type's own pair switched off (a = γ = 0, r_c kept)."""
    out = copy.deepcopy(params)
    out[wall_type, wall_type] = dict(a=0.0, gamma=0.0, r_cut=params[wall_type, wall_type].r_cut)
    return out


# -- what the flows between walls measure ---------------------------------------------------


def _linearised(series: np.ndarray, value: Callable[[np.ndarray], float]) -> tuple[float, float]:
    """A smooth function of the mean of per-sample coefficient series (samples, k) and its
    standard error: the function's first-order (delta-method) series, whose correlation
    time :func:`openmm_dpd.estimate` measures."""
    mean = series.mean(axis=0)
    centre = value(mean)
    steps = 1e-6 * np.maximum(np.abs(mean), 1e-12)
    gradient = np.array(
        [
            (value(mean + steps[k] * np.eye(len(mean))[k]) - centre) / steps[k]
            for k in range(len(mean))
        ]
    )
    return float(centre), float(estimate(centre + (series - mean) @ gradient).stderr)


def _per_sample_polynomials(
    y: np.ndarray, velocities: np.ndarray, planes: tuple[float, float], exclude: float, degree: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """Each sample's least-squares polynomial u = Σ c_k s^k of ``degree`` in s = y − y_c (y_c
    the channel's middle) over the bins more than ``exclude`` from a plane: the bins kept,
    the coefficients (samples, degree + 1) and y_c."""
    keep = (y > planes[0] + exclude) & (y < planes[1] - exclude)
    if np.sum(keep) < 4:
        raise InputError(
            f"the channel fit needs at least 4 profile bins more than exclude = {exclude:g} "
            "from the walls; use more output.profile_bins or a smaller exclude"
        )
    centre = 0.5 * (planes[0] + planes[1])
    powers = np.vander(y[keep] - centre, degree + 1, increasing=True)
    return keep, velocities[:, keep] @ np.linalg.pinv(powers).T, centre


def channel_poiseuille_fit(
    y: np.ndarray,
    velocities: np.ndarray,
    planes: tuple[float, float],
    density: float,
    g: float,
    exclude: float = 0.0,
) -> dict:
    """η and the slip length of Poiseuille flow between two walls at rest.

    ``y`` are the slab centres, ``velocities`` (samples, slabs) the mean u_x of each slab in
    each sample, ``density`` the number density n of the beads pushed by g along x.  Each
    sample's bins within the channel (more than ``exclude`` from a plane) are fitted by
    least squares with u = c0 + c1 s + c2 s², s = y − y_c the distance from the channel's
    middle; Stokes flow with Navier slip gives c2 = −n g/(2η) and u at a plane (s = ±h, h
    the half width) = b du/dn there, so

        η = −n g / (2 c2),   b = (c0 + c2 h²) / (−2 c2 h)   (the slip length past the plane).

    Both are smooth functions of the mean coefficients; their standard errors come from
    the first-order series of each sample's coefficients (correlation time counted by
    :func:`openmm_dpd.estimate`).
    """
    y = np.asarray(y, dtype=float)
    velocities = np.atleast_2d(np.asarray(velocities, dtype=float))
    keep, coefficients, centre = _per_sample_polynomials(y, velocities, planes, exclude, 2)
    half = 0.5 * (planes[1] - planes[0])
    eta, eta_stderr = _linearised(coefficients, lambda c: -density * g / (2.0 * c[2]))
    slip, slip_stderr = _linearised(
        coefficients, lambda c: (c[0] + c[2] * half**2) / (-2.0 * c[2] * half)
    )
    c = coefficients.mean(axis=0)
    offset = y - centre
    return {
        "eta": eta,
        "eta_stderr": eta_stderr,
        "slip_length": slip,
        "slip_length_stderr": slip_stderr,
        "centre_velocity": float(c[0]),
        "samples": len(coefficients),
        "g": float(g),
        "density": float(density),
        "planes": [float(planes[0]), float(planes[1])],
        "exclude": float(exclude),
        "bins_fitted": int(keep.sum()),
        "fit": (c[0] + c[1] * offset + c[2] * offset**2).tolist(),
        "method": "channel Poiseuille flow: u = c0 + c1 s + c2 s^2 by least squares, "
        "eta = -n g/(2 c2), slip length b = u(plane)/|du/dy|(plane); stderr of the "
        "first-order per-sample series (pymbar)",
    }


def couette_fit(
    y: np.ndarray,
    velocities: np.ndarray,
    planes: tuple[float, float],
    speeds: tuple[float, float],
    wall_stress: np.ndarray,
    exclude: float = 0.0,
) -> dict:
    """η of Couette flow: the wall stress over the bulk shear rate.

    The bulk rate γ̇ is each sample's least-squares slope du_x/dy over the bins more than
    ``exclude`` from a plane; ``wall_stress`` holds each sample's shear stress τ that the
    fluid exerts on the walls (the x-force on the lower wall less that on the upper, over
    twice the wall area), so η = ⟨τ⟩/⟨γ̇⟩ with its first-order error.  The slip length at
    each wall is where the bulk line meets the wall's speed: b = (u_line(plane) − U)/γ̇
    measured outwards, and ``apparent_rate`` = (U_upper − U_lower)/H is the rate the walls
    impose.
    """
    y = np.asarray(y, dtype=float)
    velocities = np.atleast_2d(np.asarray(velocities, dtype=float))
    wall_stress = np.asarray(wall_stress, dtype=float)
    if len(wall_stress) != len(velocities):
        raise InputError("couette_fit: one wall stress per profile sample")
    # (samples, 2): u at the centre, slope
    keep, line, centre = _per_sample_polynomials(y, velocities, planes, exclude, 1)
    rate, stress = estimate(line[:, 1]), estimate(wall_stress)
    eta, eta_stderr = _linearised(np.column_stack([line[:, 1], wall_stress]), lambda c: c[1] / c[0])
    half = 0.5 * (planes[1] - planes[0])

    def slip(sign: float, speed: float) -> Callable[[np.ndarray], float]:
        # where the bulk line u = c0 + c1 s meets the wall's speed, past the plane s = sign h
        return lambda c: -sign * (c[0] + sign * c[1] * half - speed) / c[1]

    slips = [_linearised(line, slip(-1.0, speeds[0])), _linearised(line, slip(1.0, speeds[1]))]
    mean = line.mean(axis=0)
    return {
        "eta": eta,
        "eta_stderr": eta_stderr,
        "wall_stress": stress.mean,
        "wall_stress_stderr": stress.stderr,
        "bulk_rate": rate.mean,
        "bulk_rate_stderr": rate.stderr,
        "apparent_rate": (speeds[1] - speeds[0]) / (planes[1] - planes[0]),
        "slip_length_lower": slips[0][0],
        "slip_length_lower_stderr": slips[0][1],
        "slip_length_upper": slips[1][0],
        "slip_length_upper_stderr": slips[1][1],
        "samples": len(line),
        "planes": [float(planes[0]), float(planes[1])],
        "speeds": [float(speeds[0]), float(speeds[1])],
        "exclude": float(exclude),
        "bins_fitted": int(keep.sum()),
        "fit": (mean[0] + mean[1] * (y - centre)).tolist(),
        "method": "Couette flow: eta = <tau_wall>/<du/dy>, the bulk rate a least-squares "
        "line per sample; stderr of the first-order per-sample series (pymbar)",
    }
