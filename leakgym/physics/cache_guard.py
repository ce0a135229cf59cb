"""Drops numba's cached machine code of the physics modules when any physics source changed.

numba keys a cached function on its own file's time stamp only. The functions and module
constants it takes from other files are compiled in, and a change to those files is not seen
(numba's documentation, "Cache invalidation fails to recognize changes in functions defined
in a different file"; numba issue #9483). The kernel in ``kernel.py`` inlines functions and
column indices from the other ``physics`` modules, so an update that changes only, say,
``noise.py`` or ``model_params.py`` (a ``git pull`` in an editable install) would go on running
the old kernel, silently. On import, :func:`drop_stale_kernels` hashes every ``physics/*.py``.
When the digest differs from the one stored beside the cache, it removes the cached entries
of those modules, and numba compiles them again on first use.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

DIGEST_FILE = "leakgym-physics-sources.sha256"
_CACHE_SUFFIXES = (".nbi", ".nbc")


def sources_digest(folder: Path) -> str:
    """sha256 of the names and contents of the ``*.py`` files in ``folder``."""
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def cache_folder(folder: Path) -> Path | None:
    """Where numba caches the functions of a module in ``folder``: the first of its cache
    locators that accepts the folder (``NUMBA_CACHE_DIR``, then ``__pycache__``, then the
    user-wide cache), or None where numba would not cache there."""
    try:
        from numba.core.caching import CacheImpl
    except ImportError:  # numba's layout moved: nothing to guard
        return None
    source = str(folder / "kernel.py")
    for locator_class in CacheImpl._locator_classes:
        locator = locator_class.from_function(sources_digest, source)
        if locator is not None:
            return Path(locator.get_cache_path())
    return None


def drop_stale(folder: Path, cache: Path) -> list[str]:
    """Remove the cache entries of ``folder``'s modules from ``cache`` unless the digest stored
    there matches the sources; store the new digest. Returns the names removed."""
    digest = sources_digest(folder)
    stamp = cache / DIGEST_FILE
    try:
        if stamp.read_text().strip() == digest:
            return []
    except OSError:
        pass  # no digest yet: entries from before the guard may be stale too
    modules = tuple(f"{path.stem}." for path in folder.glob("*.py"))
    removed = []
    if cache.is_dir():
        for entry in cache.iterdir():
            if entry.name.startswith(modules) and entry.suffix in _CACHE_SUFFIXES:
                try:
                    entry.unlink()
                    removed.append(entry.name)
                except FileNotFoundError:  # another process removed it first
                    pass
    cache.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=cache, prefix=DIGEST_FILE, suffix=".tmp")
    with os.fdopen(handle, "w") as out:
        out.write(digest + "\n")
    os.replace(temporary, stamp)  # atomic: a reader sees the old digest or the new one
    return removed


def drop_stale_kernels() -> list[str]:
    """:func:`drop_stale` for this package's ``physics`` folder and numba's cache of it. A
    cache that cannot be read or written is left alone (numba then does not cache there either)."""
    folder = Path(__file__).resolve().parent
    try:
        cache = cache_folder(folder)
        return drop_stale(folder, cache) if cache is not None else []
    except OSError:
        return []
