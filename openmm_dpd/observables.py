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

from . import _kernels
from .model import DPDModel, particle_masses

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
    """An OpenMM reporter that records kT (and, if asked, the pressure) every
    ``reportInterval`` steps.

    The pressure is p = (Σ m v² + tr W)/(3V) with W the pair virial of the step's own force
    evaluation — the positions and predictor velocities of that step — and the on-step
    velocities of velocity Verlet.
    """

    def __init__(self, model: DPDModel, reportInterval: int = 1, pressure: bool = False):
        if int(reportInterval) < 1:
            raise ValueError(f"reportInterval = {reportInterval} must be >= 1")
        self.model = model
        self.reportInterval = int(reportInterval)
        self.pressure = pressure
        system = model.system
        self._masses = particle_masses(system)
        self._dof = degrees_of_freedom(system)
        self.samples: dict[str, list[float]] = {"kT": []}
        if pressure:
            self.samples["pressure"] = []
            if model.pair is not None:
                model.pair.compute_virial = True

    def describeNextReport(self, simulation) -> dict:
        steps = self.reportInterval - simulation.currentStep % self.reportInterval
        include = ["velocities"]
        if self.pressure and self.model.pair is None:
            include.append("positions")
        return {"steps": steps, "periodic": None, "include": include}

    def report(self, simulation, state: openmm.State) -> None:
        velocities = state.getVelocities(asNumpy=True)._value
        if not np.all(np.isfinite(velocities)):
            raise FloatingPointError(
                f"velocities are not finite at step {simulation.currentStep}: the run blew up; "
                "use a smaller dt or lambda closer to 0.5"
            )
        kinetic = np.einsum("i,ij,ij->", self._masses, velocities, velocities)
        self.samples["kT"].append(float(kinetic / self._dof))
        if self.pressure:
            virial = self._virial(simulation, state)
            volume = float(np.prod(np.diag(state.getPeriodicBoxVectors(asNumpy=True)._value)))
            self.samples["pressure"].append(float((kinetic + np.trace(virial)) / (3.0 * volume)))

    def _virial(self, simulation, state: openmm.State) -> np.ndarray:
        pair = self.model.pair
        if pair is None:  # no pair force in the System: a virial-only kernel pass
            return _conservative_virial(self.model, state.getPositions(asNumpy=True)._value)
        step = int(simulation.context.getParameter("dpd_step"))
        if pair.last_step != step or pair.last_virial is None:
            raise RuntimeError(
                f"the pair virial belongs to step {pair.last_step}, the state to step {step}; "
                "the pressure must be read right after a step"
            )
        return pair.last_virial.sum(axis=0)

    def summary(self) -> dict[str, Estimate]:
        return {name: estimate(values) for name, values in self.samples.items()}


def _conservative_virial(model: DPDModel, positions: np.ndarray) -> np.ndarray:
    params = model.params
    used = set(model.bead_types)
    tables = params.tables(used)
    zeros = np.zeros_like(tables["gamma"])
    n = model.n_particles
    _, virial = _kernels.pair_forces(
        positions,
        np.zeros((n, 3)),
        params.type_index(model.bead_types),
        np.full(n, -1, np.int64),
        model.box_lengths,
        zeros,
        zeros,
        tables["a"],
        tables["r_cut"],
        0,
        0,
        1.0,
        True,
    )
    return virial[0]
