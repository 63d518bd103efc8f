"""The conservative force: every expression path equals the DPD formula a_ij w(r) e."""

import numpy as np
import openmm
import pytest

from openmm_dpd import DPDParameters, conservative_force
from openmm_dpd.rigid import FRAME_TYPE


def _params(n_types):
    params = DPDParameters()
    names = "ABCDEF"[:n_types]
    for k, name in enumerate(names):
        params.add_type(name, mass=1.0 + k)
    rng = np.random.default_rng(n_types)
    for i, first in enumerate(names):
        for second in names[i:]:
            params[first, second] = dict(
                a=float(rng.uniform(10, 60)), gamma=4.5, r_cut=float(rng.uniform(0.8, 1.2))
            )
    return params, list(names)


def _reference_forces(params, types, x, box, body_of=None):
    forces = np.zeros_like(x)
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            if FRAME_TYPE in (types[i], types[j]):
                continue
            if body_of is not None and body_of[i] >= 0 and body_of[i] == body_of[j]:
                continue
            pair = params[types[i], types[j]]
            d = x[i] - x[j]
            d -= box * np.round(d / box)
            r = np.linalg.norm(d)
            if 0 < r < pair.r_cut:
                f = pair.a * (1 - r / pair.r_cut) * d / r
                forces[i] += f
                forces[j] -= f
    return forces


@pytest.mark.parametrize("bodies", [False, True], ids=["free", "bodies"])
@pytest.mark.parametrize(
    "n_types, frames",
    [(1, False), (1, True), (2, False), (3, True), (4, False), (6, True)],
    ids=["one", "one+frames", "two", "three+frames", "four", "six-tables+frames"],
)
def test_conservative_force_matches_the_formula(n_types, frames, bodies):
    params, names = _params(n_types)
    rng = np.random.default_rng(10 + n_types)
    n = 120
    types = list(rng.choice(names, n))
    if frames:
        types[::7] = [FRAME_TYPE] * len(types[::7])
    box = np.array([4.0, 4.5, 5.0])
    x = rng.random((n, 3)) * box
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*np.diag(box))
    # pairs inside one rigid body carry no conservative force
    body_of = rng.integers(-1, 4, n) if bodies else None
    system.addForce(conservative_force(params, types, body_of=body_of))
    context = openmm.Context(
        system, openmm.VerletIntegrator(0.01), openmm.Platform.getPlatformByName("Reference")
    )
    context.setPositions(x)
    got = context.getState(getForces=True).getForces(asNumpy=True)._value
    expected = _reference_forces(params, types, x, box, body_of)
    assert np.max(np.abs(got - expected)) < 1e-10 * np.max(np.abs(expected))
