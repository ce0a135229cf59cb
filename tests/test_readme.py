"""The README's Python examples run as written (the gym.make and simulator snippets)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_gym_make_example_runs(capsys):
    block = next(b for b in python_blocks() if "gym.make(" in b)
    exec(compile(block, "README.md", "exec"), {})
    assert "leaks," in capsys.readouterr().out


def test_simulator_example_runs():
    block = next(b for b in python_blocks() if "BatchSimulator(" in b)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["out"].forces.shape == (1024, 20, 2)
    assert namespace["A"].shape == (4, 4)
