"""Physics of the standard Groot–Warren fluid against the measured reference table.

Tolerances come from the standard error each test measures: pymbar's statistical inefficiency
g gives stderr = sqrt(g var / n), and a mean passes when it lies within 3 stderr of the
reference interval (the table's spread already holds the reference runs' own uncertainty).
"""

import numpy as np
import pytest
from conftest import state_arrays

from openmm_dpd import ObservableReporter, build_system, create_simulation, standard_fluid

N_SIDE = 10.0  # N = 3000 at rho = 3
SAMPLES = 2000


@pytest.fixture(scope="module")
def equilibrated():
    model = standard_fluid(box=N_SIDE, seed=11)
    simulation = create_simulation(model, dt=0.04, platform="CPU")
    simulation.step(300)
    return state_arrays(simulation)


def _measure(state, dt, lambda_, samples=SAMPLES, platform="CPU", box=N_SIDE, seed=11):
    model = standard_fluid(box=box, seed=seed)
    simulation = create_simulation(model, dt=dt, lambda_=lambda_, platform=platform)
    if state is not None:
        simulation.context.setPositions(state[0])
        simulation.context.setVelocities(state[1])
    # two time units to settle into this (dt, lambda); from random positions, 12
    simulation.step(round((2.0 if state is not None else 12.0) / dt))
    recorder = ObservableReporter(model, reportInterval=1, pressure=True)
    simulation.reporters.append(recorder)
    simulation.step(samples)
    return recorder.summary()


def _within(estimate, low, high, n_sigma=3.0):
    distance = max(low - estimate.mean, estimate.mean - high, 0.0)
    return distance <= n_sigma * estimate.stderr, (estimate, distance)


@pytest.mark.parametrize(
    "lambda_, low, high",
    [(0.5, 1.026, 1.028), (0.65, 1.001, 1.003)],
    ids=["lambda0.5", "lambda0.65"],
)
def test_temperature_bias_at_dt_004_matches_reference_table(equilibrated, lambda_, low, high):
    stats = _measure(equilibrated, 0.04, lambda_)
    ok, detail = _within(stats["kT"], low, high)
    assert ok, detail
    # the test can tell λ = 0.5's table from λ = 0.65's: their 3-σ windows do not meet
    assert 2 * 3.0 * stats["kT"].stderr < 1.026 - 1.003


def test_small_dt_temperature_and_pressure(equilibrated):
    stats = _measure(equilibrated, 0.01, 0.65)
    ok, detail = _within(stats["kT"], 0.998, 1.000)
    assert ok, detail
    ok, detail = _within(stats["pressure"], 23.6, 23.75)
    assert ok, detail


@pytest.mark.parametrize("fused", [False, True], ids=["split", "fused"])
def test_a_seeded_cpu_run_is_the_same_run_every_time(fused):
    def final_positions():
        base = standard_fluid(box=5.0, seed=3)
        model = build_system(
            base.params, base.bead_types, 5.0, 3, positions=base.positions, fused=fused
        )
        simulation = create_simulation(model, dt=0.04, platform="CPU")
        simulation.step(300)  # far enough for a reordered float sum to part the runs
        return state_arrays(simulation)[0]

    np.testing.assert_array_equal(final_positions(), final_positions())


def test_a_deterministic_split_run_refuses_several_openmm_threads():
    with pytest.raises(ValueError, match="deterministic=False"):
        create_simulation(standard_fluid(box=4.0, fused=False), platform="CPU", threads=2)
    with pytest.raises(ValueError, match="at least 1"):
        create_simulation(standard_fluid(box=4.0, fused=False), platform="CPU", threads=0)
    simulation = create_simulation(
        standard_fluid(box=4.0, fused=False), platform="CPU", threads=2, deterministic=False
    )
    assert simulation.context.getPlatform().getPropertyValue(simulation.context, "Threads") == "2"


def test_reference_and_cpu_platforms_give_the_same_statistics():
    box = 5.0
    results = {
        platform: _measure(None, 0.04, 0.65, samples=1500, platform=platform, box=box, seed=5)
        for platform in ("Reference", "CPU")
    }
    for name in ("kT", "pressure"):
        ref, cpu = results["Reference"][name], results["CPU"][name]
        combined = np.hypot(ref.stderr, cpu.stderr)
        assert abs(ref.mean - cpu.mean) < 4 * combined, (name, ref, cpu)
