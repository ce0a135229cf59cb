"""rl-zoo3 runs leakgym with the shipped hyperparameter files, which stay equal to a fresh
export of the project's own policy configs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from leakgym_agents.speed.zoo import zoo_file_text

ROOT = Path(__file__).resolve().parent.parent
ZOO = sorted((ROOT / "configs" / "rl_zoo3").glob("*.yaml"))


@pytest.mark.parametrize("path", ZOO, ids=lambda p: p.name)
def test_shipped_zoo_file_equals_a_fresh_export(path):
    source = ROOT / "configs" / "policy" / path.name
    assert path.read_text(encoding="utf-8") == zoo_file_text(source), (
        f"regenerate: python -m leakgym_agents.speed.zoo configs/policy/{path.name}"
    )


@pytest.mark.slow
def test_rl_zoo3_trains_with_the_shipped_file(tmp_path):
    pytest.importorskip("rl_zoo3")
    text = (ROOT / "configs" / "rl_zoo3" / "tiny.yaml").read_text(encoding="utf-8")
    env_id = next(line[:-1] for line in text.splitlines() if line.startswith("leakgym/"))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rl_zoo3.train",
            "--algo",
            "ppo",
            "--env",
            env_id,
            "--gym-packages",
            "leakgym",
            "-conf",
            str(ROOT / "configs" / "rl_zoo3" / "tiny.yaml"),
            "--log-folder",
            str(tmp_path),
            "--eval-freq",
            "-1",
            "--seed",
            "0",
            "-n",
            "2048",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    run = next((tmp_path / "ppo").iterdir())
    assert (run / f"{env_id.replace('/', '-')}.zip").is_file()
    assert "total_timesteps      | 2048" in out.stdout
