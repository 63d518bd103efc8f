"""Beyond one machine: a scene exported to LAMMPS, the distributed DPD engine, and the LAMMPS
run read back into this package's summary, so the two runs compare key for key.

- :mod:`.lammps_data`: the data file (written, and read back for the faithfulness test);
- :mod:`.lammps_deck`: the input script, with the conversions of conventions and the
  differences from this package's run as comments;
- :mod:`.lammps`: :func:`export_lammps`, from the built scene to the files, and the refusals;
- :mod:`.lammps_run`: finding LAMMPS (``mpiexec``, ``lmp``) and running a deck;
- :mod:`.lammps_summary`: :func:`summarize_lammps` (the run's outputs into ``summary.json``)
  and :func:`load_trajectory`.

This room knows scenes, models and the summary layout; it knows nothing of the run loop.
"""

from .lammps import EXPORT_FILE, ExportError, LammpsExport, export_lammps, initial_state
from .lammps_data import LammpsData, read_data, write_data
from .lammps_run import INSTALL_HINT, LammpsNotFoundError, find_lammps, open_lammps, run_lammps
from .lammps_summary import load_trajectory, summarize_lammps

__all__ = [
    "EXPORT_FILE",
    "INSTALL_HINT",
    "ExportError",
    "LammpsData",
    "LammpsExport",
    "LammpsNotFoundError",
    "export_lammps",
    "find_lammps",
    "initial_state",
    "load_trajectory",
    "open_lammps",
    "read_data",
    "run_lammps",
    "summarize_lammps",
    "write_data",
]
