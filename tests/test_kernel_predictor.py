"""The drift, predictor and kick made by the native pair kernel (DPDVerletIntegrator's
``predictor="auto"``): which Systems get it, its per-DOF passes (one for the fused fluid, two
beside the script's own form where other forces act), the same trajectory as the script's own
form bit for bit, and checkpoints restored exactly into the same or a new Context (the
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


def _fluid(shear_rate=0.0, fused=True):
    return dpd.standard_fluid(box=5.0, seed=2, fused=fused, shear_rate=shear_rate)


@needs_plugin
def test_the_fused_fluid_steps_in_one_per_dof_pass_and_the_rest_in_the_script_form():
    fused = dpd.create_simulation(_fluid(), platform="Reference")
    assert fused.integrator._kernel_predictor
    assert _per_dof_passes(fused.integrator) == 1
    for model, kwargs in (
        (dpd.suspension(dpd.sphere(1.0, "W"), 1, box=6.0, seed=1, fused=True), {}),
        (_fluid(), {"scheme": "self-consistent"}),
        (_fluid(), {"route": "numba"}),
    ):
        other = dpd.create_simulation(model, platform="Reference", **kwargs)
        assert not other.integrator._kernel_predictor
        assert _per_dof_passes(other.integrator) >= 4


def _branch_passes(integrator, condition: str) -> int:
    """Per-DOF passes inside the if-block opened by ``condition``."""
    passes, inside = 0, False
    for k in range(integrator.getNumComputations()):
        kind, _, expression = integrator.getComputationStep(k)
        if kind == openmm.CustomIntegrator.IfBlockStart and expression == condition:
            inside = True
        elif kind == openmm.CustomIntegrator.BlockEnd:
            inside = False
        elif kind in PER_DOF and inside:
            passes += 1
    return passes


@needs_plugin
@pytest.mark.parametrize(
    "platform, kernel_steps",
    [("Reference", 1.0), ("CPU", 1.0), pytest.param("OpenCL", 0.0, marks=needs_opencl)],
)
def test_the_split_path_has_the_kernel_step_beside_the_script_form_and_the_platform_picks(
    platform, kernel_steps
):
    """Where other forces act (the split path's CustomNonbondedForce), the kernel's drift and
    kick take the integrator's a: two per-DOF passes on the host platforms, the script's own
    five on the GPU platforms, where taking a would cross to the host and back."""
    simulation = dpd.create_simulation(_fluid(fused=False), platform=platform)
    integrator = simulation.integrator
    assert integrator._kernel_steps and not integrator._kernel_predictor
    assert _per_dof_passes(integrator) == 0
    assert _branch_passes(integrator, "dpd_kernel_steps > 0.5") == 2
    assert _branch_passes(integrator, "dpd_kernel_steps < 0.5") == 5
    assert simulation.context.getParameter("dpd_kernel_steps") == kernel_steps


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


def _kernel_and_script_forms(platform, shear_rate, fused=True, **properties):
    """(positions, velocities) after 100 steps at Δt = 0.01 from one state, with the kernel
    step and with the script's own form."""
    model = _fluid(shear_rate, fused)
    precision = {"precision": properties["Precision"]} if "Precision" in properties else {}
    simulation = dpd.create_simulation(model, dt=0.01, platform=platform, **precision)
    context, integrator = _twin_with_script_predictor(simulation, model, platform, **properties)
    simulation.step(100)
    integrator.step(100)
    twin = context.getState(getPositions=True, getVelocities=True)
    script = (twin.getPositions(asNumpy=True)._value, twin.getVelocities(asNumpy=True)._value)
    return state_arrays(simulation)[:2], script


@needs_plugin
@pytest.mark.parametrize(
    "platform", ["Reference", "CPU", pytest.param("OpenCL", marks=needs_opencl)]
)
@pytest.mark.parametrize("shear_rate", [0.0, 0.3])
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "split"])
def test_the_kernel_step_runs_the_script_forms_trajectory_bit_for_bit(platform, shear_rate, fused):
    """The kernel's drift and kick round as the script's passes do (dpd_verlet.h), and its
    predictor as the script's: 100 steps of either form are the same numbers (on OpenCL in
    double precision; the split path there runs the script's own branch).  The split twin's
    CustomNonbondedForce sums on one thread, as the deterministic run's does: OpenMM's CPU
    platform sums it in single precision, in an order that changes with the threads."""
    properties = {"Precision": "double"} if platform == "OpenCL" else {}
    if platform == "CPU" and not fused:
        properties["Threads"] = "1"
    kernel, script = _kernel_and_script_forms(platform, shear_rate, fused, **properties)
    for got, want in zip(kernel, script, strict=True):
        np.testing.assert_array_equal(got, want)


@needs_opencl
def test_the_kernels_mixed_precision_drift_is_as_accurate_as_the_scripts():
    """OpenCL's mixed precision keeps positions as posq + posqCorrection: the kernel's drift
    keeps both, so its 100 steps lie as close to a double-precision run as the script form's
    (measured: 3.3e-6 and 3.3e-6 of the box; float positions alone would not)."""
    model = _fluid(0.3)
    exact = dpd.create_simulation(model, dt=0.01, platform="OpenCL", precision="double")
    kernel = dpd.create_simulation(_fluid(0.3), dt=0.01, platform="OpenCL", precision="mixed")
    state = exact.context.getState(getPositions=True, getVelocities=True, getParameters=True)
    kernel.context.setState(state)
    script, script_integrator = _twin_with_script_predictor(
        exact, model, "OpenCL", Precision="mixed"
    )
    for stepper in (exact, kernel, script_integrator):
        stepper.step(100)
    box = exact.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
    want = state_arrays(exact)[0]
    ends = [
        context.getState(getPositions=True).getPositions(asNumpy=True)._value
        for context in (kernel.context, script)
    ]
    gaps = [_lattice_gap(want, end, box) for end in ends]
    assert gaps[0] < 2 * gaps[1]


@needs_plugin
@pytest.mark.parametrize(
    "platform", ["Reference", "CPU", pytest.param("OpenCL", marks=needs_opencl)]
)
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "split"])
def test_a_checkpoint_loaded_into_a_new_context_continues_bit_for_bit(platform, fused):
    """The new Context's kernel takes the integrator's a(t), which equals the one it would have
    kept (on OpenCL: computed as OpenMM's CustomIntegrator computes f/m)."""
    extra = {"precision": "double"} if platform == "OpenCL" else {}
    model = _fluid(0.3, fused)
    simulation = dpd.create_simulation(model, dt=0.01, platform=platform, **extra)
    simulation.step(30)
    checkpoint = simulation.context.createCheckpoint()
    simulation.step(30)
    resumed = dpd.create_simulation(_fluid(0.3, fused), dt=0.01, platform=platform, **extra)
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
