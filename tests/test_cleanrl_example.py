"""contrib/cleanrl_ppo.py: the CleanRL-style PPO trains through the public API only and enters the benchmark."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from leakgym.benchmark.protocol import read_row

ROOT = Path(__file__).resolve().parent.parent
CLEANRL = ROOT / "contrib" / "cleanrl_ppo.py"
# What a third-party script may import of leakgym: the registered ids, the documented wrappers
# and the benchmark protocol.
PUBLIC = {"leakgym", "leakgym.wrappers", "leakgym.benchmark.protocol"}
OTHERS = {"__future__", "argparse", "time", "gymnasium", "numpy", "torch"}


def test_cleanrl_example_imports_only_the_public_api():
    tree = ast.parse(CLEANRL.read_text())
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module)
    ours = {m for m in modules if m.split(".")[0] in {"leakgym", "leakgym_agents", "agents"}}
    assert ours == PUBLIC
    assert {m.split(".")[0] for m in modules} - {"leakgym"} <= OTHERS


@pytest.mark.slow
def test_cleanrl_example_trains_and_writes_a_row(tmp_path):
    args = ["--total-timesteps", "128", "--num-envs", "2", "--num-steps", "64", "--num-minibatches", "2"]
    args += ["--update-epochs", "1", "--sections", "2", "--detector", "matched_filter", "--seed", "3"]
    proc = subprocess.run(
        [sys.executable, str(CLEANRL), *args, "--out", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "iteration 1/1" in proc.stdout
    row = read_row(tmp_path / "cleanrl-ppo-seed3.json")
    assert (row["agent"], row["kind"], row["training_seed"]) == ("cleanrl-ppo", "third-party", 3)
    assert row["protocol"]["sections"] == 2 and row["protocol"]["env_id"] == "leakgym/PipeInspection-v4"
    assert np.isfinite(row["metrics"]["return"])
    assert row["metrics"]["return"] == pytest.approx(np.mean(row["episodes"]["return"]))
