#!/usr/bin/env python
"""Train and evaluate leakgym's detectors and speed policies (run with --help for commands)."""

import os
import sys

# The detectors' small dense solves gain nothing from BLAS threads, and on a 2-core machine
# those threads fight numba's and torch's for the cores (measured: 10x slower calibration).
# Set before numpy loads; an explicit user setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from leakgym_agents.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
