"""The oldest torch that loads untrusted files safely, and the check that refuses older ones.

``torch.load(weights_only=True)`` could still run code up to torch 2.5.1 (CVE-2025-32434),
and torch before 2.10 has a memory-corruption bug in the same loader (CVE-2026-24747). The
package requires ``torch>=2.10``; this check covers an older torch that is present anyway
(installed into an existing environment with ``--no-deps``, say).
"""

from __future__ import annotations

import os
import re

from .errors import CheckpointError

SAFE_TORCH = (2, 10, 0)


def torch_release(version: str) -> tuple[int, int, int] | None:
    """``"2.13.0+cpu"`` -> ``(2, 13, 0)``; None for a version string that does not start with a release."""
    match = re.match(r"\s*(\d+)\.(\d+)(?:\.(\d+))?", str(version))
    if not match:
        return None
    return int(match[1]), int(match[2]), int(match[3] or 0)


def require_safe_torch(path: str | os.PathLike, what: str = "checkpoint") -> None:
    """Raise :class:`CheckpointError` before ``path`` is loaded if this torch is older than
    :data:`SAFE_TORCH` (its loader can run code or corrupt memory on a crafted file)."""
    import torch

    release = torch_release(torch.__version__)
    if release is None or release < SAFE_TORCH:
        floor = ".".join(map(str, SAFE_TORCH))
        raise CheckpointError(
            f"refusing to load the {what} {os.fspath(path)!r} with torch {torch.__version__}: torch before "
            f"{floor} can run code or corrupt memory while loading a crafted file (CVE-2025-32434, "
            f"CVE-2026-24747); upgrade with: pip install 'torch>={floor}'"
        )
