"""Compiled pair loops: the dissipative and random DPD forces, their virial, and the pair noise.

Everything here sees plain float64/int64 arrays only; units, validation and OpenMM live above.

The pair noise is counter-based: θ_ij is a pure function of (seed, step, min(i, j), max(i, j)),
built from the SplitMix64 finaliser (Steele, Lea & Flood 2014) chained over the four keys and
turned into a standard normal by Box–Muller.  So θ_ij = θ_ji by construction, any
re-evaluation of a step gives the same force, a restart continues the same stream, and a
post-processor can regenerate the noise of any stored step.

The pair loop is full-shell: every bead sums over all its neighbours itself, so the threads
write disjoint rows and the result does not depend on the thread count.  Each pair is thus
evaluated twice; both halves draw the same θ and give forces that are exact negatives.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

# OpenMP's spinning worker threads fight OpenMM's own thread pool for the cores (measured: a
# 17-fold slowdown when another process holds a core); numba's workqueue threads sleep.
numba.config.THREADING_LAYER = "workqueue"

__all__ = ["pair_forces", "pair_gaussian"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO_POW_M53 = 2.0**-53
_TWO_PI = 2.0 * math.pi


@njit(inline="always")
def _mix64(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(inline="always")
def _step_key(seed, step):
    """The per-step part of the key; constant over all pairs of one evaluation."""
    return _mix64(_mix64(seed + _GOLDEN) + step * _GOLDEN)


@njit(inline="always")
def _gaussian(step_key, lo, hi):
    h3 = _mix64(_mix64(step_key + np.uint64(lo) * _GOLDEN) + np.uint64(hi) * _GOLDEN)
    h4 = _mix64(h3 + _GOLDEN)
    u1 = (np.float64(h3 >> _S11) + 0.5) * _TWO_POW_M53
    u2 = np.float64(h4 >> _S11) * _TWO_POW_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


@njit(cache=True)
def _gaussian_many(seed, step, i, j):
    key = _step_key(seed, step)
    out = np.empty(i.shape[0])
    for n in range(i.shape[0]):
        lo = min(i[n], j[n])
        hi = max(i[n], j[n])
        out[n] = _gaussian(key, lo, hi)
    return out


def pair_gaussian(seed: int, step: int, i, j):
    """Standard-normal θ_ij of one step: a pure, symmetric function of (seed, step, i, j)."""
    i_arr, j_arr = np.broadcast_arrays(np.asarray(i, np.int64), np.asarray(j, np.int64))
    out = _gaussian_many(
        np.uint64(seed), np.uint64(step), i_arr.ravel().copy(), j_arr.ravel().copy()
    )
    return float(out[0]) if i_arr.ndim == 0 else out.reshape(i_arr.shape)


def cell_grid(box_lengths: np.ndarray, r_cut_max: float) -> np.ndarray:
    """Cells per dimension: at least r_cut wide; one cell where fewer than three would fit.

    With fewer than three cells a neighbour offset of -1 and +1 would name the same cell, so
    such a dimension is searched as one layer with minimum image (valid while L >= 2 r_cut).
    """
    grid = np.floor(np.asarray(box_lengths) / r_cut_max).astype(np.int64)
    grid[grid < 3] = 1
    return grid


@njit(cache=True)
def _bin_into_cells(positions, box, grid):
    n = positions.shape[0]
    wrapped = np.empty((n, 3))
    cell_xyz = np.empty((n, 3), np.int64)
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        for d in range(3):
            x = positions[i, d] - box[d] * math.floor(positions[i, d] / box[d])
            if x >= box[d]:  # floor can round a tiny negative up to exactly L
                x -= box[d]
            wrapped[i, d] = x
            k = int(x * grid[d] / box[d])
            # clamped both ways: memory stays safe whatever the caller's guard lets through
            cell_xyz[i, d] = max(0, min(k, grid[d] - 1))
        cell_of[i] = (cell_xyz[i, 0] * grid[1] + cell_xyz[i, 1]) * grid[2] + cell_xyz[i, 2]
    n_cells = grid[0] * grid[1] * grid[2]
    cell_start = np.zeros(n_cells + 1, np.int64)
    for i in range(n):
        cell_start[cell_of[i] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1
    return wrapped, cell_xyz, cell_start, order


@njit(cache=True)
def _forward_offsets(grid):
    """Neighbour-cell offsets of the half shell: those lexicographically after (0, 0, 0)."""
    reach = np.minimum(grid, 3) // 2  # 1 where three or more cells, 0 for one layer
    out = np.empty((13, 3), np.int64)
    count = 0
    for ox in range(-reach[0], reach[0] + 1):
        for oy in range(-reach[1], reach[1] + 1):
            for oz in range(-reach[2], reach[2] + 1):
                if ox > 0 or (ox == 0 and (oy > 0 or (oy == 0 and oz > 0))):
                    out[count, 0] = ox
                    out[count, 1] = oy
                    out[count, 2] = oz
                    count += 1
    return out[:count]


@njit(inline="always")
def _pair(
    si, sj, pos, vel, typ, bod, orig, box, half, gamma, sigma, a, r_cut, step_key, inv_sqrt_dt,
    compute_virial, conservative, forces, virial,
):  # fmt: skip
    """Add the dissipative + random force of one pair to both beads (and its virial)."""
    if bod[si] >= 0 and bod[sj] == bod[si]:
        return
    dx = pos[si, 0] - pos[sj, 0]
    if dx > half[0]:
        dx -= box[0]
    elif dx < -half[0]:
        dx += box[0]
    dy = pos[si, 1] - pos[sj, 1]
    if dy > half[1]:
        dy -= box[1]
    elif dy < -half[1]:
        dy += box[1]
    dz = pos[si, 2] - pos[sj, 2]
    if dz > half[2]:
        dz -= box[2]
    elif dz < -half[2]:
        dz += box[2]
    r2 = dx * dx + dy * dy + dz * dz
    ti = typ[si]
    tj = typ[sj]
    rc = r_cut[ti, tj]
    if r2 >= rc * rc or r2 == 0.0:
        return
    r = math.sqrt(r2)
    ex = dx / r
    ey = dy / r
    ez = dz / r
    w = 1.0 - r / rc
    e_dot_v = (
        ex * (vel[si, 0] - vel[sj, 0])
        + ey * (vel[si, 1] - vel[sj, 1])
        + ez * (vel[si, 2] - vel[sj, 2])
    )
    i = orig[si]
    j = orig[sj]
    theta = _gaussian(step_key, min(i, j), max(i, j))
    f_dr = -gamma[ti, tj] * w * w * e_dot_v + sigma[ti, tj] * w * theta * inv_sqrt_dt
    f = f_dr + a[ti, tj] * w if conservative else f_dr
    fx = f * ex
    fy = f * ey
    fz = f * ez
    forces[si, 0] += fx
    forces[si, 1] += fy
    forces[si, 2] += fz
    forces[sj, 0] -= fx
    forces[sj, 1] -= fy
    forces[sj, 2] -= fz
    if compute_virial:
        fc = a[ti, tj] * w * r
        ft = f_dr * r  # virial[1] is the dissipative + random part in either mode
        ee = (ex * ex, ey * ey, ez * ez, ex * ey, ex * ez, ey * ez)
        for k in range(6):
            virial[0, k] += fc * ee[k]
            virial[1, k] += ft * ee[k]


@njit(parallel=True, cache=True)
def _dpd_pairs(
    wrapped, velocities, types, bodies, box, grid, cell_xyz, cell_start, order,
    gamma, sigma, a, r_cut, step_key, inv_sqrt_dt, compute_virial, conservative,
):  # fmt: skip
    """Half-shell pair loop over x-slabs of cells, coloured so that no two slabs run at once
    that write the same beads; every bead's sum thus has a fixed order whatever the thread
    count.  Bead data is copied into cell order so that memory follows space."""
    n = wrapped.shape[0]
    half = 0.5 * box
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    typ = np.empty(n, np.int64)
    bod = np.empty(n, np.int64)
    for s in prange(n):
        i = order[s]
        for d in range(3):
            pos[s, d] = wrapped[i, d]
            vel[s, d] = velocities[i, d]
        typ[s] = types[i]
        bod[s] = bodies[i]
    offsets = _forward_offsets(grid)
    forces_sorted = np.zeros((n, 3))
    n_slabs = grid[0]
    slab_virial = np.zeros((n_slabs, 2, 6))
    # slab k writes slabs k and k + 1: even slabs, then odd, then (for odd counts) the last
    n_colours = 1 if n_slabs == 1 else (2 if n_slabs % 2 == 0 else 3)
    for colour in range(n_colours):
        for slab in prange(n_slabs):
            mine = (
                0 if n_slabs == 1 else (2 if (n_colours == 3 and slab == n_slabs - 1) else slab % 2)
            )
            if mine != colour:
                continue
            virial = slab_virial[slab]
            for cy in range(grid[1]):
                for cz in range(grid[2]):
                    c = (slab * grid[1] + cy) * grid[2] + cz
                    for si in range(cell_start[c], cell_start[c + 1]):
                        for sj in range(si + 1, cell_start[c + 1]):
                            _pair(
                                si, sj, pos, vel, typ, bod, order, box, half, gamma, sigma, a,
                                r_cut, step_key, inv_sqrt_dt, compute_virial, conservative,
                                forces_sorted,
                                virial,
                            )  # fmt: skip
                        for k in range(offsets.shape[0]):
                            nx = (slab + offsets[k, 0]) % grid[0]
                            ny = (cy + offsets[k, 1]) % grid[1]
                            nz = (cz + offsets[k, 2]) % grid[2]
                            nc = (nx * grid[1] + ny) * grid[2] + nz
                            for sj in range(cell_start[nc], cell_start[nc + 1]):
                                _pair(
                                    si, sj, pos, vel, typ, bod, order, box, half, gamma, sigma,
                                    a, r_cut, step_key, inv_sqrt_dt, compute_virial, conservative,
                                    forces_sorted, virial,
                                )  # fmt: skip
    forces = np.empty((n, 3))
    for s in prange(n):
        i = order[s]
        for d in range(3):
            forces[i, d] = forces_sorted[s, d]
    total = np.zeros((2, 6))
    for slab in range(n_slabs):
        total += slab_virial[slab]
    return forces, total


def _voigt_to_tensor(v6: np.ndarray) -> np.ndarray:
    xx, yy, zz, xy, xz, yz = v6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def pair_forces(
    positions: np.ndarray,
    velocities: np.ndarray,
    type_index: np.ndarray,
    body_index: np.ndarray,
    box_lengths: np.ndarray,
    gamma: np.ndarray,
    sigma: np.ndarray,
    a: np.ndarray,
    r_cut: np.ndarray,
    seed: int,
    step: int,
    dt: float,
    compute_virial: bool = False,
    conservative: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Dissipative + random forces on every bead (with ``conservative``, the conservative
    a w e too), and optionally the pair virials.

    Returns ``(forces, virial)``: forces (N, 3); virial ``None`` or (2, 3, 3) with
    ``virial[0]`` the conservative and ``virial[1]`` the dissipative + random part of
    W_ab = Σ_{i<j} r_ij,a F_ij,b.  Pairs of one rigid body (equal body index ≥ 0) are skipped;
    a pair at r = 0 adds nothing.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    velocities = np.ascontiguousarray(velocities, dtype=np.float64)
    n = positions.shape[0]
    if positions.shape != (n, 3) or velocities.shape != (n, 3):
        raise ValueError(
            f"positions and velocities must both be (N, 3); got {positions.shape} "
            f"and {velocities.shape}"
        )
    box = np.ascontiguousarray(box_lengths, dtype=np.float64)
    # beyond ~1e6 box lengths the wrap into the box has lost its digits: a run there has
    # already blown up, even while every number is still finite
    reach = 1e6 * float(box.min())
    if not (np.isfinite(positions).all() and np.isfinite(velocities).all()) or (
        n and float(np.abs(positions).max()) > reach
    ):
        raise FloatingPointError(
            f"positions or velocities are not finite (or beyond 1e6 box lengths) at step "
            f"{step}: the run has blown up; use a smaller dt"
        )
    grid = cell_grid(box, float(np.max(r_cut)))
    wrapped, cell_xyz, cell_start, order = _bin_into_cells(positions, box, grid)
    forces, virial = _dpd_pairs(
        wrapped,
        velocities,
        np.ascontiguousarray(type_index, dtype=np.int64),
        np.ascontiguousarray(body_index, dtype=np.int64),
        box,
        grid,
        cell_xyz,
        cell_start,
        order,
        np.ascontiguousarray(gamma, dtype=np.float64),
        np.ascontiguousarray(sigma, dtype=np.float64),
        np.ascontiguousarray(a, dtype=np.float64),
        np.ascontiguousarray(r_cut, dtype=np.float64),
        np.uint64(_step_key(np.uint64(seed), np.uint64(step))),
        1.0 / math.sqrt(dt),
        compute_virial,
        conservative,
    )
    if not compute_virial:
        return forces, None
    return forces, np.stack([_voigt_to_tensor(virial[0]), _voigt_to_tensor(virial[1])])
