"""Integrity checks of files read back: SHA-256 digests and zip archives' CRC-32s."""

from __future__ import annotations

import hashlib
import os
import zipfile
import zlib
from typing import BinaryIO


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def zip_damage(path: str | os.PathLike | BinaryIO) -> str | None:
    """What is wrong with the zip archive at ``path``, a path or a binary file object (None:
    every entry reads back and matches its CRC-32). ``torch.save`` files and stable-baselines3
    models are zips, and neither
    ``torch.load`` nor SB3 checks the CRCs, so a flipped byte would otherwise load silently."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except zipfile.BadZipFile as exc:
        return f"not a readable zip archive ({exc})"
    except (OSError, EOFError, ValueError, zlib.error, NotImplementedError) as exc:
        return f"a damaged zip archive ({type(exc).__name__}: {exc})"
    if bad is not None:
        return f"damaged: its entry {bad!r} fails its CRC-32 check"
    return None
