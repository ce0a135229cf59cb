"""The name the command-line tool was started under, for ``--help`` and usage lines."""

from __future__ import annotations

import os
import sys


def program_name(command: str | None = None) -> str:
    """``train.py`` when run from a checkout, ``leakgym`` as the installed console script.

    Parameters
    ----------
    command : str, optional
        A subcommand to append (``"policy"`` gives ``"leakgym policy"``).
    """
    base = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    name = base if base in ("train.py", "leakgym") else "leakgym"
    return f"{name} {command}" if command else name
