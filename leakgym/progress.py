"""Progress reporting that suits where the output goes: a live bar on a terminal, a line
every few percent in a log file (so ``python train.py > log.txt`` stays readable)."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


def is_terminal(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default ``sys.stderr``) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class LineProgress:
    """A tqdm-like counter that prints one line each time another ``every`` fraction is done.

    It has the part of tqdm's interface that leakgym uses: ``update``, ``close``,
    ``set_postfix_str`` and use as a context manager.
    """

    def __init__(
        self,
        total: int | float | None,
        desc: str = "",
        unit: str = "it",
        every: float = 0.1,
        stream: TextIO | None = None,
    ) -> None:
        self.total = total
        self.desc = desc or "progress"
        self.unit = unit
        self.every = every
        self.n = 0
        self.stream = sys.stderr if stream is None else stream
        self._next = every
        self._started = time.perf_counter()
        self._postfix = ""
        self._closed = False

    def update(self, n: int | float = 1) -> None:
        self.n += n
        if not self.total:
            return
        fraction = self.n / self.total
        if fraction >= self._next or fraction >= 1.0 and self._next <= 1.0:
            self._print(fraction)
            while self._next <= fraction:
                self._next += self.every

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:  # noqa: ARG002 (tqdm's signature)
        self._postfix = text

    def _print(self, fraction: float) -> None:
        elapsed = time.perf_counter() - self._started
        rate = self.n / elapsed if elapsed > 0 else float("nan")
        extra = f", {self._postfix}" if self._postfix else ""
        print(
            f"{self.desc}: {100 * min(fraction, 1.0):3.0f}% ({self.n:.0f}/{self.total:.0f} {self.unit}, "
            f"{elapsed:.0f} s, {rate:.0f} {self.unit}/s{extra})",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress_bar(
    total: int | float | None,
    desc: str = "",
    unit: str = "it",
    enabled: bool = True,
    leave: bool = True,
    every: float = 0.1,
):
    """A tqdm bar on a terminal, a :class:`LineProgress` elsewhere, or a silent one if not
    ``enabled``. Use it as tqdm: ``with progress_bar(n, "dataset") as bar: bar.update(k)``."""
    from tqdm.auto import tqdm

    if not enabled:
        return tqdm(total=total, disable=True)
    if is_terminal():
        return tqdm(total=total, desc=desc, unit=unit, leave=leave, dynamic_ncols=True)
    return LineProgress(total, desc=desc, unit=unit, every=every)
