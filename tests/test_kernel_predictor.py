"""The predictor formed by the native pair kernel (DPDVerletIntegrator's ``predictor="auto"``):
which Systems get it, its three per-DOF passes, the same trajectory as the script's own
predictor to rounding, and checkpoints restored exactly into the same or a new Context (the
force then takes the integrator's a(t), its own belonging to another step)."""

from __future__ import annotations

import numpy as np
import openmm
import pytest
from conftest import state_arrays
from test_native import needs_opencl, needs_plugin
from test_native_shear import _lattice_gap

import openmm_dpd as dpd

PER_DOF = (openmm.CustomIntegrator.ComputePerDof, openmm.CustomIntegrator.ComputeSum)


def _per_dof_passes(integrator) -> int:
    """Per-DOF passes of a step whose a(t) is carried (the block that recomputes it runs
    only after a move from outside)."""
    passes, depth = 0, 0
    for k in range(integrator.getNumComputations()):
        kind, _, _ = integrator.getComputationStep(k)
        if kind == openmm.CustomIntegrator.IfBlockStart:
            depth += 1
        elif kind == openmm.CustomIntegrator.BlockEnd:
            depth -= 1
        elif kind in PER_DOF and depth == 0:
            passes += 1
    return passes


def _fluid(shear_rate=0.0):
    return dpd.standard_fluid(box=5.0, seed=2, fused=True, shear_rate=shear_rate)


@needs_plugin
def test_the_fused_fluid_steps_in_three_per_dof_passes_and_the_rest_in_the_script_form():
    fused = dpd.create_simulation(_fluid(), platform="Reference")
    assert fused.integrator._kernel_predictor
    assert _per_dof_passes(fused.integrator) == 3
    for model, kwargs in (
        (dpd.standard_fluid(box=5.0, seed=2), {}),  # split: a CustomNonbondedForce too
        (dpd.suspension(dpd.sphere(1.0, "W"), 1, box=6.0, seed=1, fused=True), {}),
        (_fluid(), {"scheme": "self-consistent"}),
        (_fluid(), {"route": "numba"}),
    ):
        other = dpd.create_simulation(model, platform="Reference", **kwargs)
        assert not other.integrator._kernel_predictor
        assert _per_dof_passes(other.integrator) >= 4


def _twin_with_script_predictor(simulation, model, platform, **properties):
    integrator = dpd.DPDVerletIntegrator(model.system, dt=0.01, predictor="script")
    context = openmm.Context(
        model.system, integrator, openmm.Platform.getPlatformByName(platform), properties
    )
    integrator.bind(context)
    context.setState(
        simulation.context.getState(getPositions=True, getVelocities=True, getParameters=True)
    )
    return context, integrator


def _gap_to_the_script_predictor(platform, shear_rate, **properties):
    """The lattice gap between 100 steps at Δt = 0.01 with the kernel predictor and with the
    script's, from one state, relative to the box."""
    model = _fluid(shear_rate)
    precision = {"precision": properties["Precision"]} if properties else {}
    simulation = dpd.create_simulation(model, dt=0.01, platform=platform, **precision)
    context, integrator = _twin_with_script_predictor(simulation, model, platform, **properties)
    simulation.step(100)
    integrator.step(100)
    box = simulation.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
    twin = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    return _lattice_gap(state_arrays(simulation)[0], twin, box)


@needs_plugin
@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("shear_rate", [0.0, 0.3])
def test_the_kernel_predictor_runs_the_script_predictors_trajectory_to_rounding(
    platform, shear_rate
):
    """Measured: 1e-14 of the box apart (the fluid's chaos grows a rounding-level gap e-fold
    every ~25 steps at this Δt, tests/test_native.py)."""
    assert _gap_to_the_script_predictor(platform, shear_rate) < 1e-12


@needs_opencl
def test_the_kernel_predictor_on_opencl_runs_the_script_predictors_trajectory():
    """Measured: 3e-12 of the box (the two forms' v updates round differently; the chaos
    grows it)."""
    assert _gap_to_the_script_predictor("OpenCL", 0.3, Precision="double") < 1e-10


@needs_plugin
@pytest.mark.parametrize(
    "platform", ["Reference", "CPU", pytest.param("OpenCL", marks=needs_opencl)]
)
def test_a_checkpoint_loaded_into_a_new_context_continues_bit_for_bit(platform):
    """The new Context's kernel takes the integrator's a(t), which equals the one it would have
    kept (on OpenCL: computed as OpenMM's CustomIntegrator computes f/m)."""
    extra = {"precision": "double"} if platform == "OpenCL" else {}
    model = _fluid(0.3)
    simulation = dpd.create_simulation(model, dt=0.01, platform=platform, **extra)
    simulation.step(30)
    checkpoint = simulation.context.createCheckpoint()
    simulation.step(30)
    resumed = dpd.create_simulation(_fluid(0.3), dt=0.01, platform=platform, **extra)
    resumed.context.loadCheckpoint(checkpoint)
    resumed.step(30)
    for got, want in zip(state_arrays(resumed), state_arrays(simulation), strict=True):
        np.testing.assert_array_equal(got, want)


@needs_plugin
def test_a_query_between_steps_leaves_the_trajectory_alone():
    """A query after a change of kT recomputes the forces (a plain evaluation, mark 0) and
    keeps nothing: the kernel's a(t) stays the step's."""
    runs = []
    for query in (False, True):
        model = _fluid()
        simulation = dpd.create_simulation(model, dt=0.01, platform="CPU")
        simulation.step(10)
        if query:
            simulation.context.setParameter("dpd_kT", 2.0)
            simulation.context.getState(getForces=True)
            simulation.context.setParameter("dpd_kT", 1.0)
            simulation.context.getState(getForces=True, getEnergy=True)
        simulation.step(10)
        runs.append(state_arrays(simulation))
    for got, want in zip(*runs, strict=True):
        np.testing.assert_array_equal(got, want)


@needs_plugin
def test_a_predicted_evaluation_outside_the_step_is_refused_by_name():
    model = _fluid()
    simulation = dpd.create_simulation(model, dt=0.01, platform="Reference")
    simulation.step(2)
    simulation.context.setParameter("dpd_step", 9)
    simulation.context.setParameter("dpd_evaluation", 2)
    with pytest.raises(openmm.OpenMMException, match="predicted evaluation without the a"):
        simulation.context.getState(getForces=True)
