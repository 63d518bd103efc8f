"""The package's exceptions for bad input: one base type, so that a caller (the command line)
can tell a user's mistake, whose message names the problem and the fix, from a bug.

Each is also the built-in exception a Python user would expect (``ValueError`` for a bad
value, ``TypeError`` for a wrong unit, ``KeyError`` for an unknown name, ``RuntimeError`` for
something this machine lacks), so ``except ValueError`` keeps working.  Anything else that
escapes the package is a bug.
"""

from __future__ import annotations

__all__ = ["InputError", "SetupError", "UnitError", "UnitsWarning", "UnknownNameError"]


class InputError(ValueError):
    """A value the user gave is out of range, inconsistent or unsupported."""


class UnitError(InputError, TypeError):
    """A value has the wrong physical dimension, or is not a number at all."""


class UnknownNameError(InputError, KeyError):
    """A name (bead type, pair, variable) that is not defined."""

    def __str__(self) -> str:  # a KeyError's str() quotes its message; this one reads as text
        return str(self.args[0]) if self.args else ""


class SetupError(InputError, RuntimeError):
    """What the run asks for needs something this installation lacks (a plugin, a driver,
    a compiler, a program): the message says what to install."""


class UnitsWarning(UserWarning):
    """A value converted to reduced units lies far outside what DPD uses (a time step in
    femtoseconds, a temperature in kelvin as a bare number): most likely a unit slip.  The
    value is still used as given; filter this category to silence it."""
