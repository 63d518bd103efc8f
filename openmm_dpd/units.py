"""Reduced DPD units ↔ OpenMM units, in one place.

The mapping: the cutoff r_c is 1 nm, the bead mass m is 1 Da, and k_BT is 1 kJ/mol (so the
thermostat temperature of kT = 1 is 1/R = 120.27 K).  The time unit sqrt(m r_c²/k_BT) is then
1 ps, and every DPD quantity carries the same number in OpenMM's units: a in kJ/mol/nm, γ in
Da/ps, velocities in nm/ps, pressure in kJ/mol/nm³.  Everything below takes either a bare
float, read as a reduced DPD number, or an ``openmm.unit.Quantity``, converted.
"""

from __future__ import annotations

import numpy as np
import openmm
from openmm import unit

__all__ = ["DIMENSIONS", "kelvin", "particle_masses", "to_quantity", "to_reduced"]

_R_KJ_PER_MOL_K = unit.MOLAR_GAS_CONSTANT_R.value_in_unit(unit.kilojoule_per_mole / unit.kelvin)

DIMENSIONS: dict[str, unit.Unit] = {
    "length": unit.nanometer,
    "mass": unit.dalton,
    "time": unit.picosecond,
    "energy": unit.kilojoule_per_mole,
    "force": unit.kilojoule_per_mole / unit.nanometer,
    "friction": unit.dalton / unit.picosecond,
    "velocity": unit.nanometer / unit.picosecond,
    "pressure": unit.kilojoule_per_mole / unit.nanometer**3,
    "rate": unit.picosecond**-1,
    "dimensionless": unit.dimensionless,
}


def kelvin(kT: float) -> unit.Quantity:
    """The OpenMM temperature whose k_BT is ``kT`` reduced energy units."""
    return (kT / _R_KJ_PER_MOL_K) * unit.kelvin


def to_reduced(value: float | unit.Quantity, dimension: str) -> float:
    """A reduced DPD number from a float (taken as reduced) or a Quantity (converted).

    ``dimension`` is a key of :data:`DIMENSIONS` or ``"kT"``; a temperature in kelvin is
    accepted for ``"kT"`` and turned into k_BT.  A Quantity of the wrong dimension raises
    TypeError naming both.
    """
    if not unit.is_quantity(value):
        try:
            return float(value)
        except (TypeError, ValueError):
            raise TypeError(f"expected a number for a {dimension}, got {value!r}") from None
    if dimension == "kT":
        if value.unit.is_compatible(unit.kelvin):
            return float(value.value_in_unit(unit.kelvin) * _R_KJ_PER_MOL_K)
        if not value.unit.is_compatible(unit.kilojoule_per_mole):
            raise TypeError(f"expected a temperature (K) or an energy (kJ/mol) for kT, got {value}")
        dimension = "energy"
    target = DIMENSIONS[dimension]
    if not value.unit.is_compatible(target):
        raise TypeError(f"expected a {dimension} (in {target}), got {value}")
    return float(value.value_in_unit(target))


def to_quantity(value: float, dimension: str) -> unit.Quantity:
    """The OpenMM Quantity for a reduced DPD number."""
    if dimension == "kT":
        return kelvin(value)
    return value * DIMENSIONS[dimension]


def particle_masses(system: openmm.System) -> np.ndarray:
    """Masses of all particles of ``system`` [mass]; virtual sites have 0."""
    return np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])
