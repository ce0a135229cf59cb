"""Packaging and layering: what a new user gets from ``pip install``.

* ``leakgym`` never imports the training package, nor torch or stable-baselines3 for an
  environment with a model-based detector (checked in a fresh interpreter).
* The configs shipped in the package are the repository's ``configs/``, byte for byte.
* A wheel built from this tree, installed in a virtual environment of its own, makes the env
  and runs ``leakgym inspect`` with the shipped LeakNet from an unrelated folder. The wheel
  goes in with ``--no-deps``, the environment reads the running one's dependencies (a
  ``.pth`` file), and ``pip check`` holds the wheel's declared requirements against them:
  installing torch and the rest again took a minute of the suite, and a fresh install of
  the dependencies is what the README's commands (and CI) run.
"""

from __future__ import annotations

import json
import os
import site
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
env = gym.make("leakgym/PipeInspection-v4")
env.reset(seed=0)
env.step(env.action_space.sample())
vec = gym.make_vec("leakgym/PaperInspection-v0", num_envs=4)
vec.reset(seed=0)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in
                 ("torch", "stable_baselines3", "leakgym_agents", "agents"))))
"""


@pytest.mark.slow
def test_environment_imports_neither_torch_nor_sb3_nor_the_training_package():
    out = subprocess.run([sys.executable, "-c", LAYERING], capture_output=True, text=True, cwd="/", timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_leakgym_source_never_imports_the_training_package():
    offenders = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "leakgym").rglob("*.py")
        if any(
            word in p.read_text(encoding="utf-8")
            for word in ("import leakgym_agents", "from leakgym_agents", "from agents")
        )
    ]
    assert offenders == []


def test_shipped_configs_are_the_repository_configs():
    repo = sorted(str(p.relative_to(ROOT / "configs")) for p in (ROOT / "configs").glob("*/*.yaml"))
    assert repo and shipped_configs() == repo
    for relative in repo:
        assert (config_dir() / relative).read_bytes() == (ROOT / "configs" / relative).read_bytes(), relative


def test_every_package_and_shipped_folder_is_in_the_wheel_list():
    import tomllib

    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {
        ".".join(p.parent.relative_to(ROOT).parts).replace("agents", "leakgym_agents", 1)
        for top in ("leakgym", "agents")
        for p in (ROOT / top).rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    listed = set(setup["packages"])
    assert found - listed == set(), "packages missing from pyproject.toml"
    # The folders linked into the package (no __init__.py) ship their files as package data.
    for data in ("leakgym.configs", "leakgym.examples"):
        assert data in listed and data in setup["package-data"], data
    assert (ROOT / "leakgym" / "examples").resolve() == (ROOT / "examples").resolve()


def test_readme_config_paths_resolve_outside_a_checkout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_config("configs/dataset/tiny.yaml") == config_dir() / "dataset" / "tiny.yaml"
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        resolve_config("configs/dataset/nope.yaml")


def _venv_python(path: Path) -> Path:
    """A new virtual environment that also sees the running one's packages, after its own.
    It has no pip of its own (the running one's installs into it with ``--python``): a bundled
    pip would bring an older setuptools that shadows the one torch requires."""
    venv.EnvBuilder(with_pip=False, clear=True).create(path)
    python = path / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # Plain directory lines: the running environment's own .pth hooks (its editable
    # leakgym) are not executed there, so only the wheel provides leakgym.
    (Path(purelib) / "_running_environment.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    return python


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_wheel_in_its_own_venv_runs_from_another_folder(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(wheels), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    wheel = next(wheels.glob("leakgym-*.whl"))
    python = _venv_python(tmp_path / "venv")
    pip = [sys.executable, "-m", "pip", "--python", str(python)]
    install = subprocess.run(
        [*pip, "install", "-q", "--no-deps", str(wheel)], capture_output=True, text=True, timeout=600
    )
    assert install.returncode == 0, install.stderr[-3000:]
    # The wheel's declared requirements are met by what the environment sees.
    checked = subprocess.run([*pip, "check"], capture_output=True, text=True, timeout=300)
    assert checked.returncode == 0, checked.stdout[-3000:] + checked.stderr[-2000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["MPLBACKEND"] = "Agg"
    check = subprocess.run(
        [
            str(python),
            "-c",
            (
                "import warnings; warnings.simplefilter('ignore')\n"
                "import gymnasium as gym, leakgym, leakgym_agents, leakgym.paper\n"
                "from gymnasium.utils.env_checker import check_env\n"
                "env = gym.make('leakgym/PipeInspection-v4'); check_env(env.unwrapped)\n"
                "print(leakgym.__file__); print(leakgym_agents.__file__)\n"
            ),
        ],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=300,
    )
    assert check.returncode == 0, check.stderr[-3000:]
    installed = str((tmp_path / "venv").resolve())
    files = check.stdout.strip().splitlines()[-2:]
    assert all("site-packages" in f and str(Path(f).resolve()).startswith(installed) for f in files), files
    cli = tmp_path / "venv" / "bin" / "leakgym"
    helped = subprocess.run([str(cli), "--help"], capture_output=True, text=True, cwd=elsewhere, env=env)
    assert helped.returncode == 0 and helped.stdout.startswith("usage: leakgym ")
    # The shipped LeakNet and the configs from the installed package (the tiny profile runs
    # from the checkout in test_pipeline.py, and the profiles' configs are the same package data).
    run = subprocess.run(
        [str(cli), "inspect", "--detector", "pretrained", "--out", "pass.png"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    assert "PipeInspection-v4" in run.stdout and (elsewhere / "pass.png").stat().st_size > 10_000
