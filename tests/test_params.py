"""The parameter layer (types, pair tables, units) and bad input everywhere it enters.

Every bad input gets its own test, and each asserts that the message *names* the problem
(the offending parameter, type or value), not just that something raised.  All of it is
construction only: no test here runs more than a handful of steps.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import openmm
import pytest
from openmm import unit

from openmm_dpd import (
    DPDParameters,
    DPDVerletIntegrator,
    PairForce,
    PairParameters,
    build_system,
    create_simulation,
    kelvin,
    standard_fluid,
    to_reduced,
)
from openmm_dpd.errors import UnitsWarning

R_KJ_PER_MOL_K = 8.31446261815324e-3  # CODATA 2018 molar gas constant, kJ/(mol K)


def two_types(**pair) -> DPDParameters:
    """Types A and B (mass 1); A-A set from ``pair`` when given."""
    params = DPDParameters(kT=1.0)
    params.add_type("A", mass=1.0)
    params.add_type("B", mass=1.0)
    if pair:
        params["A", "A"] = pair
    return params


def full_params() -> DPDParameters:
    params = two_types(a=25.0, gamma=4.5)
    params["A", "B"] = dict(a=40.0, gamma=3.0, r_cut=0.8)
    params["B", "B"] = dict(a=30.0, gamma=6.0, r_cut=1.2)
    return params


@pytest.fixture(scope="module")
def small_fluid():
    """81 standard-fluid beads in a 3^3 box (the smallest sensible box is 2 r_c)."""
    return standard_fluid(box=3.0, seed=1)


# ------------------------------------------------------------------ bad pair parameters


def bad(id, exc, match, **values):
    return pytest.param(values, exc, match, id=id)


BAD_PAIRS = [
    bad("gamma<0", ValueError, r"gamma = -1\.0 is negative", a=25.0, gamma=-1.0),
    bad("a<0", ValueError, r"repulsion a = -25\.0 is negative", a=-25.0, gamma=4.5),
    bad("r_cut=0", ValueError, r"r_cut = 0\.0 must be > 0", a=25.0, gamma=4.5, r_cut=0.0),
    bad("r_cut<0", ValueError, r"r_cut = -1\.0 must be > 0", a=25.0, gamma=4.5, r_cut=-1.0),
    bad("a=nan", ValueError, r"must be finite.*nan", a=math.nan, gamma=4.5),
    bad("a=inf", ValueError, r"must be finite.*inf", a=math.inf, gamma=4.5),
    bad("gamma=nan", ValueError, r"must be finite.*nan", a=25.0, gamma=math.nan),
    bad("r_cut=inf", ValueError, r"must be finite", a=25.0, gamma=4.5, r_cut=math.inf),
    bad("unknown-key", KeyError, r"unknown parameter.*sigma", a=25.0, gamma=4.5, sigma=3.0),
    bad("misspelt-key", KeyError, r"unknown parameter.*'rc'", a=25.0, gamma=4.5, rc=1.0),
    bad("missing-a", KeyError, r"missing parameter\(s\) \['a'\]", gamma=4.5),
    bad("missing-gamma", KeyError, r"missing parameter\(s\) \['gamma'\]", a=25.0),
    bad("gamma-wrong-unit", TypeError, r"friction", a=25.0, gamma=1.0 * unit.nanometer),
    bad("r_cut-wrong-unit", TypeError, r"length", a=25, gamma=4.5, r_cut=1.0 * unit.picosecond),
]


@pytest.mark.parametrize(("values", "exc", "match"), BAD_PAIRS)
def test_bad_pair_parameters_are_named(values, exc, match):
    params = two_types()
    with pytest.raises(exc, match=match):
        params["A", "A"] = values
    # nothing half-set is left behind
    with pytest.raises(KeyError, match="no parameters"):
        params["A", "A"]


def test_bad_pair_message_names_the_pair():
    params = two_types()
    with pytest.raises(ValueError, match=r"pair \('A', 'B'\).*gamma"):
        params.set_pair("B", "A", a=25.0, gamma=-4.5)


@pytest.mark.parametrize(
    "pair",
    [
        pytest.param(("A", "X"), id="second-unknown"),
        pytest.param(("X", "A"), id="first-unknown"),
        pytest.param(("X", "X"), id="both-unknown"),
    ],
)
def test_unknown_type_in_pair_key(pair):
    params = two_types()
    with pytest.raises(KeyError, match=r"unknown bead type 'X'.*declared: 'A', 'B'"):
        params[pair] = dict(a=25.0, gamma=4.5)
    with pytest.raises(KeyError, match=r"unknown bead type 'X'"):
        params[pair]


@pytest.mark.parametrize(
    "key",
    [pytest.param(("A",), id="one-name"), pytest.param(("A", "A", "A"), id="three-names")],
)
def test_pair_key_must_be_two_names(key):
    with pytest.raises(KeyError, match="two bead type names"):
        two_types()[key] = dict(a=25.0, gamma=4.5)


# ------------------------------------------------------------------ bad types, masses, kT


def test_duplicate_type():
    params = two_types()
    with pytest.raises(ValueError, match=r"bead type 'A' is already declared"):
        params.add_type("A", mass=2.0)
    assert params.mass("A") == 1.0


@pytest.mark.parametrize(
    "mass",
    [
        pytest.param(0.0, id="zero"),
        pytest.param(-1.0, id="negative"),
        pytest.param(math.nan, id="nan"),
        pytest.param(math.inf, id="inf"),
    ],
)
def test_bad_mass(mass):
    params = DPDParameters()
    with pytest.raises(ValueError, match=r"bead type 'W': mass = .* must be > 0"):
        params.add_type("W", mass=mass)
    assert params.type_names == ()


def test_bad_mass_in_constructor():
    with pytest.raises(ValueError, match=r"bead type 'B': mass = 0\.0 must be > 0"):
        DPDParameters(types={"A": 1.0, "B": 0.0})


def test_mass_of_wrong_dimension():
    with pytest.raises(TypeError, match="mass"):
        DPDParameters().add_type("W", mass=1.0 * unit.nanometer)


@pytest.mark.parametrize("name", [pytest.param("", id="empty"), pytest.param(3, id="not-a-string")])
def test_bad_type_name(name):
    with pytest.raises(ValueError, match="non-empty strings"):
        DPDParameters().add_type(name)


@pytest.mark.parametrize(
    "kT",
    [
        pytest.param(-1.0, id="negative"),
        pytest.param(-1.0 * unit.kelvin, id="negative-kelvin"),
        pytest.param(math.nan, id="nan"),
        pytest.param(math.inf, id="inf"),
    ],
)
def test_bad_kT(kT):
    with pytest.raises(ValueError, match=r"kT = .* must be finite and >= 0"):
        DPDParameters(kT=kT)


def test_bad_kT_setter_keeps_old_value():
    params = DPDParameters(kT=1.0)
    with pytest.raises(ValueError, match="kT"):
        params.kT = -0.5
    assert params.kT == 1.0


def test_kT_of_wrong_dimension():
    with pytest.raises(TypeError, match=r"energy.*got 1(\.0)? nm"):
        DPDParameters(kT=1.0 * unit.nanometer)


# ------------------------------------------------------------------ bad systems


def test_unknown_type_in_build_system():
    params = two_types(a=25.0, gamma=4.5)
    with pytest.raises(KeyError, match=r"unknown bead type 'C'"):
        build_system(params, ["A", "C", "A"], 3.0, seed=1)


def test_used_pair_without_parameters():
    params = two_types(a=25.0, gamma=4.5)  # B declared, but A-B and B-B never set
    with pytest.raises(KeyError, match=r"type pair \('A', 'B'\) has no parameters"):
        build_system(params, ["A", "B"], 3.0, seed=1)


def test_unused_type_needs_no_parameters():
    params = two_types(a=25.0, gamma=4.5)
    model = build_system(params, ["A"] * 10, 3.0, seed=1)
    assert model.n_particles == 10


def test_empty_system():
    with pytest.raises(ValueError, match="at least one bead"):
        build_system(two_types(a=25.0, gamma=4.5), [], 3.0, seed=1)


@pytest.mark.parametrize(
    ("box", "r_cut"),
    [
        pytest.param(1.5, 1.0, id="cubic-1.5-rc1"),
        pytest.param((3.0, 3.0, 1.5), 1.0, id="one-edge-short"),
        pytest.param(2.3, 1.2, id="just-under-2rc"),
    ],
)
def test_box_smaller_than_two_cutoffs(box, r_cut):
    params = two_types(a=25.0, gamma=4.5, r_cut=r_cut)
    with pytest.raises(ValueError, match=r"smaller than 2 r_cut"):
        build_system(params, ["A"] * 4, box, seed=1)


def test_box_set_by_largest_used_cutoff():
    params = full_params()  # B-B has r_cut 1.2
    build_system(params, ["A"] * 4, 2.0, seed=1)  # only A-A (r_cut 1) used: 2.0 is enough
    with pytest.raises(ValueError, match=r"smaller than 2 r_cut = 2\.4"):
        build_system(params, ["A", "B"], 2.0, seed=1)


@pytest.mark.parametrize(
    "box",
    [
        pytest.param(0.0, id="zero"),
        pytest.param(-3.0, id="negative"),
        pytest.param(math.nan, id="nan"),
        pytest.param(math.inf, id="inf"),
    ],
)
def test_bad_box_lengths(box):
    with pytest.raises(ValueError, match=r"box lengths .* must be finite and > 0"):
        build_system(two_types(a=25.0, gamma=4.5), ["A"], box, seed=1)


def test_box_small_in_standard_fluid():
    with pytest.raises(ValueError, match=r"smaller than 2 r_cut"):
        standard_fluid(box=1.5)


@pytest.mark.parametrize(
    "density",
    [
        pytest.param(0.0, id="zero"),
        pytest.param(-3.0, id="negative"),
        pytest.param(math.nan, id="nan"),
    ],
)
def test_bad_density(density):
    with pytest.raises(ValueError, match=r"density = .* must be > 0"):
        standard_fluid(box=3.0, density=density)


@pytest.mark.parametrize(
    "seed",
    [
        pytest.param(-1, id="negative"),
        pytest.param(2**53, id="2**53"),
        pytest.param(2**64, id="2**64"),
        pytest.param(1.5, id="float"),
        pytest.param("1", id="string"),
    ],
)
def test_bad_seed(seed):
    params = two_types(a=25.0, gamma=4.5)
    with pytest.raises(ValueError, match=r"seed = .* must be an integer with 0 <= seed < 2\*\*53"):
        PairForce(params, ["A", "A"], seed)


@pytest.mark.parametrize(
    "seed", [pytest.param(0, id="zero"), pytest.param(np.int64(2**53 - 1), id="2**53-1")]
)
def test_seed_range_edges_accepted(seed):
    force = PairForce(two_types(a=25.0, gamma=4.5), ["A", "A"], seed)
    # the seed travels as a double context parameter: exact below 2**53
    assert int(force.force.getGlobalParameters()["dpd_seed"]) == int(seed)


# ------------------------------------------------------------------ bad integrator input


@pytest.mark.parametrize(
    "lambda_",
    [
        pytest.param(-0.1, id="-0.1"),
        pytest.param(1.5, id="1.5"),
        pytest.param(math.nan, id="nan"),
    ],
)
def test_lambda_outside_unit_interval(small_fluid, lambda_):
    with pytest.raises(ValueError, match=r"lambda = .* must lie in \[0, 1\]"):
        DPDVerletIntegrator(small_fluid.system, dt=0.04, lambda_=lambda_)


@pytest.mark.parametrize("lambda_", [0.0, 0.5, 1.0])
def test_lambda_edges_accepted(small_fluid, lambda_):
    assert DPDVerletIntegrator(small_fluid.system, lambda_=lambda_).lambda_ == lambda_


@pytest.mark.parametrize(
    "dt",
    [
        pytest.param(0.0, id="zero"),
        pytest.param(-0.04, id="negative"),
        pytest.param(math.nan, id="nan"),
        pytest.param(math.inf, id="inf"),
        pytest.param(-40.0 * unit.femtosecond, id="negative-quantity"),
    ],
)
def test_bad_time_step(small_fluid, dt):
    with pytest.raises(ValueError, match=r"time step dt = .* must be > 0"):
        DPDVerletIntegrator(small_fluid.system, dt=dt)


def test_time_step_of_wrong_dimension(small_fluid):
    with pytest.raises(TypeError, match=r"time"):
        DPDVerletIntegrator(small_fluid.system, dt=0.04 * unit.nanometer)


def test_time_step_quantity_converts(small_fluid):
    integrator = DPDVerletIntegrator(small_fluid.system, dt=40.0 * unit.femtosecond)
    assert integrator.getStepSize().value_in_unit(unit.picosecond) == pytest.approx(0.04)


def test_non_periodic_system():
    system = openmm.System()
    system.addParticle(1.0)
    assert not system.usesPeriodicBoundaryConditions()
    with pytest.raises(ValueError, match=r"System is not periodic"):
        DPDVerletIntegrator(system, dt=0.04)


@pytest.mark.parametrize("platform", ["Metal", "cpu"])
def test_unsupported_platform(small_fluid, platform):
    with pytest.raises(ValueError, match=rf"platform '{platform}' is not supported.*Reference"):
        create_simulation(small_fluid, platform=platform)


# ------------------------------------------------------------------ what the layer does right


def test_pair_keys_are_unordered():
    params = two_types(a=25.0, gamma=4.5)
    params["B", "A"] = dict(a=40.0, gamma=3.0, r_cut=0.8)
    assert params["A", "B"] is params["B", "A"]
    assert params["A", "B"] == PairParameters(a=40.0, gamma=3.0, r_cut=0.8)
    params.set_pair("A", "B", a=50.0, gamma=2.0)  # overwrites the same entry
    assert params["B", "A"] == PairParameters(a=50.0, gamma=2.0, r_cut=1.0)


def test_r_cut_defaults_to_one():
    assert two_types(a=25.0, gamma=4.5)["A", "A"].r_cut == 1.0


def test_zero_gamma_and_zero_a_allowed():
    params = two_types(a=0.0, gamma=0.0)
    assert params.sigma("A", "A") == 0.0


@pytest.mark.parametrize(
    ("gamma", "kT"),
    [(4.5, 1.0), (0.0, 1.0), (4.5, 0.0), (1.0, 2.5), (12.0, 0.3), (1e-6, 1e3)],
)
def test_sigma_from_fluctuation_dissipation(gamma, kT):
    params = two_types(a=25.0, gamma=gamma)
    with warnings.catch_warnings():  # kT = 1e3 is far outside DPD's range on purpose
        warnings.simplefilter("ignore", UnitsWarning)  # (test_units tests the warning)
        params.kT = kT
    assert params.sigma("A", "A") == pytest.approx(math.sqrt(2.0 * gamma * kT), rel=1e-15)


def test_sigma_follows_kT():
    params = two_types(a=25.0, gamma=4.5)
    assert params.sigma("A", "A") == pytest.approx(3.0)
    params.kT = 4.0
    assert params.sigma("A", "A") == pytest.approx(6.0)


def test_tables_symmetric():
    params = full_params()
    params.add_type("C", mass=2.0)
    params["C", "A"] = dict(a=35.0, gamma=1.0, r_cut=0.9)
    params["B", "C"] = dict(a=20.0, gamma=2.0, r_cut=1.1)
    params["C", "C"] = dict(a=15.0, gamma=5.0, r_cut=1.05)
    tables = params.tables()
    assert set(tables) == {"a", "gamma", "r_cut"}
    names = params.type_names
    for key, table in tables.items():
        assert table.shape == (3, 3)
        np.testing.assert_array_equal(table, table.T)
        for i, first in enumerate(names):
            for j, second in enumerate(names):
                assert table[i, j] == getattr(params[first, second], key)
    assert params.max_cutoff() == 1.2


def test_tables_zero_for_unused_types():
    params = two_types(a=25.0, gamma=4.5)  # B has no pairs at all
    tables = params.tables(used=["A"])
    assert tables["a"][0, 0] == 25.0
    assert np.count_nonzero(tables["a"]) == 1


def test_type_index():
    params = full_params()
    np.testing.assert_array_equal(params.type_index(["B", "A", "B"]), [1, 0, 1])


# ------------------------------------------------------------------ units


def test_kelvin_of_unit_kT():
    assert kelvin(1.0).value_in_unit(unit.kelvin) == pytest.approx(120.27, abs=0.005)
    assert kelvin(1.0).value_in_unit(unit.kelvin) == pytest.approx(1.0 / R_KJ_PER_MOL_K)


def test_kT_from_kelvin():
    params = DPDParameters(kT=unit.Quantity(300, unit.kelvin))
    assert params.kT == pytest.approx(R_KJ_PER_MOL_K * 300, rel=1e-12)
    assert params.kT == pytest.approx(2.4943, abs=1e-4)


def test_kT_from_energy_quantity():
    assert DPDParameters(kT=1.0 * unit.kilocalorie_per_mole).kT == pytest.approx(4.184)


def test_kelvin_round_trip():
    assert to_reduced(kelvin(2.5), "kT") == pytest.approx(2.5, rel=1e-14)


def test_pair_quantities_convert():
    params = two_types()
    params["A", "A"] = dict(
        a=2.5 * unit.kilojoule_per_mole / unit.angstrom,
        gamma=4.5 * unit.dalton / unit.picosecond,
        r_cut=10.0 * unit.angstrom,
    )
    pair = params["A", "A"]
    assert pair.a == pytest.approx(25.0)
    assert pair.gamma == pytest.approx(4.5)
    assert pair.r_cut == pytest.approx(1.0)


def test_mass_quantity_converts():
    params = DPDParameters()
    params.add_type("W", mass=18.0 * unit.gram / unit.mole)
    assert params.mass("W") == pytest.approx(18.0)


@pytest.mark.parametrize(
    ("value", "dimension"),
    [
        pytest.param(1.0 * unit.nanometer, "force", id="length-as-force"),
        pytest.param(1.0 * unit.kelvin, "energy", id="kelvin-as-energy"),
        pytest.param(1.0 * unit.picosecond, "length", id="time-as-length"),
        pytest.param(1.0 * unit.nanometer, "kT", id="length-as-kT"),
    ],
)
def test_quantity_of_wrong_dimension(value, dimension):
    with pytest.raises(TypeError, match=r"expected a .* got 1(\.0)? "):
        to_reduced(value, dimension)


def test_large_seed_accepted_or_rejected_by_name():
    model = standard_fluid(box=3.0, seed=2**31)
    try:
        create_simulation(model, platform="Reference")
    except ValueError as error:  # a clear rejection would be acceptable too
        assert "seed" in str(error)
