"""openmm-dpd: dissipative particle dynamics for OpenMM, with the λ-predictor velocity Verlet."""

from .forces import PairForce, conservative_force
from .integrator import DPDVerletIntegrator
from .model import DPDModel, build_system, create_simulation, particle_masses, standard_fluid
from .observables import (
    Estimate,
    ObservableReporter,
    degrees_of_freedom,
    estimate,
    kinetic_temperature,
)
from .params import DPDParameters, PairParameters
from .units import kelvin, to_quantity, to_reduced

__all__ = [
    "DPDModel",
    "DPDParameters",
    "DPDVerletIntegrator",
    "Estimate",
    "ObservableReporter",
    "PairForce",
    "PairParameters",
    "build_system",
    "conservative_force",
    "create_simulation",
    "degrees_of_freedom",
    "estimate",
    "kelvin",
    "kinetic_temperature",
    "particle_masses",
    "standard_fluid",
    "to_quantity",
    "to_reduced",
]

__version__ = "0.1.0"
