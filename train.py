#!/usr/bin/env python
"""Train and evaluate leakgym's detectors and speed policies (run with --help for commands)."""

import sys

from leakgym.cli import main

if __name__ == "__main__":
    sys.exit(main())
