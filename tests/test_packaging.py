"""Packaging and layering: what a new user gets from ``pip install``.

* ``leakgym`` never imports the training package, nor torch or stable-baselines3 for an
  environment with a model-based detector (checked in a fresh interpreter).
* The configs shipped in the package are the repository's ``configs/``, byte for byte.
* A wheel built from this tree, installed in a fresh virtual environment, makes the env and
  runs ``leakgym --profile tiny`` from an unrelated folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from leakgym.shipped import config_dir, resolve_config, shipped_configs

ROOT = Path(__file__).resolve().parent.parent

LAYERING = r"""
import sys, json, warnings
warnings.simplefilter("ignore")
import gymnasium as gym
import leakgym
env = gym.make("leakgym/PipeInspection-v1")
env.reset(seed=0)
env.step(env.action_space.sample())
vec = gym.make_vec("leakgym/PipeInspection-v0", num_envs=4)
vec.reset(seed=0)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in
                 ("torch", "stable_baselines3", "leakgym_agents", "agents"))))
"""


def test_environment_imports_neither_torch_nor_sb3_nor_the_training_package():
    out = subprocess.run([sys.executable, "-c", LAYERING], capture_output=True, text=True, cwd="/", timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_leakgym_source_never_imports_the_training_package():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "leakgym").rglob("*.py")
                 if any(word in p.read_text(encoding="utf-8") for word in ("import leakgym_agents",
                                                                          "from leakgym_agents", "from agents"))]
    assert offenders == []


def test_shipped_configs_are_the_repository_configs():
    repo = sorted(str(p.relative_to(ROOT / "configs")) for p in (ROOT / "configs").glob("*/*.yaml"))
    assert repo and shipped_configs() == repo
    for relative in repo:
        assert (config_dir() / relative).read_bytes() == (ROOT / "configs" / relative).read_bytes(), relative


def test_readme_config_paths_resolve_outside_a_checkout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_config("configs/dataset/tiny.yaml") == config_dir() / "dataset" / "tiny.yaml"
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        resolve_config("configs/dataset/nope.yaml")


def _venv_python(path: Path) -> Path:
    venv.EnvBuilder(with_pip=True, clear=True).create(path)
    return path / "bin" / "python"


@pytest.mark.timeout(900)
def test_wheel_in_a_fresh_venv_runs_from_another_folder(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    wheel = next(wheels.glob("leakgym-*.whl"))
    python = _venv_python(tmp_path / "venv")
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", "-c", str(ROOT / "constraints.txt"),
                              str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-3000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["MPLBACKEND"] = "Agg"
    check = subprocess.run([str(python), "-c", (
        "import warnings; warnings.simplefilter('ignore')\n"
        "import gymnasium as gym, leakgym, leakgym_agents, leakgym.paper\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gym.make('leakgym/PipeInspection-v1'); check_env(env.unwrapped)\n"
        "print(leakgym.__file__)\n")], capture_output=True, text=True, cwd=elsewhere, env=env, timeout=300)
    assert check.returncode == 0, check.stderr[-3000:]
    assert "site-packages" in check.stdout
    cli = tmp_path / "venv" / "bin" / "leakgym"
    helped = subprocess.run([str(cli), "--help"], capture_output=True, text=True, cwd=elsewhere, env=env)
    assert helped.returncode == 0 and helped.stdout.startswith("usage: leakgym ")
    run = subprocess.run([str(cli), "--profile", "tiny", "--out", "qs", "--no-progress"], capture_output=True,
                         text=True, cwd=elsewhere, env=env, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    assert (elsewhere / "qs" / "summary.json").is_file()
