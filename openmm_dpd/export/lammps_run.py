"""Finding LAMMPS and running an exported deck: ``mpiexec -n R lmp -in in.<name>`` in the
deck's folder, with the ``lmp`` and ``mpiexec`` of the PyPI ``lammps[mpi]`` wheel (this
environment's ``bin``) or, failing that, the ones on PATH.  Where LAMMPS is missing the error
says how to install it; the export itself needs none of this."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from ..errors import InputError, SetupError

__all__ = ["INSTALL_HINT", "LammpsNotFoundError", "find_lammps", "open_lammps", "run_lammps"]

INSTALL_HINT = (
    'pip install -e ".[lammps]" (the PyPI lammps[mpi] wheel, which brings lmp and mpiexec), '
    "or put a LAMMPS build's lmp and its MPI's mpiexec on PATH"
)


class LammpsNotFoundError(SetupError):
    """LAMMPS (``lmp``) or ``mpiexec`` is not installed; the message says how to get it."""


def find_lammps() -> tuple[str, str]:
    """The ``mpiexec`` and ``lmp`` to run a deck with: this environment's, else PATH's.
    ``mpiexec`` is taken from ``lmp``'s folder where it has one (the wheel's MPICH: an
    Open MPI ``mpiexec`` cannot start it)."""
    here = Path(sys.prefix) / "bin"
    lmp = here / "lmp" if (here / "lmp").is_file() else shutil.which("lmp")
    if lmp is None:
        raise LammpsNotFoundError(f"LAMMPS is not installed here (no lmp): {INSTALL_HINT}")
    beside = Path(lmp).parent / "mpiexec"
    mpiexec = beside if beside.is_file() else shutil.which("mpiexec")
    if mpiexec is None:
        raise LammpsNotFoundError(f"no mpiexec beside {lmp} or on PATH: {INSTALL_HINT}")
    return str(mpiexec), str(lmp)


def _environment() -> dict[str, str]:
    """The user's environment, without the OpenMP spin count this package sets for its own
    kernel (LAMMPS should run as it would on its own)."""
    from .. import _kernels

    environment = dict(os.environ)
    if _kernels.spin_count_is_ours():
        environment.pop("GOMP_SPINCOUNT", None)
    return environment


def run_lammps(
    directory: str | Path,
    input_file: str,
    ranks: int = 2,
    variables: dict[str, int] | None = None,
    timeout: float | None = None,
) -> subprocess.CompletedProcess:
    """Run ``mpiexec -n ranks lmp -in input_file [-var name value ...]`` in ``directory``;
    raise RuntimeError with the end of LAMMPS's output if it fails."""
    if ranks < 1:
        raise InputError(f"ranks = {ranks}: run LAMMPS on at least 1 MPI rank")
    mpiexec, lmp = find_lammps()
    command = [mpiexec, "-n", str(ranks), lmp, "-in", input_file]
    for key, value in (variables or {}).items():
        command += ["-var", key, str(value)]
    done = subprocess.run(
        command,
        cwd=directory,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_environment(),
    )
    if done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-15:])
        raise RuntimeError(
            f"LAMMPS failed in {directory} (exit status {done.returncode}): "
            f"{' '.join(command)}\n{tail}"
        )
    return done


def open_lammps(cmdargs: list[str]):
    """A LAMMPS instance of the Python module (``lammps.lammps(cmdargs=...)``), or None
    where the module is not installed.  The PyPI wheel links MPI; the ``mpich`` wheel puts
    libmpi in the lib folder of the environment it was installed in, which the loader does not
    search, so it is preloaded from there when present: this environment's, or the base one's
    for a venv over the system's packages."""
    import ctypes
    import glob

    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        for path in glob.glob(os.path.join(prefix, "lib", "libmpi.so.12")):
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
    try:
        from lammps import lammps

        return lammps(cmdargs=cmdargs)
    except (ImportError, OSError):
        return None
