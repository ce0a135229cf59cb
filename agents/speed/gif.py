"""Animated GIF of an episode's rendered frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leakgym.io.atomic import atomic_open


def save_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """An animated GIF of rgb_array frames (Pillow, which matplotlib depends on)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    with atomic_open(path, "wb") as handle:
        images[0].save(
            handle, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0
        )
