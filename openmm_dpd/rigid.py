"""Rigid bodies for the RATTLE route: templates, placement, the inertia frame, kinematics.

How a body is held rigid.  Distance constraints between a body's own massive beads fail in
OpenMM beyond about five beads (the first step returns NaN with all pairs and with a minimal
3n − 6 set; measured for 6 to 100 beads, see ``shared/reference/openmm-notes.md``).  So each
body is a *frame* of four massive, non-interacting particles held by six constraints, and its
DPD beads are massless ``LocalCoordinatesSite`` virtual sites on that frame.  The frame carries
the body's exact mass, centre and inertia: with M/4 on each point at R_cm + A·(±x, ±y, ±z)
(an even number of minus signs; A the principal axes) and x² = S_1/M, y² = S_2/M, z² = S_3/M,
where S_k = Σ m_i d_ik² are the beads' second moments, Σ m d ⊗ d of the frame equals the body's
and its products of inertia vanish.  A planar body (one S_k = 0) gets a three-point frame
(M/3 at (√(2S_1/M) cos θ, √(2S_2/M) sin θ, 0), θ = 0, 2π/3, 4π/3; three constraints).
OpenMM spreads the sites' forces onto the frame.  Its CustomIntegrator places the sites only at
the end of a step, so the DPD pair force — evaluated first in every step — places them after
the drift; without that, the forces of the step would act on the beads' old positions (a free
spinning body then loses angular momentum at O(Δt); with it, L holds to 1e-11).  A System with
bodies therefore always carries the pair force, even with γ = 0.

Sites have no velocity of their own; :meth:`RigidBodies.site_velocities` gives each the rigid
velocity V + ω × d from its frame (V, ω the least-squares rigid motion of the frame's
velocities, exact for a rigid frame), which the DPD pair force uses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import openmm
from openmm import unit

from ._memory import check_bead_count
from .errors import InputError
from .units import to_reduced, to_reduced_array

__all__ = [
    "BodyKinematics",
    "BodyTemplate",
    "PlacedBody",
    "RigidBodies",
    "custom_body",
    "minimum_image",
    "place_bodies",
    "random_rotation",
    "rod",
    "sphere",
    "spheroid",
]

FRAME_ATOM_NAME = "FRM"
# the bead type of frame particles: inert (no pair forces of any kind)
FRAME_TYPE = "_frame"


@dataclass(frozen=True)
class BodyTemplate:
    """A rigid body's bead positions about its centre and its bead types.

    ``positions`` are in any frame (the principal axes are found at build time);
    ``inside`` tells which points (in the same frame, about the same centre) lie in the body,
    which decides which solvent beads it displaces and when two bodies overlap.
    """

    name: str
    positions: np.ndarray
    bead_types: tuple[str, ...]
    kind: str
    size: tuple[float, ...]
    spacing: float

    def __post_init__(self) -> None:
        positions = to_reduced_array(self.positions, "length", f"positions of body {self.name!r}")
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise InputError(f"body {self.name!r}: positions must be (n, 3), got {positions.shape}")
        if len(self.bead_types) != len(positions):
            raise InputError(
                f"body {self.name!r}: {len(self.bead_types)} bead types for {len(positions)} beads"
            )
        if len(positions) < 3:
            raise InputError(
                f"body {self.name!r} has {len(positions)} beads; a rigid body needs at least 3 "
                "non-collinear beads"
            )
        centred = positions - positions.mean(axis=0)
        singular = np.linalg.svd(centred, compute_uv=False)
        if singular[1] <= 1e-8 * max(singular[0], 1e-300):
            raise InputError(
                f"body {self.name!r}: its beads are collinear; a rigid body needs at least 3 "
                "non-collinear beads"
            )
        object.__setattr__(self, "positions", positions)
        object.__setattr__(
            self,
            "size",
            tuple(to_reduced(x, "length", f"size of body {self.name!r}") for x in self.size),
        )
        object.__setattr__(
            self, "spacing", to_reduced(self.spacing, "length", f"spacing of body {self.name!r}")
        )

    @property
    def extent(self) -> float:
        """Radius of the bounding sphere about the geometric centre (beads plus half a spacing)."""
        centre = self.positions.mean(axis=0)
        return float(np.max(np.linalg.norm(self.positions - centre, axis=1)) + 0.5 * self.spacing)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Mask of ``points`` (body frame, about the geometric centre) inside the body."""
        p = np.atleast_2d(points)
        if self.kind in ("sphere", "shell"):
            return np.linalg.norm(p, axis=1) < self.size[0]
        if self.kind == "spheroid":
            axial, equatorial = self.size
            return (p[:, 2] / axial) ** 2 + (p[:, 0] ** 2 + p[:, 1] ** 2) / equatorial**2 < 1.0
        if self.kind == "rod":
            length, radius = self.size
            z = np.clip(p[:, 2], -0.5 * length, 0.5 * length)
            return np.hypot(np.hypot(p[:, 0], p[:, 1]), p[:, 2] - z) < radius
        centre = self.positions.mean(axis=0)
        d = np.linalg.norm(p[:, None, :] - (self.positions - centre)[None, :, :], axis=2)
        return d.min(axis=1) < 0.5 * self.spacing


def _lattice(half_extent: np.ndarray, spacing: float) -> np.ndarray:
    axes = [np.arange(-h, h + 1e-9, spacing) for h in np.ceil(half_extent / spacing) * spacing]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _filled(kind: str, size: tuple[float, ...], bead_type: str, density: float, name: str):
    if density <= 0:
        raise InputError(f"bead density {density} of body {name!r} must be > 0")
    spacing = density ** (-1.0 / 3.0)
    probe = BodyTemplate.__new__(BodyTemplate)
    object.__setattr__(probe, "kind", kind)
    object.__setattr__(probe, "size", size)
    if kind == "sphere":
        half = np.full(3, size[0])
    elif kind == "spheroid":
        half = np.array([size[1], size[1], size[0]])
    else:
        half = np.array([size[1], size[1], 0.5 * size[0] + size[1]])
    check_bead_count(
        np.prod(2 * np.ceil(half / spacing) + 1),
        f"body {name!r} ({kind} of size {', '.join(f'{x:g}' for x in size)} at bead density "
        f"{density:g}): its bead lattice",
        "use a smaller body or bead density",
    )
    grid = _lattice(half, spacing)
    points = grid[probe.inside(grid)]
    return BodyTemplate(name, points, (bead_type,) * len(points), kind, size, spacing)


def sphere(
    radius: float | unit.Quantity,
    bead_type: str,
    density: float | unit.Quantity = 3.0,
    shell: bool = False,
    name: str = "sphere",
) -> BodyTemplate:
    """A sphere of radius R: filled with beads on a cubic lattice at ``density``, or (with
    ``shell``) a surface of beads at the areal density ``density**(2/3)`` (Fibonacci points)."""
    radius = to_reduced(radius, "length", "radius")
    density = to_reduced(density, "density", "density")
    if not radius > 0:
        raise InputError(f"sphere radius {radius} must be > 0")
    if not shell:
        return _filled("sphere", (float(radius),), bead_type, density, name)
    spacing = density ** (-1.0 / 3.0)
    n = max(
        4,
        check_bead_count(
            4.0 * math.pi * radius**2 / spacing**2,
            f"body {name!r} (shell of radius {radius:g} at bead density {density:g})",
            "use a smaller body or bead density",
        ),
    )
    k = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / n)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    points = radius * np.stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1
    )
    return BodyTemplate(name, points, (bead_type,) * n, "shell", (float(radius),), spacing)


def spheroid(
    axial: float | unit.Quantity,
    equatorial: float | unit.Quantity,
    bead_type: str,
    density: float | unit.Quantity = 3.0,
    name: str = "spheroid",
) -> BodyTemplate:
    """A filled spheroid with semi-axis ``axial`` along z and ``equatorial`` across."""
    axial = to_reduced(axial, "length", "axial")
    equatorial = to_reduced(equatorial, "length", "equatorial")
    density = to_reduced(density, "density", "density")
    if not (axial > 0 and equatorial > 0):
        raise InputError(f"spheroid semi-axes {axial}, {equatorial} must be > 0")
    return _filled("spheroid", (float(axial), float(equatorial)), bead_type, density, name)


def rod(
    length: float | unit.Quantity,
    radius: float | unit.Quantity,
    bead_type: str,
    density: float | unit.Quantity = 3.0,
    name: str = "rod",
) -> BodyTemplate:
    """A filled spherocylinder: a cylinder of ``length`` along z with hemispherical caps."""
    length = to_reduced(length, "length", "length")
    radius = to_reduced(radius, "length", "radius")
    density = to_reduced(density, "density", "density")
    if not (length >= 0 and radius > 0):
        raise InputError(f"rod length {length} must be >= 0 and radius {radius} > 0")
    return _filled("rod", (float(length), float(radius)), bead_type, density, name)


def custom_body(
    positions,
    bead_types: str | Sequence[str],
    name: str = "custom",
    spacing: float | unit.Quantity | None = None,
) -> BodyTemplate:
    """A body from user-given bead positions [length] (one type for all, or one per bead);
    ``spacing`` (default: the median nearest-neighbour distance) sets its ``inside``."""
    positions = to_reduced_array(positions, "length", "positions")
    types = (bead_types,) * len(positions) if isinstance(bead_types, str) else tuple(bead_types)
    if spacing is None:
        if len(positions) > 1:
            d = np.linalg.norm(positions[:, None] - positions[None], axis=2)
            np.fill_diagonal(d, np.inf)
            spacing = float(np.median(d.min(axis=1)))
        else:
            spacing = 1.0
    spacing = to_reduced(spacing, "length", "spacing")
    return BodyTemplate(name, positions, types, "custom", (), spacing)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (from a normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    return quaternion_to_matrix(q / np.linalg.norm(q))


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix."""
    m = matrix
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        k = int(np.argmax(np.diag(m)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[k, k] - m[i, i] - m[j, j])
        q = [0.0] * 4
        q[0] = (m[j, i] - m[i, j]) / s
        q[1 + k] = 0.25 * s
        q[1 + i] = (m[i, k] + m[k, i]) / s
        q[1 + j] = (m[j, k] + m[k, j]) / s
    q = np.array(q)
    return q if q[0] >= 0 else -q


@dataclass(frozen=True)
class PlacedBody:
    """A template at a position (its geometric centre) and orientation (body → lab matrix)."""

    template: BodyTemplate
    center: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", to_reduced_array(self.center, "length", "center"))

    def bead_positions(self) -> np.ndarray:
        local = self.template.positions - self.template.positions.mean(axis=0)
        return np.asarray(self.center) + local @ np.asarray(self.rotation).T


def minimum_image(d: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Pair vectors ``d`` folded into the nearest periodic image: of an orthorhombic box
    (``box`` its three lengths) or of a box in OpenMM's reduced form (``box`` the (3, 3) rows
    a, b, c; a sheared box leans b along x), reduced along c, then b, then a."""
    box = np.asarray(box, dtype=float)
    if box.ndim == 1:
        return d - box * np.round(d / box)
    d = np.array(d, dtype=float)
    for k in (2, 1, 0):
        d -= np.round(d[..., k] / box[k, k])[..., None] * box[k]
    return d


def check_bodies_fit(bodies: Sequence[PlacedBody], box: np.ndarray) -> None:
    """Raise if a body is wider than half the box or two bodies overlap."""
    for k, body in enumerate(bodies):
        if 2.0 * body.template.extent > 0.5 * float(np.min(box)):
            raise InputError(
                f"body {k} ({body.template.name!r}) is {2 * body.template.extent:.3g} wide, "
                f"more than half the box ({np.min(box) / 2:.3g}); enlarge the box or shrink "
                "the body"
            )
    for k, first in enumerate(bodies):
        for m in range(k + 1, len(bodies)):
            second = bodies[m]
            gap = minimum_image(np.asarray(second.center) - first.center, box)
            if np.linalg.norm(gap) >= first.template.extent + second.template.extent:
                continue
            local = minimum_image(second.bead_positions() - first.center, box) @ first.rotation
            if np.any(first.template.inside(local)):
                raise InputError(
                    f"rigid bodies {k} and {m} overlap (centres {np.linalg.norm(gap):.3g} "
                    "apart); move them apart or place fewer bodies"
                )


def place_bodies(
    templates: Sequence[BodyTemplate],
    box_lengths: float | Sequence[float] | unit.Quantity,
    seed: int,
    gap: float | unit.Quantity = 0.0,
    max_attempts: int = 20000,
    region: tuple[np.ndarray | unit.Quantity, np.ndarray | unit.Quantity] | None = None,
) -> list[PlacedBody]:
    """Random, non-overlapping positions and orientations for ``templates`` in the box.

    Bounding spheres are kept ``gap`` apart; fails with a clear error when they do not fit.
    ``region`` = (low, high) corners: where the region is narrower than the box (between
    walls), each body's bounding sphere lies within it, a tenth of a length unit clear.
    """
    box = np.broadcast_to(to_reduced_array(box_lengths, "length", "box_lengths"), (3,))
    gap = to_reduced(gap, "length", "gap")
    rng = np.random.default_rng(seed)
    if region is None:
        low, high = np.zeros(3), box
    else:
        low, high = (np.broadcast_to(to_reduced_array(corner, "length", "region"), (3,))
                     for corner in region)  # fmt: skip
    bounded = (low > 0) | (high < box)
    placed: list[PlacedBody] = []
    for k, template in enumerate(templates):
        check_bodies_fit([PlacedBody(template, np.zeros(3))], box)
        margin = np.where(bounded, template.extent + 0.1, 0.0)
        if np.any(high - low < 2 * margin):
            raise InputError(
                f"body {k} (bounding radius {template.extent:.3g}) does not fit between the "
                f"walls ({float(np.min((high - low)[bounded])):.3g} apart); use smaller bodies "
                "or a wider channel"
            )
        for _ in range(max_attempts):
            centre = low + margin + rng.random(3) * (high - low - 2 * margin)
            if all(
                np.linalg.norm(minimum_image(centre - p.center, box))
                >= template.extent + p.template.extent + gap
                for p in placed
            ):
                placed.append(PlacedBody(template, centre, random_rotation(rng)))
                break
        else:
            fraction = sum(4 / 3 * math.pi * t.extent**3 for t in templates) / float(np.prod(box))
            raise InputError(
                f"could not place body {k} of {len(templates)} without overlap after "
                f"{max_attempts} tries (bounding spheres fill {fraction:.0%} of the box); use a "
                "larger box or fewer bodies"
            )
    return placed


@dataclass
class _Frame:
    """One body's frame: particle indices, local frame points and the site geometry."""

    particles: list[int]
    points: np.ndarray  # (K, 3) in principal axes, about the centre of mass
    mass: float
    moments: np.ndarray  # principal moments of inertia (3,)


def principal_frame(positions: np.ndarray, masses: np.ndarray):
    """Centre of mass, principal axes (columns, right-handed), moments and local coordinates."""
    total = masses.sum()
    com = masses @ positions / total
    d = positions - com
    second = np.einsum("i,ij,ik->jk", masses, d, d)
    inertia = np.trace(second) * np.eye(3) - second
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return com, axes, moments, d @ axes


def frame_points(local: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """Frame particle positions (principal axes) with the body's mass and second moments."""
    total = masses.sum()
    second = np.einsum("i,ij->j", masses, local**2)  # S_k, diagonal in principal axes
    if second.min() > 1e-8 * second.max():
        x, y, z = np.sqrt(second / total)
        return np.array([[x, y, z], [x, -y, -z], [-x, y, -z], [-x, -y, z]])
    order = np.argsort(second)[::-1]  # planar: the two non-zero moments span the triangle
    if second[order[1]] <= 1e-8 * second[order[0]]:
        raise InputError("a rigid body needs at least 3 non-collinear beads")
    c, s = np.sqrt(2.0 * second[order[:2]] / total)
    theta = np.array([0.0, 2 * math.pi / 3, 4 * math.pi / 3])
    points = np.zeros((3, 3))
    points[:, order[0]] = c * np.cos(theta)
    points[:, order[1]] = s * np.sin(theta)
    return points


def _site_weights(points: np.ndarray):
    """LocalCoordinatesSite weights (origin, x, y) on a 3- or 4-point frame, and the matrix
    taking principal-axes coordinates to the site's local coordinates."""
    if len(points) == 4:
        # origin: the centre; x: (P0 + P1 - P2 - P3)/4 along axis 1; y: along axis 2
        return [0.25] * 4, [0.25, 0.25, -0.25, -0.25], [0.25, -0.25, 0.25, -0.25], np.eye(3)
    xdir = points[0] - 0.5 * (points[1] + points[2])
    zdir = np.cross(xdir, points[1] - points[2])
    basis = np.zeros((3, 3))
    basis[0] = xdir / np.linalg.norm(xdir)
    basis[2] = zdir / np.linalg.norm(zdir)
    basis[1] = np.cross(basis[2], basis[0])
    return [1 / 3] * 3, [1.0, -0.5, -0.5], [0.0, 1.0, -1.0], basis


@dataclass
class BodyKinematics:
    """Centre-of-mass position X, velocity V, orientation (body → lab matrix and quaternion
    (w, x, y, z)), angular velocity ω in lab and body frames, mass and principal moments."""

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    quaternion: np.ndarray
    omega_lab: np.ndarray
    omega_body: np.ndarray
    mass: np.ndarray
    moments: np.ndarray

    def translational_kT(self) -> np.ndarray:
        """M |V|² / 3 per body."""
        return self.mass * np.einsum("bi,bi->b", self.velocity, self.velocity) / 3.0

    def rotational_kT(self) -> np.ndarray:
        """Σ_k I_k ω_k² / 3 per body (principal moments, body-frame ω)."""
        return np.einsum("bk,bk->b", self.moments, self.omega_body**2) / 3.0


class RigidBodies:
    """The bodies of a built System: their frames, sites and the maths on them."""

    def __init__(self) -> None:
        self.frames: list[_Frame] = []
        self.site_particles = np.zeros(0, dtype=np.int64)
        self.site_body = np.zeros(0, dtype=np.int64)
        self._groups: dict[int, tuple[list[int], np.ndarray]] = {}
        self.templates: list[str] = []

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def frame_particles(self) -> np.ndarray:
        return np.array([p for f in self.frames for p in f.particles], dtype=np.int64)

    def add(
        self, system: openmm.System, body: PlacedBody, masses: np.ndarray
    ) -> tuple[list[int], np.ndarray]:
        """Add one body (frame particles, constraints, sites) to ``system``.

        Returns the site particle indices (in template order) and the frame's positions.
        """
        com, axes, moments, local = principal_frame(body.bead_positions(), masses)
        points = frame_points(local, masses)
        total = float(masses.sum())
        first = system.getNumParticles()
        for _ in points:
            system.addParticle(total / len(points))
        particles = list(range(first, first + len(points)))
        for a in range(len(points)):
            for b in range(a + 1, len(points)):
                system.addConstraint(
                    particles[a], particles[b], float(np.linalg.norm(points[a] - points[b]))
                )
        origin, xw, yw, basis = _site_weights(points)
        sites = []
        for position in local @ basis.T:
            index = system.addParticle(0.0)
            system.setVirtualSite(
                index, openmm.LocalCoordinatesSite(particles, origin, xw, yw, position)
            )
            sites.append(index)
        body_id = len(self.frames)
        self.frames.append(_Frame(particles, points, total, moments))
        self.site_particles = np.concatenate([self.site_particles, sites]).astype(np.int64)
        self.site_body = np.concatenate([self.site_body, np.full(len(sites), body_id)])
        self._groups.clear()
        self.templates.append(body.template.name)
        frame_positions = com + points @ axes.T
        return sites, frame_positions

    def _frame_group(self, size: int) -> tuple[list[int], np.ndarray]:
        """The bodies whose frame has ``size`` points, and their frame particles (B, size)."""
        if size not in self._groups:
            bodies = [k for k, f in enumerate(self.frames) if len(f.particles) == size]
            particles = np.array([self.frames[k].particles for k in bodies], dtype=np.int64)
            self._groups[size] = (bodies, particles)
        return self._groups[size]

    def rigid_motion(self, positions: np.ndarray, velocities: np.ndarray, box: np.ndarray):
        """Per body: centre X, velocity V, ω (lab) and the lab inertia tensor, from the frames.

        V and ω are the rigid motion that carries the frame's momentum and angular momentum
        (V = Σ m v / M, ω = I⁻¹ Σ m d × (v − V)); exact when the frame moves rigidly.
        """
        n = len(self.frames)
        centre = np.zeros((n, 3))
        velocity = np.zeros((n, 3))
        omega = np.zeros((n, 3))
        inertia = np.zeros((n, 3, 3))
        for size in (3, 4):
            groups, particles = self._frame_group(size)
            if not groups:
                continue
            x, v = positions[particles], velocities[particles]
            d = x - x[:, :1, :]
            if box is not None:
                d = minimum_image(d, box)
            d_mean = d.mean(axis=1, keepdims=True)
            centre[groups] = x[:, 0, :] + d_mean[:, 0, :]
            d = d - d_mean
            mass = np.array([self.frames[k].mass for k in groups]) / size
            v_mean = v.mean(axis=1)
            velocity[groups] = v_mean
            momentum_l = mass[:, None] * np.cross(d, v - v_mean[:, None, :]).sum(axis=1)
            second = mass[:, None, None] * np.einsum("bki,bkj->bij", d, d)
            lab_inertia = np.trace(second, axis1=1, axis2=2)[:, None, None] * np.eye(3) - second
            inertia[groups] = lab_inertia
            omega[groups] = np.linalg.solve(lab_inertia, momentum_l[..., None])[..., 0]
        return centre, velocity, omega, inertia

    def site_velocities(
        self, positions: np.ndarray, velocities: np.ndarray, box: np.ndarray
    ) -> np.ndarray:
        """v_i = V + ω × d_i for every site (rows in ``site_particles`` order)."""
        centre, velocity, omega, _ = self.rigid_motion(positions, velocities, box)
        body = self.site_body
        d = minimum_image(positions[self.site_particles] - centre[body], box)
        return velocity[body] + np.cross(omega[body], d)

    def kinematics(self, positions: np.ndarray, velocities: np.ndarray, box) -> BodyKinematics:
        """Every body's centre, velocity, orientation and angular velocity."""
        centre, velocity, omega, _ = self.rigid_motion(positions, velocities, box)
        rotations = np.zeros((len(self.frames), 3, 3))
        for k, frame in enumerate(self.frames):
            x = positions[frame.particles]
            d = minimum_image(x - x[0], box) if box is not None else x - x[0]
            d = d - d.mean(axis=0)
            # the frame's points are known in body axes: the best rotation maps them onto d
            u, _, vt = np.linalg.svd(frame.points.T @ d)
            sign = np.sign(np.linalg.det(u @ vt))
            rotations[k] = (u @ np.diag([1.0, 1.0, sign]) @ vt).T
        omega_body = np.einsum("bji,bj->bi", rotations, omega)
        return BodyKinematics(
            position=centre,
            velocity=velocity,
            rotation=rotations,
            quaternion=np.array([matrix_to_quaternion(r) for r in rotations]),
            omega_lab=omega,
            omega_body=omega_body,
            mass=np.array([f.mass for f in self.frames]),
            moments=np.array([f.moments for f in self.frames]),
        )
