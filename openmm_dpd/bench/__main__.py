"""``python -m openmm_dpd.bench``: the benchmarks' command line."""

import sys

from . import main

sys.exit(main())
