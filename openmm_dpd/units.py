"""Reduced DPD units ↔ OpenMM units, in one place.

The mapping: the cutoff r_c is 1 nm, the bead mass m is 1 Da, and k_BT is 1 kJ/mol (so the
thermostat temperature of kT = 1 is 1/R = 120.27 K).  The time unit sqrt(m r_c²/k_BT) is then
1 ps, and every DPD quantity carries the same number in OpenMM's units: a in kJ/mol/nm, γ in
Da/ps, velocities in nm/ps, pressure in kJ/mol/nm³.  Everything below takes either a bare
float, read as a reduced DPD number, or an ``openmm.unit.Quantity``, converted.

A value that converts to a number far outside what DPD uses (a time step in femtoseconds,
k_BT in kelvin as a bare number) is almost always a unit slip: :func:`warn_if_unusual` says
so once per value, with a :class:`~openmm_dpd.errors.UnitsWarning`.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import openmm
from openmm import unit

from .errors import UnitError, UnitsWarning

__all__ = [
    "DIMENSIONS",
    "USUAL_RANGES",
    "kelvin",
    "particle_masses",
    "to_quantity",
    "to_reduced",
    "to_reduced_array",
    "warn_if_unusual",
]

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
    "area": unit.nanometer**2,
    "volume": unit.nanometer**3,
    "density": unit.nanometer**-3,  # beads per volume
    "stiffness": unit.kilojoule_per_mole / unit.nanometer**2,  # a bond's spring constant
    "dimensionless": unit.dimensionless,
}


def kelvin(kT: float) -> unit.Quantity:
    """The OpenMM temperature whose k_BT is ``kT`` reduced energy units."""
    return (kT / _R_KJ_PER_MOL_K) * unit.kelvin


def _target(value: unit.Quantity, dimension: str, name: str | None) -> tuple[unit.Unit, float]:
    """The unit to express ``value`` in and the factor after it (k_BT per kelvin for a
    temperature given as kT, else 1); a wrong dimension raises, naming ``name``."""
    prefix = f"{name}: " if name else ""
    if dimension == "kT":
        if value.unit.is_compatible(unit.kelvin):
            return unit.kelvin, _R_KJ_PER_MOL_K
        if not value.unit.is_compatible(unit.kilojoule_per_mole):
            what = "" if name else " for kT"
            raise UnitError(
                f"{prefix}expected a temperature (in K) or an energy (in kJ/mol){what}, got {value}"
            )
        return unit.kilojoule_per_mole, 1.0
    target = DIMENSIONS[dimension]
    if not value.unit.is_compatible(target):
        raise UnitError(f"{prefix}expected a {dimension} (in {target.get_symbol()}), got {value}")
    return target, 1.0


def to_reduced(value: float | unit.Quantity, dimension: str, name: str | None = None) -> float:
    """A reduced DPD number from a float (taken as reduced) or a Quantity (converted).

    ``dimension`` is a key of :data:`DIMENSIONS` or ``"kT"``; a temperature in kelvin is
    accepted for ``"kT"`` and turned into k_BT.  A Quantity of the wrong dimension, or a
    value that is no number, raises :class:`~openmm_dpd.errors.UnitError` naming the
    parameter ``name`` (when given) and the unit expected.
    """
    if not unit.is_quantity(value):
        try:
            return float(value)  # a bare number is reduced already: kept bit for bit
        except (TypeError, ValueError):
            prefix = f"{name}: " if name else ""
            raise UnitError(f"{prefix}expected a number for a {dimension}, got {value!r}") from None
    target, factor = _target(value, dimension, name)
    if factor == 1.0:
        return float(value.value_in_unit(target))
    return float(value.value_in_unit(target) * factor)


def to_reduced_array(value, dimension: str, name: str | None = None) -> np.ndarray:
    """A float array of reduced numbers from an array-like (taken as reduced), a Quantity
    wrapping one (a list, an array, ``Vec3`` rows), or a sequence of Quantities.

    Errors as in :func:`to_reduced`.
    """
    if unit.is_quantity(value):
        target, factor = _target(value, dimension, name)
        reduced = np.asarray(value.value_in_unit(target), dtype=float)
        return reduced * factor if factor != 1.0 else reduced
    try:
        # the common case, a bare array: exactly what np.asarray(value, float) gave before
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        pass
    # a Quantity inside (a list of lengths, rows of Quantity Vec3): convert item by item
    try:
        items = list(value)
    except TypeError:
        prefix = f"{name}: " if name else ""
        raise UnitError(f"{prefix}expected numbers for a {dimension}, got {value!r}") from None
    return np.array([to_reduced_array(item, dimension, name) for item in items], dtype=float)


# Reduced values outside these bands are warned about.  DPD's time step is 0.01-0.06 (Groot &
# Warren 1997); below 1e-3 nothing is gained but cost, and a step in femtoseconds lands there
# (0.04 fs = 4e-5 ps); above 0.2 the standard fluid's temperature runs away within a few
# hundred steps, and a bare number meant in fs lands there.  k_BT is the energy unit, ~1 by
# construction; a hundredfold off either way is no DPD fluid in these units, while a bare
# temperature in kelvin (300) lands far above.  kT = 0 is the athermal switch, not a slip.
USUAL_RANGES: dict[str, tuple[float, float, str]] = {
    "time": (1e-3, 0.2, "DPD time steps are typically 0.01-0.06"),
    "kT": (1e-2, 1e2, "DPD's k_BT is typically ~1: it is the energy unit"),
}

_PACKAGE = str(Path(__file__).resolve().parent)
_warned: set[tuple[str, str, float]] = set()


def _caller_stacklevel() -> int:
    """The stacklevel of the first frame outside this package, so that a warning points at
    the user's line that gave the value, however deep the package passed it on."""
    frame, level = sys._getframe(1), 1  # the function that warns is stacklevel 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(_PACKAGE):
        frame, level = frame.f_back, level + 1
    return level


def warn_if_unusual(reduced: float, dimension: str, name: str, given=None) -> None:
    """Warn (:class:`~openmm_dpd.errors.UnitsWarning`, once per parameter and value) when
    ``reduced`` lies outside :data:`USUAL_RANGES` for ``dimension`` ("time" or "kT").

    ``given`` is the value as the caller passed it (a Quantity is named in the message).
    The value is used as given: the warning never changes a run.
    """
    low, high, usual = USUAL_RANGES[dimension]
    if not (reduced and (reduced < low or reduced > high)):
        return
    key = (dimension, name, reduced)
    if key in _warned:  # a sweep or a long run builds the same value many times: say it once
        return
    _warned.add(key)
    unit_of = "k_BT in kJ/mol" if dimension == "kT" else DIMENSIONS[dimension].get_symbol()
    source = f" (from {given})" if unit.is_quantity(given) else ""
    hint = ""
    if dimension == "kT" and not unit.is_quantity(given) and reduced > high:
        hint = (
            f"; a temperature in kelvin must be a Quantity: {reduced:g} * unit.kelvin is "
            f"kT = {reduced * _R_KJ_PER_MOL_K:.4g}"
        )
    elif dimension == "time" and reduced < low:
        hint = "; the time unit is 1 ps: DPD's dt = 0.04 is 0.04 * unit.picosecond (40 fs)"
    elif dimension == "time" and not unit.is_quantity(given):
        hint = "; a bare number is read in ps: a step in fs must be a Quantity (40 fs is 0.04)"
    warnings.warn(
        f"{name} = {reduced:g} in reduced units ({unit_of}){source} is far outside DPD's usual "
        f"range ({usual}; warned outside [{low:g}, {high:g}]){hint}; it is used as given",
        UnitsWarning,
        stacklevel=_caller_stacklevel(),
    )


def to_quantity(value: float, dimension: str) -> unit.Quantity:
    """The OpenMM Quantity for a reduced DPD number."""
    if dimension == "kT":
        return kelvin(value)
    return value * DIMENSIONS[dimension]


def particle_masses(system: openmm.System) -> np.ndarray:
    """Masses of all particles of ``system`` [mass]; virtual sites have 0."""
    return np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])
