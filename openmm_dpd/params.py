"""Bead types and symmetric type-pair parameters (a, γ, r_c), validated; σ from kT.

σ_ij is never stored: it follows from the fluctuation–dissipation relation σ² = 2 γ k_BT
wherever it is needed, so it cannot drift away from γ and kT.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from openmm import unit

from .errors import InputError, UnknownNameError
from .units import to_reduced, warn_if_unusual

__all__ = ["DPDParameters", "PairParameters"]

_PAIR_KEYS = ("a", "gamma", "r_cut")


@dataclass(frozen=True)
class PairParameters:
    """One type pair: repulsion a [energy/length], friction γ [mass/time], cutoff r_c [length]."""

    a: float
    gamma: float
    r_cut: float = 1.0


def _checked_pair(pair: tuple[str, str], a, gamma, r_cut) -> PairParameters:
    name = f"pair {pair}"
    a, gamma, r_cut = (
        to_reduced(a, "force", f"a of {name}"),
        to_reduced(gamma, "friction", f"gamma of {name}"),
        to_reduced(r_cut, "length", f"r_cut of {name}"),
    )
    if not all(math.isfinite(x) for x in (a, gamma, r_cut)):
        raise InputError(f"{name}: a, gamma and r_cut must be finite, got {a}, {gamma}, {r_cut}")
    if a < 0:
        raise InputError(f"{name}: repulsion a = {a} is negative; DPD's a_ij must be >= 0")
    if gamma < 0:
        raise InputError(
            f"{name}: friction gamma = {gamma} is negative; use gamma >= 0 "
            "(gamma = 0 switches the thermostat off for this pair)"
        )
    if r_cut <= 0:
        raise InputError(f"{name}: cutoff r_cut = {r_cut} must be > 0 (the DPD unit is r_c = 1)")
    return PairParameters(a, gamma, r_cut)


class DPDParameters:
    """Bead types with masses, k_BT, and a symmetric table of pair parameters.

    Pair keys are unordered: ``params["A", "B"]`` is ``params["B", "A"]``.

    >>> p = DPDParameters(kT=1.0)
    >>> p.add_type("W", mass=1.0)
    >>> p["W", "W"] = dict(a=25.0, gamma=4.5)
    >>> round(p.sigma("W", "W"), 12)
    3.0
    """

    def __init__(
        self,
        kT: float | unit.Quantity = 1.0,
        types: Mapping[str, float | unit.Quantity] | None = None,
    ) -> None:
        self.kT = kT
        self._masses: dict[str, float] = {}
        self._pairs: dict[tuple[str, str], PairParameters] = {}
        for name, mass in (types or {}).items():
            self.add_type(name, mass)

    @property
    def kT(self) -> float:
        """Thermal energy k_BT [energy]; kT = 1 defines the reduced unit."""
        return self._kT

    @kT.setter
    def kT(self, value: float | unit.Quantity) -> None:
        kT = to_reduced(value, "kT", "kT")
        if not math.isfinite(kT) or kT < 0:
            raise InputError(f"kT = {kT} must be finite and >= 0")
        warn_if_unusual(kT, "kT", "kT", value)
        self._kT = kT

    def add_type(self, name: str, mass: float | unit.Quantity = 1.0) -> None:
        """Declare a bead type with its mass [mass]."""
        if not isinstance(name, str) or not name:
            raise InputError(f"bead type names must be non-empty strings, got {name!r}")
        if name in self._masses:
            raise InputError(f"bead type {name!r} is already declared")
        mass = to_reduced(mass, "mass", f"mass of bead type {name!r}")
        if not math.isfinite(mass) or mass <= 0:
            raise InputError(f"bead type {name!r}: mass = {mass} must be > 0")
        self._masses[name] = mass

    @property
    def type_names(self) -> tuple[str, ...]:
        return tuple(self._masses)

    def mass(self, name: str) -> float:
        return self._masses[self._known(name)]

    def _known(self, name: str) -> str:
        if name not in self._masses:
            known = ", ".join(repr(t) for t in self._masses) or "none yet"
            raise UnknownNameError(
                f"unknown bead type {name!r} (declared: {known}); declare it with add_type()"
            )
        return name

    def _key(self, pair: tuple[str, str]) -> tuple[str, str]:
        if not (isinstance(pair, tuple) and len(pair) == 2):
            raise UnknownNameError(f"pair keys are two bead type names, got {pair!r}")
        first, second = (self._known(t) for t in pair)
        return (first, second) if first <= second else (second, first)

    def __setitem__(
        self, pair: tuple[str, str], values: Mapping[str, float | unit.Quantity]
    ) -> None:
        unknown = set(values) - set(_PAIR_KEYS)
        if unknown:
            raise UnknownNameError(
                f"pair {pair}: unknown parameter(s) {sorted(unknown)}; allowed: {_PAIR_KEYS}"
            )
        missing = {"a", "gamma"} - set(values)
        if missing:
            raise UnknownNameError(f"pair {pair}: missing parameter(s) {sorted(missing)}")
        key = self._key(pair)
        self._pairs[key] = _checked_pair(
            key, values["a"], values["gamma"], values.get("r_cut", 1.0)
        )

    def set_pair(
        self,
        first: str,
        second: str,
        *,
        a: float | unit.Quantity,
        gamma: float | unit.Quantity,
        r_cut: float | unit.Quantity = 1.0,
    ) -> None:
        """Set the parameters of one (unordered) type pair."""
        self[first, second] = dict(a=a, gamma=gamma, r_cut=r_cut)

    def __getitem__(self, pair: tuple[str, str]) -> PairParameters:
        key = self._key(pair)
        if key not in self._pairs:
            raise UnknownNameError(
                f"type pair {key} has no parameters; set params[{key[0]!r}, {key[1]!r}] = "
                "dict(a=..., gamma=..., r_cut=...)"
            )
        return self._pairs[key]

    def sigma(self, first: str, second: str) -> float:
        """Random-force amplitude σ = sqrt(2 γ k_BT) of a pair."""
        return math.sqrt(2.0 * self[first, second].gamma * self.kT)

    def type_index(self, bead_types: Iterable[str]) -> np.ndarray:
        """Indices into the tables for a sequence of bead type names (unknown names raise)."""
        lookup = {name: k for k, name in enumerate(self._masses)}
        names = list(bead_types)
        for name in set(names):
            self._known(name)
        return np.fromiter((lookup[t] for t in names), dtype=np.int64, count=len(names))

    def tables(self, used: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """(T, T) arrays ``a``, ``gamma``, ``r_cut`` over all declared types.

        Every pair of the ``used`` types (default: all) must have parameters; pairs involving
        an unused type are filled with zeros and never looked up.
        """
        names = self.type_names
        used_set = set(names if used is None else used)
        for name in used_set:
            self._known(name)
        out = {k: np.zeros((len(names), len(names))) for k in _PAIR_KEYS}
        for i, first in enumerate(names):
            for j, second in enumerate(names):
                if first in used_set and second in used_set:
                    pair = self[first, second]
                    for k in _PAIR_KEYS:
                        out[k][i, j] = getattr(pair, k)
        return out

    def max_cutoff(self, used: Iterable[str] | None = None) -> float:
        return float(np.max(self.tables(used)["r_cut"]))
