"""Observables read from what the step already computed: kinetic temperature and pressure,
and honest error bars (standard errors with the correlation time, from pymbar).

The pressure uses the pair virial that the DPD pair force stores during the step's own force
evaluation (conservative + dissipative + random), so observing costs no extra force
evaluation; it is switched on only when a pressure is asked for.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import dataclass

import numpy as np
import openmm

from .model import DPDModel, particle_masses
from .stress import VOIGT, configurational_virial, refuse_constraints, stress_tensor

__all__ = [
    "Estimate",
    "ObservableReporter",
    "degrees_of_freedom",
    "estimate",
    "kinetic_temperature",
]


def degrees_of_freedom(system: openmm.System) -> int:
    """3 per massive particle, less constraints, less 3 for the conserved total momentum."""
    massive = int(np.count_nonzero(particle_masses(system)))
    return 3 * massive - system.getNumConstraints() - 3


def kinetic_temperature(velocities: np.ndarray, masses: np.ndarray, dof: int) -> float:
    """k_BT = Σ m v² / dof [energy]."""
    return float(np.einsum("i,ij,ij->", masses, velocities, velocities) / dof)


@dataclass(frozen=True)
class Estimate:
    """A time average with its standard error and the statistical inefficiency g it used."""

    mean: float
    stderr: float
    inefficiency: float
    n_samples: int


def _timeseries():
    # pymbar prints a banner about JAX on import; keep the CLI's output clean
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from pymbar import timeseries
    return timeseries


def estimate(samples) -> Estimate:
    """Mean and standard error sqrt(g · var / n), g = 1 + 2τ from pymbar's timeseries."""
    x = np.asarray(samples, dtype=float)
    n = len(x)
    if n < 2:
        raise ValueError("an error estimate needs at least 2 samples; run more steps")
    if np.ptp(x) == 0.0:
        return Estimate(float(x[0]), 0.0, 1.0, n)
    timeseries = _timeseries()
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        g = float(timeseries.statistical_inefficiency(x, fft=False))
    return Estimate(float(x.mean()), math.sqrt(g * x.var(ddof=1) / n), g, n)


class ObservableReporter:
    """An OpenMM reporter that records kT and, if asked, the pressure and the stress tensor
    every ``reportInterval`` steps.

    Pressure and stress use the pair virial of the step's own force evaluation (its positions
    and predictor velocities; no extra evaluation), the bond virial and the on-step
    velocities of velocity Verlet: σ = −(Σ m v ⊗ v + W)/V, p = −tr σ/3 (see
    :mod:`openmm_dpd.stress`).  The stress is stored as ``stress_xx`` … ``stress_yz``.
    """

    def __init__(
        self,
        model: DPDModel,
        reportInterval: int = 1,
        pressure: bool = False,
        stress: bool = False,
    ):
        if int(reportInterval) < 1:
            raise ValueError(f"reportInterval = {reportInterval} must be >= 1")
        self.model = model
        self.reportInterval = int(reportInterval)
        self.pressure = pressure
        self.stress = stress
        system = model.system
        self._masses = particle_masses(system)
        self._dof = degrees_of_freedom(system)
        self.samples: dict[str, list[float]] = {"kT": []}
        if pressure or stress:
            refuse_constraints(model)
            if model.pair is not None:
                model.pair.compute_virial = True
        if pressure:
            self.samples["pressure"] = []
        if stress:
            for name in VOIGT:
                self.samples[f"stress_{name}"] = []

    def describeNextReport(self, simulation) -> dict:
        steps = self.reportInterval - simulation.currentStep % self.reportInterval
        include = ["velocities"]
        if self.pressure or self.stress:
            include.append("positions")
        return {"steps": steps, "periodic": None, "include": include}

    def report(self, simulation, state: openmm.State) -> None:
        velocities = state.getVelocities(asNumpy=True)._value
        if not np.all(np.isfinite(velocities)):
            raise FloatingPointError(
                f"velocities are not finite at step {simulation.currentStep}: the run blew up; "
                "use a smaller dt or lambda closer to 0.5"
            )
        self.samples["kT"].append(kinetic_temperature(velocities, self._masses, self._dof))
        if not (self.pressure or self.stress):
            return
        step = int(simulation.context.getParameter("dpd_step")) if self.model.pair else None
        positions = state.getPositions(asNumpy=True)._value
        virial = configurational_virial(self.model, positions, step)
        volume = float(np.prod(np.diag(state.getPeriodicBoxVectors(asNumpy=True)._value)))
        sigma = stress_tensor(self._masses, velocities, virial, volume)
        if self.pressure:
            self.samples["pressure"].append(float(-np.trace(sigma) / 3.0))
        if self.stress:
            for name in VOIGT:
                a, b = ("xyz".index(name[0]), "xyz".index(name[1]))
                self.samples[f"stress_{name}"].append(float(sigma[a, b]))

    def summary(self) -> dict[str, Estimate]:
        return {name: estimate(values) for name, values in self.samples.items()}
