"""How big a run fits: the memory a System of N beads needs, estimated before anything is
allocated, against what this machine has available.

Measured peak resident memory of a built standard fluid with its Simulation, a few steps and
a pressure reporter (`python -m openmm_dpd.bench memory --json docs/performance-memory.json`,
this project's 2-core machine), divided by N: 4.5-4.8 KiB per bead at N = 24000, 1.8-2.2 at
192000 and 1.8 at 1.5 million, on the split and the fused pair path alike (about 100 MiB of
imports dominate at small N).  The estimate rounds that up to 2 KiB per bead plus 256 MiB,
and a size whose estimate exceeds the memory available now (``MemAvailable``) is refused
before a single array is made, with a message that names the count, the memory and what
asked for it.  OpenMM numbers particles with 32-bit integers, so 2**31 − 1 is a hard limit
on any machine.
"""

from __future__ import annotations

import math
import os

from .errors import InputError

__all__ = ["BYTES_PER_BEAD", "available_bytes", "check_bead_count", "estimated_bytes"]

BYTES_PER_BEAD = 2048
FIXED_BYTES = 256 * 2**20
MAX_PARTICLES = 2**31 - 1


def available_bytes() -> int:
    """Memory this process can still take without swapping: ``MemAvailable`` of
    /proc/meminfo, or the free physical pages where there is no /proc."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def estimated_bytes(n_beads: float) -> float:
    """Peak memory of a run of ``n_beads`` beads (see the module docstring)."""
    return FIXED_BYTES + BYTES_PER_BEAD * float(n_beads)


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.3g} GiB"


def check_bead_count(n_beads: float, cause: str, fix: str) -> int:
    """``n_beads`` as an int if a run of that size fits in this machine's memory, else a
    ValueError naming ``cause`` (the key, flag or argument that set the size), the count,
    the memory it needs and ``fix`` (what to change)."""
    n = float(n_beads)
    if not math.isfinite(n) or n < 0:
        raise InputError(f"{cause}: gives {n_beads} beads, which is no count; {fix}")
    need = estimated_bytes(n)
    if n > MAX_PARTICLES:
        raise InputError(
            f"{cause}: {n:.3g} beads would need about {_gib(need)}, and OpenMM holds at most "
            f"{MAX_PARTICLES:,} particles; {fix}"
        )
    have = available_bytes()
    if need > have:
        raise InputError(
            f"{cause}: {n:,.0f} beads would need about {_gib(need)} "
            f"({BYTES_PER_BEAD // 1024} KiB per bead), more than the {_gib(have)} this "
            f"machine has available; {fix}"
        )
    return round(n)
