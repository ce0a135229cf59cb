"""Every ```python block of the docs pages and the README runs, as written.

Blocks are found in ``docs/*.md`` and ``README.md``; each runs on its own in a fresh namespace
(so a reader can copy any one of them), with leakgym's deprecation warnings as errors (what the
docs show uses no deprecated id). A block preceded by ``<!-- docs-test: slow -->``
runs in the slow tier. Only shell blocks (```bash, ```text) are not run; a python block
cannot opt out.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
SLOW_MARKER = "<!-- docs-test: slow -->"
BLOCK = re.compile(r"^```python[^\n]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[tuple[int, str, bool]]:
    """``(line, code, slow)`` of each ```python block of a markdown text."""
    blocks = []
    for match in BLOCK.finditer(text):
        before = text[: match.start()].rstrip().splitlines()
        slow = bool(before) and before[-1].strip() == SLOW_MARKER
        blocks.append((text.count("\n", 0, match.start()) + 1, match.group(1), slow))
    return blocks


def _cases():
    for page in PAGES:
        for line, code, slow in python_blocks(page.read_text()):
            marks = [pytest.mark.slow] if slow else []
            yield pytest.param(page, line, code, marks=marks, id=f"{page.relative_to(ROOT).as_posix()}:{line}")


def test_block_extraction():
    text = "x\n```python\na = 1\n```\n<!-- docs-test: slow -->\n```python\nb = 2\n```\n```bash\nls\n```\n"
    assert python_blocks(text) == [(2, "a = 1\n", False), (6, "b = 2\n", True)]


def test_pages_have_examples():
    assert sum(len(python_blocks(page.read_text())) for page in PAGES) >= 5


@pytest.mark.parametrize(("page", "line", "code"), list(_cases()))
def test_code_block_runs(page, line, code, tmp_path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)  # a block that writes files writes them here
    namespace = {"__name__": "__docs_example__"}
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*removed in leakgym", category=DeprecationWarning)
        exec(compile(code, f"{page}:{line}", "exec"), namespace)  # noqa: S102  (the docs examples, as written)
