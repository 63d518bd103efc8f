"""The step's protocol between :class:`~openmm_dpd.integrator.DPDVerletIntegrator`'s script and
the native pair force, read from the one header that defines it
(``native/openmmapi/include/openmm_dpd/DPDProtocol.h``; a wheel installs a copy as
``openmm_dpd/_lib/DPDProtocol.h``, with or without a compiler, so the numba route has it too).

Every constant there becomes a module attribute here under its UPPER_SNAKE name, an
enumerator's with its enum's name after it: ``StepParameter`` → ``STEP_PARAMETER``,
``Plain`` → ``PLAIN_MARK``, ``KernelSteps`` → ``KERNEL_STEPS_FORM``, ``PairForceGroup`` →
``PAIR_FORCE_GROUP``.  Nothing here is a second copy: ``tests/test_protocol.py`` checks that
the plugin's SWIG module exports the same values and that no other file defines them.
"""

from __future__ import annotations

import re
from pathlib import Path

_HEADER = "DPDProtocol.h"
_SOURCE = Path(__file__).resolve().parents[1] / "native" / "openmmapi" / "include" / "openmm_dpd"
_STRING = re.compile(r'^constexpr const char\* (\w+) = "([^"]*)";$', re.M)
_NUMBER = re.compile(r"^constexpr int (\w+) = (\d+);$", re.M)
_ENUM = re.compile(r"^enum (\w+) \{([^}]*)\};$", re.M)


def header_path() -> Path:
    """The header: the checkout's where this package runs from one, else the wheel's copy."""
    for where in (_SOURCE / _HEADER, Path(__file__).parent / "_lib" / _HEADER):
        if where.exists():
            return where
    raise FileNotFoundError(
        f"openmm_dpd: the step's protocol ({_HEADER}) is neither in the checkout nor beside "
        "the plugin; reinstall the package (pip install -e . from its checkout)"
    )


def _snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", name).upper()


def read(text: str) -> dict[str, str | int]:
    """Every constant of the header's text, by its Python name."""
    values: dict[str, str | int] = {}
    for name, value in _STRING.findall(text):
        values[_snake(name)] = value
    for name, value in _NUMBER.findall(text):
        values[_snake(name)] = int(value)
    for enum, body in _ENUM.findall(text):
        for entry in body.split(","):
            member, value = (part.strip() for part in entry.split("="))
            values[f"{_snake(member)}_{_snake(enum)}"] = int(value)
    return values


CONSTANTS = read(header_path().read_text())
globals().update(CONSTANTS)
