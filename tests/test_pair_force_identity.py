"""How a System's DPD pair force is found (issue 19): through the System object that holds
it, never by memory address, so a force freed with its model cannot be mistaken for another
System's force, and a copy gets its own state or is refused by name."""

import copy
import gc
from pathlib import Path

import numpy as np
import openmm
import pytest

import openmm_dpd as dpd
from openmm_dpd import _native
from openmm_dpd.errors import InputError
from openmm_dpd.forces import PairForce, pair_force_of

PACKAGE = Path(dpd.__file__).parent


def _unrelated_system(n: int) -> openmm.System:
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * 3.0))
    force = openmm.CustomExternalForce("0.5*periodicdistance(x, y, z, 0, 0, 0)")
    for i in range(n):
        force.addParticle(i, [])
    system.addForce(force)
    return system


@pytest.mark.parametrize("route", ["numba", "native"])
def test_a_freed_models_pair_force_is_never_found_in_another_system(route):
    if route == "native" and _native.availability("Reference") is not None:
        pytest.skip(f"no native route: {_native.availability('Reference')}")
    for _ in range(100):
        model = dpd.standard_fluid(box=3.0, seed=1)
        if route == "native":
            model.pair.use_route(model.system, "native")
        n = model.n_particles
        del model
        gc.collect()
        system = _unrelated_system(n)  # its forces may reuse the freed forces' addresses
        assert pair_force_of(system) is None
        script = dpd.DPDVerletIntegrator(system, dt=0.04).pretty_format()
        assert "dpd_step" not in script  # the plain velocity-Verlet script


def test_a_copy_of_a_numba_route_system_is_refused_by_name():
    model = dpd.standard_fluid(box=3.0, seed=1)
    model.pair.use_route(model.system, "numba")
    with pytest.raises(InputError, match=r"numba route .* copy .* build the model again"):
        dpd.DPDVerletIntegrator(copy.deepcopy(model.system), dt=0.04)


def test_a_pair_force_added_by_hand_is_found_through_add_to():
    model = dpd.standard_fluid(box=3.0, seed=1)
    system = _unrelated_system(model.n_particles)
    pair = PairForce(model.params, model.bead_types, seed=1)
    system.addForce(pair.force)
    with pytest.raises(InputError, match=r"pair.add_to\(system\)"):
        pair_force_of(system)
    system.removeForce(system.getNumForces() - 1)  # (this frees pair.force with it)
    added = PairForce(model.params, model.bead_types, seed=1)
    added.add_to(system)
    assert pair_force_of(system)._computation is added._computation


def test_the_package_finds_nothing_by_address_or_by_scanning_the_heap():
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        assert "gc.get_objects" not in text, path
        assert ".this)" not in text and ".this " not in text, path
