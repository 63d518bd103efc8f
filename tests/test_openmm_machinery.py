"""OpenMM's own machinery with the DPD integrator (issue 19): what the script acts on works,
what it would ignore is refused by name.

Tolerances: densities and pressures are time averages with standard errors from pymbar's
statistical inefficiency (``openmm_dpd.estimate``); a target pressure measured with error s
moves the equilibrium density by s / (dP/dρ), with Groot & Warren's equation of state
dP/dρ = kT + 2 α a ρ (α = 0.101: 16.2 at ρ = 3, a = 25), and that is added in quadrature.
"""

import numpy as np
import openmm
import pytest
from conftest import add_zero_force_in_group_0
from openmm import unit

import openmm_dpd as dpd
from openmm_dpd import _native
from openmm_dpd.errors import InputError

BAR_PER_REDUCED = (
    1.0 * unit.kilojoule_per_mole / unit.nanometer**3 / unit.AVOGADRO_CONSTANT_NA
).value_in_unit(unit.bar)
DP_DRHO = 1.0 + 2 * 0.101 * 25.0 * 3.0


_OWN_PRESSURE = {}


def _fluid_pressure(box=5.0, steps=1500):
    if box in _OWN_PRESSURE:
        return _OWN_PRESSURE[box]
    model = dpd.standard_fluid(box=box, seed=5)
    simulation = dpd.create_simulation(model, platform="CPU")
    simulation.step(300)
    recorder = dpd.ObservableReporter(model, reportInterval=5, pressure=True)
    simulation.reporters.append(recorder)
    simulation.step(steps)
    _OWN_PRESSURE[box] = recorder.summary()["pressure"]
    return _OWN_PRESSURE[box]


def _npt_density(pressure: float, box=5.0, steps=3000, fused=False):
    """The fused path's barostat weighs the conservative energy the native pair force
    reports in its conservative group (integrated, never read by the script)."""
    model = dpd.standard_fluid(box=box, seed=6, fused=fused)
    barostat = openmm.MonteCarloBarostat(pressure * BAR_PER_REDUCED * unit.bar, dpd.kelvin(1.0), 10)
    barostat.setRandomNumberSeed(6)  # OpenMM's default 0 draws a new seed every run
    model.system.addForce(barostat)
    simulation = dpd.create_simulation(model, platform="CPU")
    n = model.n_particles
    simulation.step(500)
    densities = []
    for _ in range(steps // 10):
        simulation.step(10)
        box_vectors = simulation.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
        densities.append(n / np.prod(np.diag(box_vectors)))
    return dpd.estimate(densities)


def _needs_native_if(fused: bool) -> None:
    if fused and _native.availability("CPU") is not None:
        pytest.skip("a barostat on the fused path needs the native plugin, which is not built")


@pytest.mark.parametrize("fused", [False, True], ids=["split", "fused"])
def test_a_barostat_at_the_fluids_own_pressure_keeps_its_density(fused):
    _needs_native_if(fused)
    own = _fluid_pressure()
    density = _npt_density(own.mean, fused=fused)
    allowed = 3.0 * np.hypot(density.stderr, own.stderr / DP_DRHO)
    assert abs(density.mean - 3.0) < allowed, (density, own)
    assert density.stderr > 0  # the box did move


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_a_seeded_run_with_a_barostat_is_the_same_run_every_time(platform):
    """OpenMM's Reference/CPU CustomIntegrator reseeds the random stream that a
    MonteCarloBarostat draws from when a Context is made; with its default seed 0 the moves
    differed from run to run (box lengths 5.00 and 4.996 after 20 steps here).  The
    integrator takes the pair force's seed instead."""
    boxes = []
    for _ in range(2):
        model = dpd.standard_fluid(box=5.0, seed=6)
        barostat = openmm.MonteCarloBarostat(23.7 * BAR_PER_REDUCED * unit.bar, dpd.kelvin(1.0), 10)
        barostat.setRandomNumberSeed(6)
        model.system.addForce(barostat)
        simulation = dpd.create_simulation(model, platform=platform)
        simulation.step(40)
        state = simulation.context.getState(getPositions=True)
        boxes.append(state.getPeriodicBoxVectors(asNumpy=True)._value)
        assert simulation.integrator.getRandomNumberSeed() == 6
    assert boxes[0][0, 0] != 5.0  # a move was accepted
    np.testing.assert_array_equal(boxes[0], boxes[1])


@pytest.mark.parametrize("fused", [False, True], ids=["split", "fused"])
def test_a_lower_target_pressure_expands_the_box(fused):
    _needs_native_if(fused)
    density = _npt_density(
        20.0, steps=1500, fused=fused
    )  # 3.75 below the fluid's own: rho about 2.77
    assert density.mean < 3.0 - 0.1
    assert abs(density.mean - (3.0 - 3.75 / DP_DRHO)) < 0.05  # the equation of state's slope


def test_a_barostat_weighs_the_conservative_energy_on_the_numba_routes_one_pass():
    """The numba kernel reports no energy, but the CustomNonbondedForce that defines the
    conservative term is in an integrated group of every System: the energy a Monte Carlo
    barostat weighs (that of the integration groups) is the conservative energy, and the
    barostat runs."""
    model = dpd.standard_fluid(box=4.0, seed=6, fused=True)
    model.system.addForce(openmm.MonteCarloBarostat(394 * unit.bar, dpd.kelvin(1.0), 2))
    simulation = dpd.create_simulation(model, platform="CPU", route="numba")
    groups = simulation.integrator.getIntegrationForceGroups()
    weighed = simulation.context.getState(getEnergy=True, groups=groups).getPotentialEnergy()
    alone = _conservative_alone(model, model.positions).getState(getEnergy=True)
    # the CPU platform's CustomNonbondedForce in single precision against Reference's double
    assert weighed._value == pytest.approx(alone.getPotentialEnergy()._value, rel=1e-5)
    volume = simulation.context.getState().getPeriodicBoxVolume()._value
    simulation.step(20)
    assert simulation.context.getState().getPeriodicBoxVolume()._value != volume


def test_the_cm_motion_remover_acts():
    model = dpd.standard_fluid(box=4.0, seed=2)
    model.system.addForce(openmm.CMMotionRemover(1))
    simulation = dpd.create_simulation(model, platform="CPU")
    state = simulation.context.getState(getVelocities=True)
    drift = np.array([0.5, 0.0, 0.0])
    simulation.context.setVelocities(state.getVelocities(asNumpy=True)._value + drift)
    simulation.step(2)
    velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)
    assert np.abs(velocities._value.mean(axis=0)).max() < 1e-6


@pytest.mark.parametrize("route", ["numba", "native"])
def test_a_force_added_after_the_integrator_is_refused_by_name(route):
    """The native force refuses it when the Context is made again (its ForceImpl checks the
    integrator's groups, whatever drives the step), a barostat the script has no step for at
    the first step (the form the script declares); the numba route at the next step."""
    if route == "native" and _native.availability("CPU") is not None:
        pytest.skip("the native plugin is not built")
    model = dpd.standard_fluid(box=4.0, seed=2)
    simulation = dpd.create_simulation(model, platform="CPU", route=route)
    push = openmm.CustomExternalForce("-0.5*x")
    for i in range(model.n_particles):
        push.addParticle(i, [])
    push.setForceGroup(5)
    model.system.addForce(push)
    refused = r"CustomExternalForce is in force group 5, which .* not"
    if route == "native":
        with pytest.raises(openmm.OpenMMException, match=refused):
            simulation.context.reinitialize(preserveState=True)
    else:
        simulation.context.reinitialize(preserveState=True)
        with pytest.raises(InputError, match=refused):
            simulation.step(1)
    # the barostat's group 0 integrated, so only the script's declared form (native) or the
    # step's check (numba) can tell that nothing notices its moves
    late = dpd.standard_fluid(box=4.0, seed=2, fused=False)
    add_zero_force_in_group_0(late.system)
    simulation = dpd.create_simulation(late, platform="CPU", route=route)
    late.system.addForce(openmm.MonteCarloBarostat(394 * unit.bar, dpd.kelvin(1.0)))
    simulation.context.reinitialize(preserveState=True)
    error = openmm.OpenMMException if route == "native" else InputError
    with pytest.raises(error, match=r"arostat acts between steps.*added after the integrator"):
        simulation.step(1)


def test_a_body_force_added_before_the_integrator_drifts_the_fluid_as_g_t():
    model = dpd.standard_fluid(box=4.0, seed=2)
    g = 0.5
    push = openmm.CustomExternalForce(f"-{g}*x")
    for i in range(model.n_particles):
        push.addParticle(i, [])
    push.setForceGroup(5)
    model.system.addForce(push)
    simulation = dpd.create_simulation(model, platform="Reference", dt=0.02)
    masses = dpd.particle_masses(model.system)

    def momentum():
        v = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
        return masses @ v

    before = momentum()
    simulation.step(100)
    # pair forces cancel in pairs: the total momentum grows by N g t exactly (to rounding)
    expected = before + np.array([masses.size * g * 100 * 0.02, 0.0, 0.0])
    np.testing.assert_allclose(momentum(), expected, atol=1e-9 * masses.size)


def _conservative_alone(model, positions) -> openmm.Context:
    """A Reference Context of ``model``'s conservative CustomNonbondedForce alone."""
    plain = openmm.System()
    for _ in range(model.n_particles):
        plain.addParticle(1.0)
    plain.setDefaultPeriodicBoxVectors(*model.system.getDefaultPeriodicBoxVectors())
    plain.addForce(openmm.XmlSerializer.clone(model.conservative))
    context = openmm.Context(plain, openmm.VerletIntegrator(0.01),
                             openmm.Platform.getPlatformByName("Reference"))  # fmt: skip
    context.setPositions(positions)
    return context


def test_minimize_energy_minimizes_the_conservative_energy_only():
    model = dpd.standard_fluid(box=4.0, seed=3)
    simulation = dpd.create_simulation(model, platform="Reference")
    simulation.minimizeEnergy(tolerance=1e-3)
    ours = simulation.context.getState(getEnergy=True).getPotentialEnergy()._value
    # a conservative-only System from the same start, minimised by OpenMM alone
    context = _conservative_alone(model, model.positions)
    openmm.LocalEnergyMinimizer.minimize(context, 1e-3)
    theirs = context.getState(getEnergy=True).getPotentialEnergy()._value
    assert ours == pytest.approx(theirs, rel=1e-6)
    # the conservative force alone: the CustomNonbondedForce that defines it
    forces = simulation.context.getState(
        getForces=True, groups={dpd.forces.CONSERVATIVE_GROUP}
    ).getForces(asNumpy=True)
    assert np.abs(forces._value).max() > 0
    assert np.sqrt(np.mean(forces._value**2)) < 1.0  # at a minimum of the conservative energy


_FUSED_ROUTES = [("native", "Reference"), ("native", "CPU"), ("numba", "CPU")]


# OpenMM's CPU platform sums a CustomNonbondedForce on several threads in an order that
# changes from run to run, so the minimiser's path changes at the rounding level and may end
# in a neighbouring local minimum (679.421 or 679.506 here, from 1502.3); there a result is
# held to being a minimum: the RMS conservative force below MINIMUM_RMS_FORCE (0.0007-0.0033
# measured over three runs of each route at the minimiser's tolerance 1e-3). On Reference
# (one sum order, double precision) the minimum is the split path's to 1e-6.
MINIMUM_RMS_FORCE = 0.01


def _assert_a_minimum(model, positions, minimum: float | None) -> None:
    """The conservative energy at ``positions`` is ``minimum``'s (None: any) to 1e-6, far
    below the start's, and its RMS force below MINIMUM_RMS_FORCE."""
    state = _conservative_alone(model, positions).getState(getEnergy=True, getForces=True)
    energy = state.getPotentialEnergy()._value
    start = _conservative_alone(model, model.positions).getState(getEnergy=True)
    assert energy < 0.5 * start.getPotentialEnergy()._value
    assert np.sqrt(np.mean(state.getForces(asNumpy=True)._value ** 2)) < MINIMUM_RMS_FORCE
    if minimum is not None:
        assert energy == pytest.approx(minimum, rel=1e-6)


@pytest.mark.parametrize(("route", "platform"), _FUSED_ROUTES)
def test_minimize_energy_works_on_the_fused_path_too(route, platform):
    """Every System carries the CustomNonbondedForce that defines the conservative term in
    an integrated group the one pass's script does not read, so OpenMM's minimiser works on
    the Context itself on every route: a minimum far below the start (the split path's, on
    Reference), and the run steps on from there.  (Not on OpenCL here: OpenMM's minimiser
    crashes on PoCL's OpenCL even for a System of one CustomNonbondedForce.)"""
    if route == "native" and _native.availability(platform) is not None:
        pytest.skip("the native plugin is not built")
    minimum = None
    for fused in (False, True):
        model = dpd.standard_fluid(box=4.0, seed=3, fused=fused)
        simulation = dpd.create_simulation(model, platform=platform, route=route)
        simulation.minimizeEnergy(tolerance=1e-3)
        x = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)
        _assert_a_minimum(model, x, minimum if platform == "Reference" else None)
        minimum = _conservative_alone(model, x).getState(getEnergy=True).getPotentialEnergy()
        minimum = minimum._value
        simulation.step(2)


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_openmms_own_minimiser_minimises_a_fused_context(platform):
    """What a C++ driver does: LocalEnergyMinimizer on the Context itself, no DPDSimulation.
    It reaches a minimum (on Reference the conservative-only minimiser's from the same
    start), and the reported potential energy is that conservative energy."""
    if _native.availability(platform) is not None:
        pytest.skip("the native plugin is not built")
    model = dpd.standard_fluid(box=4.0, seed=3, fused=True)
    simulation = dpd.create_simulation(model, platform=platform)
    openmm.LocalEnergyMinimizer.minimize(simulation.context, 1e-3)
    state = simulation.context.getState(getEnergy=True, getPositions=True)
    ours = state.getPotentialEnergy()._value
    context = _conservative_alone(model, model.positions)
    openmm.LocalEnergyMinimizer.minimize(context, 1e-3)
    theirs = context.getState(getEnergy=True).getPotentialEnergy()._value
    _assert_a_minimum(
        model, state.getPositions(asNumpy=True), theirs if platform == "Reference" else None
    )
    # the reported energy is the defining CustomNonbondedForce's: on the CPU platform in
    # single precision (4e-8 of Reference's double measured), on Reference the same sum
    at_ours = _conservative_alone(model, state.getPositions(asNumpy=True))
    rounding = 1e-6 if platform == "CPU" else 1e-12
    assert ours == pytest.approx(
        at_ours.getState(getEnergy=True).getPotentialEnergy()._value, rel=rounding
    )


_DRIVERS = [
    ("native", "Reference", "python"),
    ("native", "CPU", "python"),
    ("numba", "Reference", "python"),
    ("native", "Reference", "c++"),
    ("native", "CPU", "c++"),
    ("native", "OpenCL", "c++"),
]


def _change(context: openmm.Context, change: str, earlier: openmm.State) -> None:
    state = context.getState(getPositions=True, getVelocities=True)
    if change == "velocities":
        context.setVelocities(1.5 * state.getVelocities(asNumpy=True)._value)
    elif change == "positions":
        context.setPositions(state.getPositions(asNumpy=True)._value + 0.01)
    else:
        context.setState(earlier)


@pytest.mark.parametrize(("route", "platform", "driver"), _DRIVERS)
@pytest.mark.parametrize("change", ["velocities", "positions", "state"])
@pytest.mark.parametrize("fused", [False, True], ids=["split", "fused"])
def test_a_step_after_a_change_between_steps_is_the_step_of_a_fresh_context(
    route, platform, driver, change, fused
):
    """New velocities or positions between steps, an earlier State set: a(t) is
    recomputed at the new state (as a fresh Context's first step does, same noise), not
    carried from the old one; a driver of OpenMM's C++ step gets the same (the native
    force tells the script at the step's start, or, on the fused path, makes that a(t)
    itself; OpenCL in double precision).  Three steps, equal to rounding: 4e-12 where
    both runs sum the same pairs in the same order; 1e-6 on the CPU's split path, whose
    CustomNonbondedForce OpenMM's CPU platform evaluates in single precision, rounded
    otherwise in a second Context (1.05e-7 measured in the velocities after one step).  a(t)
    carried from the old state is 2e-2 off in the velocities after one step (measured with
    no change at all against a fresh Context, which recomputes it)."""
    if route == "native" and _native.availability(platform) is not None:
        pytest.skip("the native plugin is not built")
    extra = {"precision": "double"} if platform == "OpenCL" else {}
    model = dpd.standard_fluid(box=4.0, seed=7, fused=fused)
    simulation = dpd.create_simulation(model, platform=platform, route=route, dt=0.02, **extra)
    simulation.step(5)
    earlier = simulation.context.getState(getPositions=True, getVelocities=True, getParameters=True)
    simulation.step(5)
    _change(simulation.context, change, earlier)
    now = simulation.context.getState(getPositions=True, getVelocities=True, getParameters=True)
    if driver == "c++":
        openmm.CustomIntegrator.step(simulation.integrator, 3)
    else:
        simulation.step(3)
    fresh_model = dpd.standard_fluid(box=4.0, seed=7, fused=fused)
    fresh = dpd.create_simulation(fresh_model, platform=platform, route=route, dt=0.02, **extra)
    fresh.context.setState(now)
    fresh.step(3)
    got = simulation.context.getState(getPositions=True, getVelocities=True)
    want = fresh.context.getState(getPositions=True, getVelocities=True)
    tolerance = 1e-6 if (platform, fused) == ("CPU", False) else 4e-12
    for a, b in ((got.getPositions, want.getPositions), (got.getVelocities, want.getVelocities)):
        np.testing.assert_allclose(
            a(asNumpy=True)._value, b(asNumpy=True)._value, rtol=0, atol=tolerance
        )
