"""Brute-force NumPy reference for the DPD pair kernel, written from the spec alone.

Nothing here is shared with ``openmm_dpd``: the pair noise is re-derived from the SplitMix64
recipe (vectorised on ``np.uint64`` arrays, plus a pure-Python big-integer version to check
it) and Marsaglia & Tsang's ziggurat (its tables rebuilt here from their definition), and the
forces and virials come from an O(N^2) sweep over every pair i < j with the minimum image
taken on the raw, unwrapped coordinate differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

GOLDEN = 0x9E3779B97F4A7C15
MIX1 = 0xBF58476D1CE4E5B9
MIX2 = 0x94D049BB133111EB
MASK64 = (1 << 64) - 1


# --------------------------------------------------------------------------- pair noise


def mix64(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finaliser on a uint64 array (products wrap modulo 2**64)."""
    z = np.asarray(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(MIX1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(MIX2)
    return z ^ (z >> np.uint64(31))


def _times_golden(k: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """k * GOLDEN modulo 2**64."""
    with np.errstate(over="ignore"):
        return k * np.uint64(GOLDEN)


def pair_hashes(
    seed: int, step: int, i: ArrayLike, j: ArrayLike
) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """(h3, h4) of the spec for every broadcast (i, j); at least 1-d."""
    i_arr, j_arr = np.broadcast_arrays(np.asarray(i, np.int64), np.asarray(j, np.int64))
    lo = np.atleast_1d(np.minimum(i_arr, j_arr)).astype(np.uint64)
    hi = np.atleast_1d(np.maximum(i_arr, j_arr)).astype(np.uint64)
    # seed and step are Python ints: reduce modulo 2**64 exactly before going to uint64.
    h0 = mix64(np.array([(seed + GOLDEN) & MASK64], np.uint64))
    with np.errstate(over="ignore"):
        h1 = mix64(h0 + np.uint64((step * GOLDEN) & MASK64))
        h2 = mix64(h1 + _times_golden(lo))
        h3 = mix64(h2 + _times_golden(hi))
        h4 = mix64(h3 + np.uint64(GOLDEN))
    return h3, h4


# Marsaglia & Tsang's ziggurat for N(0, 1): 128 strips of equal area V, rightmost edge R.
ZIG_STRIPS = 128
ZIG_R = 3.442619855899
ZIG_V = 9.91256303526217e-3


def _density(x: float) -> float:
    return math.exp(-0.5 * x * x)


def _strip_edges() -> list[float]:
    """x_0 = V / f(R) (the base strip's width, tail included), x_1 = R, then each next edge
    where the strip above encloses area V: x_{k+1} = f^-1(V / x_k + f(x_k)); x_128 = 0."""
    edges = [ZIG_V / _density(ZIG_R), ZIG_R]
    while len(edges) < ZIG_STRIPS:
        x = edges[-1]
        edges.append(math.sqrt(-2.0 * math.log(ZIG_V / x + _density(x))))
    return [*edges, 0.0]


ZIG_EDGES = _strip_edges()
ZIG_HEIGHTS = [_density(x) for x in ZIG_EDGES]


def _uniform53(h: int) -> float:
    return float(h >> 11) * 2.0**-53


def ziggurat(h: int) -> float:
    """N(0, 1) from the 64-bit hash h: strip = low 7 bits, sign = bit 7, uniform = top 53
    bits; a draw outside the strip's inner rectangle moves on to the next hash mix64(h + G)."""
    while True:
        strip, negative = h & 127, (h >> 7) & 1
        z = _uniform53(h) * ZIG_EDGES[strip]
        if z < ZIG_EDGES[strip + 1]:
            return -z if negative else z
        h = _mix64_int((h + GOLDEN) & MASK64)
        if strip == 0:  # tail: t = -ln(u1)/R, accepted where -2 ln(u2) > t^2
            while True:
                u1 = _uniform53(h) + 2.0**-54
                h = _mix64_int((h + GOLDEN) & MASK64)
                u2 = _uniform53(h) + 2.0**-54
                h = _mix64_int((h + GOLDEN) & MASK64)
                t = -math.log(u1) / ZIG_R
                if -2.0 * math.log(u2) > t * t:
                    return -(ZIG_R + t) if negative else ZIG_R + t
        low, high = ZIG_HEIGHTS[strip], ZIG_HEIGHTS[strip + 1]
        if low + _uniform53(h) * (high - low) < math.exp(-0.5 * z * z):
            return -z if negative else z
        h = _mix64_int((h + GOLDEN) & MASK64)


def pair_gaussian(seed: int, step: int, i: ArrayLike, j: ArrayLike) -> NDArray[np.float64]:
    """Ziggurat standard normal theta_ij of h3; float64 array of the broadcast shape of i, j."""
    shape = np.broadcast_shapes(np.shape(i), np.shape(j))
    h3, _ = pair_hashes(seed, step, i, j)
    theta = np.array([ziggurat(int(h)) for h in h3.ravel()], dtype=np.float64)
    return theta.reshape(shape)


def _mix64_int(z: int) -> int:
    """SplitMix64 finaliser on one Python int."""
    z = ((z ^ (z >> 30)) * MIX1) & MASK64
    z = ((z ^ (z >> 27)) * MIX2) & MASK64
    return z ^ (z >> 31)


def pair_gaussian_scalar(seed: int, step: int, i: int, j: int) -> float:
    """The same theta with h3 from exact Python integers: a check on the NumPy hashes."""
    lo, hi = min(i, j), max(i, j)
    h0 = _mix64_int((seed + GOLDEN) & MASK64)
    h1 = _mix64_int((h0 + step * GOLDEN) & MASK64)
    h2 = _mix64_int((h1 + lo * GOLDEN) & MASK64)
    h3 = _mix64_int((h2 + hi * GOLDEN) & MASK64)
    return ziggurat(h3)


# --------------------------------------------------------------------------- pair forces


@dataclass
class PairTerms:
    """Every interacting pair i < j (0 < r < r_cut) and its force on i due to j."""

    i: NDArray[np.int64]
    j: NDArray[np.int64]
    r_ij: NDArray[np.float64]  # (P, 3) minimum-image x_i - x_j
    f_cons: NDArray[np.float64]  # (P, 3) conservative F^C_ij
    f_dr: NDArray[np.float64]  # (P, 3) dissipative + random F^D_ij + F^R_ij

    def select(self, keep: NDArray[np.bool_]) -> PairTerms:
        """The subset of pairs where ``keep`` is true."""
        return PairTerms(
            self.i[keep], self.j[keep], self.r_ij[keep], self.f_cons[keep], self.f_dr[keep]
        )


def pair_terms(
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    type_index: NDArray[np.int64],
    box_lengths: NDArray[np.float64],
    gamma: NDArray[np.float64],
    sigma: NDArray[np.float64],
    a: NDArray[np.float64],
    r_cut: NDArray[np.float64],
    seed: int,
    step: int,
    dt: float,
    tilt: float = 0.0,
    shear_velocity: float = 0.0,
) -> PairTerms:
    """All pairs i < j inside their cutoff, by brute force over the N(N-1)/2 pairs.

    The lattice is a = (L_x, 0, 0), b = (tilt, L_y, 0), c = (0, 0, L_z); the image of j that
    is n boxes up in y (x_j + n b) moves with n * shear_velocity more along x (Lees–Edwards)."""
    x = np.asarray(positions, np.float64)
    v = np.asarray(velocities, np.float64)
    t = np.asarray(type_index, np.int64)
    box = np.asarray(box_lengths, np.float64)
    i, j = np.triu_indices(x.shape[0], k=1)
    d = x[i] - x[j]
    dv = v[i] - v[j]
    # nearest image of the raw difference in the reduced lattice: along b first, then a, c
    up = np.round(d[:, 1] / box[1])
    d[:, 0] -= up * tilt
    d[:, 1] -= up * box[1]
    dv[:, 0] -= up * shear_velocity
    d[:, 0] -= box[0] * np.round(d[:, 0] / box[0])
    d[:, 2] -= box[2] * np.round(d[:, 2] / box[2])
    r = np.sqrt(np.einsum("pk,pk->p", d, d))
    rc = r_cut[t[i], t[j]]
    inside = (r > 0.0) & (r < rc)
    i, j, d, dv, r, rc = i[inside], j[inside], d[inside], dv[inside], r[inside], rc[inside]
    ti, tj = t[i], t[j]
    e = d / r[:, None]
    w = 1.0 - r / rc
    e_dot_v = np.einsum("pk,pk->p", e, dv)
    theta = pair_gaussian(seed, step, i, j)
    f_c = a[ti, tj] * w
    f_d = -gamma[ti, tj] * w**2 * e_dot_v
    f_r = sigma[ti, tj] * w * theta / math.sqrt(dt)
    return PairTerms(
        i.astype(np.int64), j.astype(np.int64), d, f_c[:, None] * e, (f_d + f_r)[:, None] * e
    )


def same_body(terms: PairTerms, body_index: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Mask of the pairs whose two beads share one non-negative body index."""
    bi, bj = body_index[terms.i], body_index[terms.j]
    return (bi >= 0) & (bi == bj)


def accumulate(terms: PairTerms, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Forces (N, 3) from F^D + F^R (+ on i, - on j) and the (2, 3, 3) pair virials."""
    forces = np.zeros((n, 3))
    np.add.at(forces, terms.i, terms.f_dr)
    np.add.at(forces, terms.j, -terms.f_dr)
    virial = np.stack(
        [
            np.einsum("pa,pb->ab", terms.r_ij, terms.f_cons),
            np.einsum("pa,pb->ab", terms.r_ij, terms.f_dr),
        ]
    )
    return forces, virial


def pair_forces(
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    type_index: NDArray[np.int64],
    body_index: NDArray[np.int64],
    box_lengths: NDArray[np.float64],
    gamma: NDArray[np.float64],
    sigma: NDArray[np.float64],
    a: NDArray[np.float64],
    r_cut: NDArray[np.float64],
    seed: int,
    step: int,
    dt: float,
    tilt: float = 0.0,
    shear_velocity: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Reference (forces, virial) with the kernel's signature; the virial is always returned."""
    terms = pair_terms(
        positions, velocities, type_index, box_lengths, gamma, sigma, a, r_cut, seed, step, dt,
        tilt, shear_velocity,
    )  # fmt: skip
    terms = terms.select(~same_body(terms, np.asarray(body_index, np.int64)))
    return accumulate(terms, len(positions))
