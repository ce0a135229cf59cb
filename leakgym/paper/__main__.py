"""``python -m leakgym.paper``: see :mod:`leakgym.paper.cli`."""

import sys

from .cli import main

sys.exit(main())
