"""The compiled DPD pair kernel against the brute-force NumPy reference in ``tests/_naive.py``.

Tolerances.  The kernel wraps positions into the box and sums each bead's pairs in its own
order; the reference takes the minimum image of raw differences and sums in another order.
Both are exact up to round-off, so every comparison allows 1e-12 of the natural round-off
scale of the quantity (stated at each test): 70x or more above the worst error seen.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from openmm_dpd._kernels import pair_forces, pair_gaussian

try:  # tests/ as a package (rootdir on sys.path) or as a plain folder (pytest's rootdir insert)
    from tests import _naive as naive
except ImportError:  # pragma: no cover - depends on how pytest was started
    import _naive as naive

RTOL = 1e-12
DT = 0.01
KT = 1.0
DENSITY = 3.0
INT63 = 2**63 - 1

# ----------------------------------------------------------------------------- systems

# Symmetric (T, T) tables for T = 1, 2, 3 bead types; every r_cut lies in [0.8, 1.2].
TABLES: dict[int, dict[str, list[list[float]]]] = {
    1: {"a": [[25.0]], "gamma": [[4.5]], "r_cut": [[1.0]]},
    2: {
        "a": [[25.0, 40.0], [40.0, 30.0]],
        "gamma": [[4.5, 3.0], [3.0, 6.0]],
        "r_cut": [[1.0, 0.8], [0.8, 1.2]],
    },
    3: {
        "a": [[25.0, 30.0, 50.0], [30.0, 25.0, 35.0], [50.0, 35.0, 20.0]],
        "gamma": [[4.5, 2.0, 6.0], [2.0, 3.0, 4.0], [6.0, 4.0, 5.0]],
        "r_cut": [[1.0, 0.9, 1.2], [0.9, 0.8, 1.1], [1.2, 1.1, 1.05]],
    },
}

BOXES = {
    "x-2.25rc": (2.7, 4.1, 3.6),  # x holds between 2 and 3 cut-offs; z = 3 cells of r_cut_max
    "all-2rc": (2.4, 2.4, 2.4),  # exactly 2 * max(r_cut): the smallest box allowed
    "noncubic": (4.0, 5.3, 9.7),
    "cell-list": (6.0, 7.0, 8.0),  # 1008 beads; 5 x 5 x 6 cells or more
}


@dataclass
class System:
    """One kernel input, with everything but seed/step/dt."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    types: NDArray[np.int64]
    bodies: NDArray[np.int64]
    box: NDArray[np.float64]
    gamma: NDArray[np.float64]
    sigma: NDArray[np.float64]
    a: NDArray[np.float64]
    r_cut: NDArray[np.float64]
    boundary_pairs: list[tuple[int, int]]


def make_system(
    box: tuple[float, float, float], n_types: int, rng_seed: int, n_boundary: int = 12
) -> System:
    """Random beads at DENSITY, plus pairs straddling faces, edges and corners of the box.

    Half the beads are then moved by random whole periodic images (-2..2 boxes per axis), so
    the kernel sees coordinates far outside [0, L).
    """
    rng = np.random.default_rng(rng_seed)
    lengths = np.asarray(box, np.float64)
    n_bulk = round(DENSITY * float(np.prod(lengths)))
    bulk = rng.random((n_bulk, 3)) * lengths
    straddling: list[NDArray[np.float64]] = []
    for k in range(n_boundary):
        across = rng.random(3) < 0.4
        across[k % 3] = True  # at least one axis crosses; some pairs cross two or three
        base = rng.uniform(0.25, 1.0, 3) * (lengths - 0.5)
        base[across] = 0.0
        # Offsets <= 0.2 per axis: separation <= 0.4 * sqrt(3) < 0.8 = min(r_cut).
        u = rng.uniform(-0.2, 0.2, 3)
        v = rng.uniform(-0.2, 0.2, 3)
        u[across] = rng.uniform(0.01, 0.2, across.sum())
        v[across] = rng.uniform(0.01, 0.2, across.sum())
        straddling += [base + u, np.mod(base - v, lengths)]  # one near 0, one near L
    positions = np.concatenate([bulk, np.array(straddling).reshape(-1, 3)])
    n = len(positions)
    moved = rng.random(n) < 0.5
    positions[moved] += rng.integers(-2, 3, (moved.sum(), 3)) * lengths
    tab = {key: np.array(val, np.float64) for key, val in TABLES[n_types].items()}
    return System(
        positions=np.ascontiguousarray(positions),
        velocities=rng.normal(size=(n, 3)),
        types=rng.integers(0, n_types, n).astype(np.int64),
        bodies=np.full(n, -1, np.int64),
        box=lengths,
        gamma=tab["gamma"],
        sigma=np.sqrt(2.0 * tab["gamma"] * KT),
        a=tab["a"],
        r_cut=tab["r_cut"],
        boundary_pairs=[(n_bulk + 2 * k, n_bulk + 2 * k + 1) for k in range(n_boundary)],
    )


def run_kernel(
    s: System, seed: int, step: int, compute_virial: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The kernel on a System."""
    return pair_forces(
        s.positions, s.velocities, s.types, s.bodies, s.box,
        s.gamma, s.sigma, s.a, s.r_cut, seed, step, DT, compute_virial,
    )  # fmt: skip


def reference_terms(s: System, seed: int, step: int) -> naive.PairTerms:
    """All interacting pairs of a System by brute force (bodies not yet applied)."""
    return naive.pair_terms(
        s.positions, s.velocities, s.types, s.box, s.gamma, s.sigma, s.a, s.r_cut, seed, step, DT
    )


def force_scale(terms: naive.PairTerms, n: int) -> float:
    """max over beads of sum_j |F_ij|: the size round-off in a bead's force sum scales with."""
    mag = np.linalg.norm(terms.f_dr, axis=1)
    per_bead = np.bincount(terms.i, mag, minlength=n) + np.bincount(terms.j, mag, minlength=n)
    return float(per_bead.max())


def assert_forces_close(got: NDArray[np.float64], want: NDArray[np.float64], scale: float) -> None:
    """Absolute agreement to RTOL * scale in every component."""
    assert np.all(np.isfinite(got))
    err = np.abs(got - want)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= RTOL * scale, (
        f"bead {worst[0]} axis {worst[1]}: kernel {got[worst]!r}, reference {want[worst]!r}, "
        f"|diff| {err.max():.3e} > {RTOL:g} * force scale {scale:.3e}"
    )


def assert_virials_close(got: NDArray[np.float64], want: NDArray[np.float64]) -> None:
    """Each (3, 3) part to RTOL times the largest |component| of that part of the reference."""
    assert got.shape == (2, 3, 3)
    assert got.dtype == np.float64
    for part, name in enumerate(("conservative", "dissipative+random")):
        scale = np.abs(want[part]).max()
        err = np.abs(got[part] - want[part]).max()
        assert err <= RTOL * scale, (
            f"{name} virial: kernel\n{got[part]}\nreference\n{want[part]}\n"
            f"max |diff| {err:.3e} > {RTOL:g} * {scale:.3e}"
        )


CASES = [
    pytest.param((k, box, n_types), id=f"{name}-{n_types}types")
    for k, (name, box, n_types) in enumerate(
        (name, box, n_types) for name, box in BOXES.items() for n_types in (1, 2, 3)
    )
]
SEED_STEPS = [(0, 0), (12345, 1), (INT63, INT63), (2**62 + 7, 10**12 + 3)]


@pytest.fixture(scope="module", params=CASES)
def case(request: pytest.FixtureRequest) -> tuple[System, int, int]:
    """A random system with its (seed, step), built once per module."""
    k, box, n_types = request.param
    seed, step = SEED_STEPS[k % len(SEED_STEPS)]
    return make_system(box, n_types, rng_seed=100 + k), seed, step


# ----------------------------------------------------------------------------- forces, virials


def test_forces_match_reference(case: tuple[System, int, int]) -> None:
    """Forces equal the O(N^2) reference to 1e-12 of max_i sum_j |F_ij| (absolute)."""
    s, seed, step = case
    terms = reference_terms(s, seed, step)
    found = set(zip(terms.i.tolist(), terms.j.tolist(), strict=True))
    assert all(p in found for p in s.boundary_pairs), "test setup: straddling pair not in range"
    want, _ = naive.accumulate(terms, len(s.positions))
    got, virial = run_kernel(s, seed, step, compute_virial=False)
    assert virial is None
    assert got.shape == (len(s.positions), 3)
    assert got.dtype == np.float64
    assert_forces_close(got, want, force_scale(terms, len(s.positions)))


def test_virials_match_reference(case: tuple[System, int, int]) -> None:
    """Both virials equal the reference to 1e-12 of their largest reference component."""
    s, seed, step = case
    terms = reference_terms(s, seed, step)
    _, want = naive.accumulate(terms, len(s.positions))
    forces, got = run_kernel(s, seed, step, compute_virial=True)
    assert got is not None
    assert_virials_close(got, want)
    # The virial flag changes nothing about the forces.
    assert np.array_equal(forces, run_kernel(s, seed, step, compute_virial=False)[0])


def test_conservative_forces_join_on_request(case: tuple[System, int, int]) -> None:
    """With ``conservative`` the kernel adds a w e: the reference's F^C + F^D + F^R."""
    s, seed, step = case
    terms = reference_terms(s, seed, step)
    n = len(s.positions)
    want, _ = naive.accumulate(terms, n)
    np.add.at(want, terms.i, terms.f_cons)
    np.add.at(want, terms.j, -terms.f_cons)
    got, _ = pair_forces(
        s.positions, s.velocities, s.types, s.bodies, s.box,
        s.gamma, s.sigma, s.a, s.r_cut, seed, step, DT, False, True,
    )  # fmt: skip
    scale = force_scale(terms, n) + np.abs(terms.f_cons).sum(axis=1).max()
    assert_forces_close(got, want, scale)


def test_total_force_vanishes(case: tuple[System, int, int]) -> None:
    """Pair forces cancel: |sum_i F_i| <= 1e-12 * N * max_i |F_i| per component.

    Each F_ij enters bead i and bead j with opposite signs, so only the round-off of N sums
    remains, each at most ~N_pairs * eps * max|F_i|; 1e-12 * N is far above that.
    """
    s, seed, step = case
    forces, _ = run_kernel(s, seed, step)
    total = forces.sum(axis=0)
    bound = 1e-12 * len(forces) * np.abs(forces).max()
    assert np.all(np.abs(total) <= bound), f"sum of forces {total}, bound {bound:.3e}"


def test_same_body_pairs_skipped() -> None:
    """Beads sharing a body index >= 0 do not interact; different bodies and -1 beads do."""
    s = make_system(BOXES["noncubic"], 3, rng_seed=7)
    seed, step = 99, 5
    terms = reference_terms(s, seed, step)
    rng = np.random.default_rng(8)
    bodies = np.full(len(s.positions), -1, np.int64)
    # Bodies are grown from interacting pairs, so many same-body pairs lie within r_cut.
    for p in rng.permutation(len(terms.i))[:120]:
        i, j = int(terms.i[p]), int(terms.j[p])
        if bodies[i] < 0 and bodies[j] < 0:
            bodies[i] = bodies[j] = int(rng.integers(0, 30))  # ids repeat: bodies merge
        elif bodies[i] < 0:
            bodies[i] = bodies[j]
        elif bodies[j] < 0:
            bodies[j] = bodies[i]
    s = replace(s, bodies=bodies)
    skipped = naive.same_body(terms, bodies)
    assert 40 < skipped.sum() < len(skipped) - 1000, "test setup: too few/many body pairs"
    kept = terms.select(~skipped)
    want_f, want_w = naive.accumulate(kept, len(bodies))
    got_f, got_w = run_kernel(s, seed, step)
    assert got_w is not None
    assert_forces_close(got_f, want_f, force_scale(terms, len(bodies)))
    assert_virials_close(got_w, want_w)
    # The reference's own body handling agrees with removing the pairs by hand.
    ref_f, _ = naive.pair_forces(
        s.positions, s.velocities, s.types, bodies, s.box,
        s.gamma, s.sigma, s.a, s.r_cut, seed, step, DT,
    )  # fmt: skip
    assert np.array_equal(ref_f, want_f)


def test_isolated_body_feels_nothing() -> None:
    """Two close beads alone in the box: zero force and virial as one body, nonzero as two."""
    s = make_system((3.0, 3.0, 3.0), 2, rng_seed=1, n_boundary=0)
    s = replace(
        s,
        positions=np.array([[0.1, 2.9, 1.5], [2.95, 0.2, 1.4]]),  # across the x and y faces
        velocities=np.array([[1.0, -0.5, 0.2], [-0.3, 0.4, 0.0]]),
        types=np.array([0, 1], np.int64),
        bodies=np.array([4, 4], np.int64),
    )
    forces, virial = run_kernel(s, 3, 4)
    assert virial is not None
    assert np.array_equal(forces, np.zeros((2, 3)))
    assert np.array_equal(virial, np.zeros((2, 3, 3)))
    for bodies in ([4, 5], [-1, -1], [-1, 4]):
        forces, virial = run_kernel(replace(s, bodies=np.array(bodies, np.int64)), 3, 4)
        assert virial is not None
        want_f, want_w = naive.accumulate(reference_terms(s, 3, 4), 2)
        assert np.abs(forces[0]).max() > 0.1
        assert_forces_close(forces, want_f, np.abs(want_f).max())
        assert_virials_close(virial, want_w)


def test_coincident_beads_add_nothing() -> None:
    """Beads at identical positions (r = 0) give finite forces, as if that pair were absent."""
    s = make_system(BOXES["x-2.25rc"], 2, rng_seed=3)
    positions = s.positions.copy()
    positions[5] = positions[11]  # a pair at r = 0 ...
    positions[20] = positions[30] = positions[40]  # ... and a triple
    s = replace(s, positions=positions)
    terms = reference_terms(s, 17, 2)
    pairs = set(zip(terms.i.tolist(), terms.j.tolist(), strict=True))
    assert not {(5, 11), (20, 30), (20, 40), (30, 40)} & pairs  # the reference drops r = 0
    assert {5, 11, 20, 30, 40} <= set(terms.i.tolist()) | set(terms.j.tolist())
    want_f, want_w = naive.accumulate(terms, len(positions))
    got_f, got_w = run_kernel(s, 17, 2)
    assert got_w is not None
    assert np.all(np.isfinite(got_w))
    assert_forces_close(got_f, want_f, force_scale(terms, len(positions)))
    assert_virials_close(got_w, want_w)


def test_coordinates_on_box_edges() -> None:
    """Coordinates at 0, -0, tiny negatives, L and whole multiples of L wrap correctly."""
    s = make_system(BOXES["x-2.25rc"], 2, rng_seed=5)
    positions = s.positions.copy()
    for d, length in enumerate(s.box):
        edge = [
            0.0, -0.0, -1e-17, -5e-324, np.nextafter(0.0, -1.0), length, -length, 2.0 * length,
            np.nextafter(length, 0.0), np.nextafter(length, 2 * length), 3.0 * length - 1e-16,
        ]  # fmt: skip
        rows = np.arange(len(edge)) + 15 * d
        positions[rows, d] = edge
    s = replace(s, positions=positions)
    terms = reference_terms(s, 8, 9)
    want_f, want_w = naive.accumulate(terms, len(positions))
    got_f, got_w = run_kernel(s, 8, 9)
    assert got_w is not None
    assert_forces_close(got_f, want_f, force_scale(terms, len(positions)))
    assert_virials_close(got_w, want_w)


def test_deterministic_and_step_dependent() -> None:
    """The same call repeats bit for bit; step and seed move only the random force."""
    s = make_system(BOXES["cell-list"], 2, rng_seed=11)
    before = replace(s, positions=s.positions.copy(), velocities=s.velocities.copy())
    f1, w1 = run_kernel(s, 5, 1000)
    assert np.array_equal(s.positions, before.positions)  # inputs are left alone
    assert np.array_equal(s.velocities, before.velocities)
    f2, w2 = run_kernel(s, 5, 1000)
    assert w1 is not None
    assert w2 is not None
    assert np.array_equal(f1, f2)
    assert np.array_equal(w1, w2)
    scale = np.abs(f1).max()
    for seed, step in ((5, 1001), (6, 1000)):
        f3, w3 = run_kernel(s, seed, step)
        assert w3 is not None
        assert np.abs(f3 - f1).max() > 0.1 * scale  # fresh noise on every pair
        assert np.array_equal(w3[0], w1[0])  # the conservative virial has no noise
    quiet = replace(s, sigma=np.zeros_like(s.sigma))  # dissipative force only
    assert np.array_equal(run_kernel(quiet, 5, 1000)[0], run_kernel(quiet, 6, 1001)[0])


# ----------------------------------------------------------------------------- pair noise

# 1 ulp of a float64 in [4, 8) is 8.9e-16; NumPy's SIMD log/cos may differ from libm's by an ulp.
THETA_TOL = 1e-15


def _theta_close(got: NDArray[np.float64], want: NDArray[np.float64]) -> None:
    """|got - want| <= 1e-15 * max(1, |want|)."""
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= THETA_TOL, f"max scaled |diff| {err.max():.3e}"


@pytest.mark.parametrize(
    ("seed", "step"),
    [(0, 0), (1, 0), (0, 1), (42, 7), (2**32 + 1, 2**40), (INT63, 0), (0, INT63), (INT63, INT63)],
)
def test_pair_gaussian_matches_reference(seed: int, step: int) -> None:
    """Kernel theta equals the NumPy reference (to an ulp) and the libm one (bit for bit)."""
    rng = np.random.default_rng(seed % 1000 + step % 1000)
    i = np.concatenate([np.arange(200), rng.integers(0, 10**6, 2000), rng.integers(0, INT63, 300)])
    j = np.concatenate([np.arange(200)[::-1], rng.integers(0, 10**6, 2000), i[-300:][::-1]])
    got = pair_gaussian(seed, step, i, j)
    assert got.shape == i.shape
    assert got.dtype == np.float64
    _theta_close(got, naive.pair_gaussian(seed, step, i, j))
    for k in range(0, len(i), 25):
        want = naive.pair_gaussian_scalar(seed, step, int(i[k]), int(j[k]))
        assert got[k] == want, f"theta({seed}, {step}, {i[k]}, {j[k]}): {got[k]!r} != {want!r}"
    assert np.array_equal(pair_gaussian(seed, step, j, i), got)  # symmetric, exactly


def test_pair_gaussian_scalars_and_broadcast() -> None:
    """Python ints give a float; arrays broadcast like NumPy."""
    theta = pair_gaussian(3, 4, 5, 6)
    assert isinstance(theta, float)
    assert theta == naive.pair_gaussian_scalar(3, 4, 5, 6)
    i = np.arange(5, dtype=np.int64)[:, None]
    j = np.arange(10, 14, dtype=np.int64)[None, :]
    grid = pair_gaussian(3, 4, i, j)
    assert grid.shape == (5, 4)
    _theta_close(grid, naive.pair_gaussian(3, 4, i, j))
    assert pair_gaussian(3, 4, 2, j).shape == (1, 4)


def test_reference_rng_is_splitmix64() -> None:
    """Self-check of the reference: h0 for seed 0 is SplitMix64's first output from state 0."""
    h0 = naive.mix64(np.array([naive.GOLDEN], np.uint64))
    assert int(h0[0]) == 0xE220A8397B1DCDAF
    i = np.arange(300)
    vec = naive.pair_gaussian(INT63, 12, i, 2 * i + 1)
    ref = np.array([naive.pair_gaussian_scalar(INT63, 12, k, 2 * k + 1) for k in range(300)])
    _theta_close(vec, ref)


def test_pair_gaussian_statistics() -> None:
    """10^6 draws over 100 steps x 100 x 100 pairs look like independent N(0, 1).

    For n independent N(0, 1) draws: the sample mean has standard error 1/sqrt(n); the sample
    variance sqrt(2/(n-1)); the sample fourth moment sqrt((E x^8 - 3^2)/n) = sqrt(96/n); the
    fraction below q, sqrt(p(1-p)/n) with p = Phi(q).  A lag correlation is tested as the mean
    of products x_k y_k: each product has mean 0 and variance 1, and distinct products are
    uncorrelated even when they share a factor (E[x y x z] = E[x^2] E[y] E[z] = 0), so that
    mean has standard error exactly 1/sqrt(n_products).  Every check allows 5 standard errors;
    all inputs are fixed, so the test is deterministic (a correct generator fails one of these
    25 checks with probability ~1e-5).
    """
    seed, steps = 20240917, np.arange(100)
    lo = np.arange(100, dtype=np.int64)[:, None]
    hi = np.arange(100, 200, dtype=np.int64)[None, :]
    x = np.stack([pair_gaussian(seed, int(t), lo, hi) for t in steps])  # x[step, i, j]
    n = x.size
    assert n == 10**6

    def within(value: float, expected: float, stderr: float, what: str) -> None:
        assert abs(value - expected) <= 5.0 * stderr, (
            f"{what}: {value:.6f}, expected {expected} +- 5 * {stderr:.2e}"
        )

    within(float(x.mean()), 0.0, 1.0 / math.sqrt(n), "mean")
    within(float(x.var(ddof=1)), 1.0, math.sqrt(2.0 / (n - 1)), "variance")
    within(float(np.mean(x**4)), 3.0, math.sqrt(96.0 / n), "fourth moment")
    for q in np.arange(-4.0, 4.01, 0.5):  # the tails beyond 3.44 come from the ziggurat's tail
        q = float(q)
        p = 0.5 * math.erfc(-q / math.sqrt(2.0))
        within(float(np.mean(x < q)), p, math.sqrt(p * (1.0 - p) / n), f"P(theta < {q})")

    def lag(u: NDArray[np.float64], v: NDArray[np.float64], what: str) -> None:
        within(float(np.mean(u * v)), 0.0, 1.0 / math.sqrt(u.size), what)

    lag(x[1:], x[:-1], "same pair, consecutive steps")
    lag(x[:, :, 1:], x[:, :, :-1], "pairs (i, j) and (i, j + 1)")
    lag(x[:, 1:, :], x[:, :-1, :], "pairs (i, j) and (i + 1, j)")
    lag(x[:, 1:, :-1], x[:, :-1, 1:], "pairs (i, j) and (i + 1, j - 1)")
    lag(x[:10], np.stack([pair_gaussian(seed + 1, int(t), lo, hi) for t in steps[:10]]), "seeds")


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, INT63),
    step=st.integers(0, INT63),
    i=st.integers(0, INT63),
    j=st.integers(0, INT63),
)
def test_pair_gaussian_symmetric(seed: int, step: int, i: int, j: int) -> None:
    """theta(s, t, i, j) == theta(s, t, j, i), and both match the reference."""
    theta = pair_gaussian(seed, step, i, j)
    assert theta == pair_gaussian(seed, step, j, i)
    assert abs(theta - naive.pair_gaussian_scalar(seed, step, i, j)) <= THETA_TOL * max(
        1.0, abs(theta)
    )


def test_virials_do_not_depend_on_the_fused_mode(case: tuple[System, int, int]) -> None:
    """virial[0] is the conservative, virial[1] the dissipative + random part, fused or not."""
    s, seed, step = case
    args = (s.positions, s.velocities, s.types, s.bodies, s.box, s.gamma, s.sigma, s.a,
            s.r_cut, seed, step, DT, True)  # fmt: skip
    _, split = pair_forces(*args, False)
    _, fused = pair_forces(*args, True)
    np.testing.assert_allclose(fused, split, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- sheared boxes

# (box, tilt as a fraction of L_x): tilts at, inside and beyond-by-a-flip of |b_x| <= L_x/2
SHEARED = [
    pytest.param((6.0, 7.0, 8.0), 0.3, id="cell-list-tilt+0.3"),
    pytest.param((6.0, 7.0, 8.0), -0.5, id="cell-list-tilt-0.5"),
    pytest.param((4.0, 3.6, 2.7), 0.5, id="small-tilt+0.5"),  # x: 3 cells at tilt 0, 2 at 0.5
    pytest.param((9.3, 4.1, 5.0), 0.17, id="wide-tilt+0.17"),
]


def sheared_system(box, tilt_fraction: float, seed: int) -> tuple[System, float, float]:
    """A random system in the sheared lattice: half its beads moved by random lattice
    vectors n_x a + n_y b + n_z c, each with its velocity moved by n_y γ̇ L_y (the same
    physical bead seen in another image), and a shear velocity γ̇ L_y with γ̇ = 0.7."""
    s = make_system(box, 3, rng_seed=seed, n_boundary=0)
    rng = np.random.default_rng(seed + 1)
    lengths = np.asarray(box)
    tilt = tilt_fraction * lengths[0]
    shear_velocity = 0.7 * lengths[1]
    positions = rng.random((len(s.positions), 3)) * lengths
    velocities = s.velocities.copy()
    moved = rng.random(len(positions)) < 0.5
    images = rng.integers(-2, 3, (moved.sum(), 3))
    lattice = np.array([[lengths[0], 0, 0], [tilt, lengths[1], 0], [0, 0, lengths[2]]])
    positions[moved] += images @ lattice
    velocities[moved, 0] += images[:, 1] * shear_velocity
    return replace(s, positions=positions, velocities=velocities), tilt, shear_velocity


def sheared_kernel(
    s: System,
    x,
    v,
    seed: int,
    step: int,
    tilt: float,
    shear_velocity: float,
    *,
    virial: bool = False,
    fused: bool = False,
    sigma=None,
):
    """The kernel on a System's tables at positions x and velocities v in a sheared box."""
    sigma = s.sigma if sigma is None else sigma
    return pair_forces(
        x,
        v,
        s.types,
        s.bodies,
        s.box,
        s.gamma,
        sigma,
        s.a,
        s.r_cut,
        seed,
        step,
        DT,
        virial,
        fused,
        tilt,
        shear_velocity,
    )


def sheared_reference(
    s: System, x, v, seed: int, step: int, tilt: float, shear_velocity: float, sigma=None
) -> naive.PairTerms:
    """The O(N^2) reference's pairs of the same."""
    sigma = s.sigma if sigma is None else sigma
    return naive.pair_terms(
        x, v, s.types, s.box, s.gamma, sigma, s.a, s.r_cut, seed, step, DT, tilt, shear_velocity
    )


@pytest.mark.parametrize(("box", "tilt_fraction"), SHEARED)
def test_sheared_box_matches_reference(box, tilt_fraction) -> None:
    """Lees–Edwards: forces and virials in a tilted lattice with the image velocity offset
    equal the O(N^2) reference (1e-12 of the natural scales, as above), fused or not."""
    s, tilt, shear = sheared_system(box, tilt_fraction, seed=7)
    x, v, n = s.positions, s.velocities, len(s.positions)
    terms = sheared_reference(s, x, v, 2024, 5, tilt, shear)
    want, want_virial = naive.accumulate(terms, n)
    got, virial = sheared_kernel(s, x, v, 2024, 5, tilt, shear, virial=True)
    assert_forces_close(got, want, force_scale(terms, n))
    assert_virials_close(virial, want_virial)
    fused, _ = sheared_kernel(s, x, v, 2024, 5, tilt, shear, fused=True)
    np.add.at(want, terms.i, terms.f_cons)
    np.add.at(want, terms.j, -terms.f_cons)
    assert_forces_close(fused, want, force_scale(terms, n) + np.abs(terms.f_cons).sum(1).max())


def test_sheared_forces_do_not_depend_on_the_image_a_bead_is_seen_in() -> None:
    """Folding every bead back into the box (positions by the lattice, x-velocities by
    -n_y γ̇ L_y) leaves the forces as they were: the kernel folds them the same way."""
    s, tilt, shear = sheared_system((6.0, 7.0, 8.0), 0.4, seed=11)
    lengths = s.box
    up = np.floor(s.positions[:, 1] / lengths[1])
    folded = s.positions - up[:, None] * np.array([tilt, lengths[1], 0.0])
    folded[:, 0] -= lengths[0] * np.floor(folded[:, 0] / lengths[0])
    folded[:, 2] -= lengths[2] * np.floor(folded[:, 2] / lengths[2])
    remapped = s.velocities.copy()
    remapped[:, 0] -= up * shear
    moved, _ = sheared_kernel(s, s.positions, s.velocities, 3, 9, tilt, shear)
    home, _ = sheared_kernel(s, folded, remapped, 3, 9, tilt, shear)
    terms = sheared_reference(s, folded, remapped, 3, 9, tilt, shear)
    assert_forces_close(moved, home, force_scale(terms, len(folded)))


def test_shear_velocity_alone_changes_only_pairs_across_the_sliding_face() -> None:
    """With γ̇ L_y switched on in a tilted box, only pairs whose nearest image crosses the
    y face change their dissipative force, by γ w² (e_x ∙ γ̇ L_y) e per pair."""
    s, tilt, shear = sheared_system((6.0, 7.0, 8.0), 0.25, seed=5)
    x, v, quiet = s.positions, s.velocities, np.zeros_like(s.sigma)
    still, _ = sheared_kernel(s, x, v, 1, 1, tilt, 0.0, sigma=quiet)
    sliding, _ = sheared_kernel(s, x, v, 1, 1, tilt, shear, sigma=quiet)
    crossing = sheared_reference(s, x, v, 1, 1, tilt, 0.0, sigma=quiet)
    raw_up = np.round((x[crossing.i, 1] - x[crossing.j, 1]) / s.box[1])
    assert np.any(raw_up != 0), "test setup: no pair crosses the sliding face"
    r = np.linalg.norm(crossing.r_ij, axis=1)
    e = crossing.r_ij / r[:, None]
    rc = s.r_cut[s.types[crossing.i], s.types[crossing.j]]
    w = 1.0 - r / rc
    gamma = s.gamma[s.types[crossing.i], s.types[crossing.j]]
    change = (gamma * w**2 * e[:, 0] * raw_up * shear)[:, None] * e
    want = np.zeros_like(still)
    np.add.at(want, crossing.i, change)
    np.add.at(want, crossing.j, -change)
    assert_forces_close(sliding - still, want, force_scale(crossing, len(still)))


def test_a_box_too_thin_to_shear_is_refused() -> None:
    s, tilt, shear = sheared_system((6.0, 2.5, 8.0), 0.2, seed=3)
    with pytest.raises(ValueError, match=r"sheared box needs L_y >= 3 r_cut"):
        sheared_kernel(s, s.positions, s.velocities, 1, 1, tilt, shear)


def test_importing_the_package_sets_nothing_in_the_environment():
    # the OpenMP spin bound is the numba route's, set at its first parallel call only
    import subprocess
    import sys

    code = (
        "import os, numpy as np, openmm_dpd\n"
        "from openmm_dpd import _kernels\n"
        "print('GOMP_SPINCOUNT' in os.environ)\n"
        "x = np.random.default_rng(1).random((50, 3)) * 3.0\n"
        "t = np.zeros((1, 1))\n"
        "_kernels.pair_forces(x, np.zeros_like(x), np.zeros(50, np.int64),\n"
        "    np.full(50, -1, np.int64), np.full(3, 3.0), t + 4.5, t + 3.0, t + 25.0,\n"
        "    t + 1.0, 1, 1, 0.04)\n"
        "print(os.environ.get('GOMP_SPINCOUNT'))\n"
    )
    environment = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=environment, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["False", "20000"]
