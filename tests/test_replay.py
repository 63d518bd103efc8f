"""The reporter's step-by-step stress of a suspension (RATTLE's recorded constraint forces) and
the quaternion replay of the same stored run (constraint forces inferred from the trajectory,
noise regenerated from the counter-based stream)."""

import numpy as np
import pytest

from openmm_dpd import ObservableReporter, create_simulation, sphere, suspension
from openmm_dpd.quaternion import replay
from openmm_dpd.reporters import StateRecorder, load_state_record
from openmm_dpd.stress import VOIGT


def _scene():
    return suspension(sphere(1.0, "W"), 2, box=6.5, seed=9)


@pytest.fixture(scope="module")
def stored_run():
    model = _scene()
    simulation = create_simulation(
        model, dt=0.01, platform="Reference", record_constraint_forces=True
    )
    simulation.step(10)
    every = ObservableReporter(model, reportInterval=1, pressure=True, stress=True)
    third = ObservableReporter(model, reportInterval=3, stress=True)
    states = StateRecorder()
    simulation.reporters += [every, third, states]
    simulation.step(12)
    return every, third, states.record()


def _tensors(recorder):
    s = recorder.samples
    out = np.zeros((len(recorder.steps), 3, 3))
    for name in VOIGT:
        a, b = "xyz".index(name[0]), "xyz".index(name[1])
        out[:, a, b] = out[:, b, a] = s[f"stress_{name}"]
    return out


def test_reporter_stress_of_a_suspension_skips_only_the_first_step(stored_run):
    every, third, _ = stored_run
    assert every.steps == list(range(12, 23))  # step 11 has no start configuration yet
    assert third.steps == [12, 15, 18, 21]
    # every third sample is the every-step sample of that step: the look at the step before
    # each sampled one works
    rows = [every.steps.index(n) for n in third.steps]
    np.testing.assert_array_equal(_tensors(third), _tensors(every)[rows])
    trace = np.trace(_tensors(every), axis1=1, axis2=2)
    np.testing.assert_allclose(every.samples["pressure"], -trace / 3, rtol=1e-13)


def test_replay_regenerates_the_forces_and_reproduces_rattles_stress(stored_run, tmp_path):
    every, _, record = stored_run
    record.save(tmp_path / "run.npz")
    record = load_state_record(tmp_path / "run.npz")
    replayed = replay(_scene(), record)
    # the noise of each stored step is regenerated, not stored: the forces match up to the
    # rounding of the reconstructed predictor velocity
    assert replayed.acceleration_error < 1e-13  # measured 3e-15
    np.testing.assert_array_equal(replayed.steps, record.steps[2:])
    recorded = _tensors(every)[[every.steps.index(n) for n in replayed.steps]]
    # the inferred constraint forces equal RATTLE's to ~1e-10 (a 1e-15 position round-off
    # over dt^2 = 1e-4), which the lever arms and 1/V shrink: measured 1.2e-14 of the stress
    scale = np.abs(recorded).max()
    assert np.abs(replayed.stress - recorded).max() < 1e-11 * scale
    # a quaternion step from each stored state lands within the one-step gap the cross-check
    # measures (third order: ~1e-8 of the body size at dt = 0.01)
    assert 0 < replayed.position_gap.max() < 1e-6


def test_constrained_stress_needs_recorded_constraint_forces():
    model = _scene()
    simulation = create_simulation(model, dt=0.01, platform="Reference")
    with pytest.raises(ValueError, match="record_constraint_forces=True"):
        ObservableReporter(model, pressure=True, simulation=simulation)  # said when attached
    simulation.reporters.append(ObservableReporter(model, stress=True, reportInterval=50))
    with pytest.raises(ValueError, match="record_constraint_forces=True"):
        simulation.step(100)
    assert simulation.currentStep == 0  # refused before the first step, not at a report


def test_body_kinetics_need_bodies():
    from openmm_dpd import standard_fluid

    with pytest.raises(ValueError, match="no rigid bodies"):
        ObservableReporter(standard_fluid(box=3.0), bodies=True)
