"""TensorBoard scalars of a training run, when the optional tensorboard package imports."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Mapping


class TensorBoard:
    """TensorBoard scalars if ``torch.utils.tensorboard`` imports (tensorboard is optional)."""

    def __init__(self, directory: Path, enabled: bool) -> None:
        self.writer = None
        self.reason = "disabled in the config"
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:
                self.reason = f"tensorboard is not installed ({exc}); pip install tensorboard to enable it"
            else:
                self.writer = SummaryWriter(log_dir=os.fspath(directory))
                self.reason = ""

    def scalars(self, step: int, values: Mapping[str, float], prefix: str) -> None:
        if self.writer is not None:
            for key, value in values.items():
                if isinstance(value, (int, float)) and math.isfinite(value):
                    self.writer.add_scalar(f"{prefix}/{key}", value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
