"""What a run writes to disk or keeps for later: the full-precision state record that the
quaternion replay reads, the mdtraj trajectory, the CSV of observables and the JSON summary."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import openmm

__all__ = ["StateRecord", "StateRecorder", "load_state_record"]


@dataclass
class StateRecord:
    """Consecutive steps of a run at full precision: steps (K,), positions, velocities and the
    integrator's accelerations a (K, N, 3), with the step length and λ that made them."""

    steps: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    dt: float
    lambda_: float

    def save(self, path: str | os.PathLike) -> None:
        """Write an ``.npz`` file that :func:`load_state_record` reads back."""
        np.savez(
            path,
            steps=self.steps,
            positions=self.positions,
            velocities=self.velocities,
            accelerations=self.accelerations,
            dt=self.dt,
            lambda_=self.lambda_,
        )


def load_state_record(path: str | os.PathLike) -> StateRecord:
    """Read a record written by :meth:`StateRecord.save`."""
    with np.load(path) as data:
        return StateRecord(
            steps=data["steps"],
            positions=data["positions"],
            velocities=data["velocities"],
            accelerations=data["accelerations"],
            dt=float(data["dt"]),
            lambda_=float(data["lambda_"]),
        )


class StateRecorder:
    """An OpenMM reporter that keeps every step's unwrapped positions, velocities and the
    integrator's per-DOF accelerations ``a`` in float64 (a trajectory file's float32 would
    turn into force errors of 2 m δx/Δt² when constraint forces are inferred from it).

    It costs three N × 3 copies per step; meant for replaying a stretch of a run
    (:func:`openmm_dpd.quaternion.replay`), not for long production runs.
    """

    def __init__(self) -> None:
        self._steps: list[int] = []
        self._positions: list[np.ndarray] = []
        self._velocities: list[np.ndarray] = []
        self._accelerations: list[np.ndarray] = []
        self._integrator = None

    def describeNextReport(self, simulation) -> dict:
        return {"steps": 1, "periodic": False, "include": ["positions", "velocities"]}

    def report(self, simulation, state: openmm.State) -> None:
        self._integrator = simulation.integrator
        self._steps.append(simulation.currentStep)
        self._positions.append(state.getPositions(asNumpy=True)._value.copy())
        self._velocities.append(state.getVelocities(asNumpy=True)._value.copy())
        self._accelerations.append(np.array(simulation.integrator.getPerDofVariableByName("a")))

    def record(self) -> StateRecord:
        """What was kept so far."""
        if len(self._steps) < 3:
            raise ValueError("a state record needs at least 3 consecutive steps; run longer")
        return StateRecord(
            steps=np.array(self._steps),
            positions=np.array(self._positions),
            velocities=np.array(self._velocities),
            accelerations=np.array(self._accelerations),
            dt=float(self._integrator.getStepSize()._value),
            lambda_=float(self._integrator.getGlobalVariableByName("lambda_")),
        )
