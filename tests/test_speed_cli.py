"""End-to-end speed-policy CLI on the tiny config: train, resume, Ctrl-C, evaluate (subprocesses)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from leakgym_agents.speed.checkpoint import META_KEY, load_model, read_meta
from leakgym_agents.speed.cli import evaluate_main, policy_main
from leakgym_agents.speed.config import ENV_ID, ENV_NAME, load_train_config
from leakgym_agents.speed.evaluation import evaluate_policies

from leakgym.benchmark.metrics import METRICS

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "configs" / "policy" / "tiny.yaml"
PNG = b"\x89PNG\r\n\x1a\n"


def _env():
    return {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": os.fspath(ROOT)}


def _run(*args, timeout=240):
    return subprocess.run(
        [sys.executable, "train.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=_env()
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "run"
    result = _run("policy", "--config", os.fspath(TINY), "--out", os.fspath(out), "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "evaluate with: python train.py evaluate --policy" in result.stdout
    return out


@pytest.mark.slow
def test_training_writes_the_rl_zoo_layout(run_dir):
    for name in (
        f"{ENV_NAME}.zip",
        "best_model.zip",
        "evaluations.npz",
        "rl_model_1024_steps.zip",
        "rl_model_2048_steps.zip",
        "rl_model_vecnormalize_2048_steps.pkl",
        "progress.csv",
        f"{ENV_NAME}/config.yml",
        f"{ENV_NAME}/args.yml",
        f"{ENV_NAME}/vecnormalize.pkl",
    ):
        assert (run_dir / name).is_file(), name
    with np.load(run_dir / "evaluations.npz", allow_pickle=False) as data:
        assert data["timesteps"].tolist() == [1024, 2048]
        assert data["results"].shape == (2, 2) and np.all(np.isfinite(data["results"]))
        assert np.all(data["ep_lengths"] > 0)
    # The resolved config reproduces the run's configuration, and the command is recorded.
    assert load_train_config(run_dir / ENV_NAME / "config.yml") == load_train_config(TINY)
    args = yaml.safe_load((run_dir / ENV_NAME / "args.yml").read_text())
    assert args["command"].startswith("python train.py policy --config") and "--no-progress" in args["argv"]
    run = json.loads((run_dir / "run.json").read_text())
    assert run["status"] == "completed" and run["num_timesteps"] == 2048 and run["env_steps_per_s"] > 0
    meta = read_meta(run_dir / "best_model.zip")
    assert meta["num_timesteps"] in (1024, 2048) and meta["status"] == "best"
    assert not list(run_dir.glob("**/.*.tmp"))  # no temporary files left behind


@pytest.mark.slow
def test_resume_continues_from_a_checkpoint(run_dir, tmp_path):
    out = tmp_path / "resumed"
    result = _run(
        "policy",
        "--resume",
        os.fspath(run_dir / "rl_model_1024_steps.zip"),
        "--out",
        os.fspath(out),
        "--set",
        "n_timesteps=3072",
        "--no-progress",
    )
    assert result.returncode == 0, result.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["num_timesteps"] == 3072 and run["resumed_from"].endswith("rl_model_1024_steps.zip")
    assert read_meta(out / f"{ENV_NAME}.zip")["num_timesteps"] == 3072
    assert (out / "rl_model_3072_steps.zip").is_file()


@pytest.mark.slow
def test_ctrl_c_saves_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "interrupted"
    # Output to files, not pipes: an unread pipe that fills would stall the child.
    logs = {name: open(tmp_path / f"{name}.txt", "w+") for name in ("stdout", "stderr")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "train.py",
            "policy",
            "--config",
            os.fspath(TINY),
            "--out",
            os.fspath(out),
            "--no-progress",
            "--set",
            "n_timesteps=100000000",
            "--set",
            "eval_freq=0",
            "--set",
            "save_freq=0",
        ],
        cwd=ROOT,
        stdout=logs["stdout"],
        stderr=logs["stderr"],
        text=True,
        env=_env(),
        # A terminal's Ctrl-C reaches a process whose SIGINT is at its default;
        # under a background launcher (nohup, &) it starts ignored.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 300  # a cold start compiles the kernels first
        # Wait until PPO has logged its first update, then interrupt.
        while time.monotonic() < deadline and proc.poll() is None:
            csv = out / "progress.csv"
            if csv.is_file() and len(csv.read_text().splitlines()) >= 3:
                break
            time.sleep(0.5)
        assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()[-3000:]
        assert (out / "progress.csv").is_file(), "no PPO update logged in 300 s"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
        for handle in logs.values():
            handle.close()
    stderr = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "checkpoint saved" in stderr
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and run["num_timesteps"] >= 512
    checkpoint = Path(run["last_checkpoint"])
    meta = read_meta(checkpoint)
    assert meta["status"] == "interrupted" and meta["num_timesteps"] == run["num_timesteps"]
    from gymnasium import spaces

    model, _ = load_model(checkpoint, spaces.Box(-np.inf, np.inf, shape=tuple(meta["observation_shape"])))
    assert model.num_timesteps == run["num_timesteps"]


def _check_report(report, max_speed):
    assert set(report["policies"]) >= {"PPO", "heuristic", "oracle"} and len(report["policies"]) >= 5
    for name, stats in report["policies"].items():
        # The report's interface: these six metrics, each with mean, low and high.
        assert set(METRICS) == {
            "return",
            "recall",
            "effective_speed_m_s",
            "false_alarms_per_km",
            "phi_mae_deg",
            "seconds_per_leak",
        }
        for key in METRICS:
            m = stats[key]
            assert set(m) == {"mean", "low", "high"}
            if m["mean"] is not None and m["low"] is not None:
                assert m["low"] - 1e-9 <= m["mean"] <= m["high"] + 1e-9, (name, key, m)
        assert 0.0 <= stats["recall"]["mean"] <= 1.0
        assert 0.0 < stats["effective_speed_m_s"]["mean"] <= max_speed
        assert stats["false_alarms_per_km"]["mean"] >= 0.0
        assert stats["counts"]["episodes"] == 3
    assert set(report["dominance"]) == {"PPO", "heuristic"}
    gap = report["oracle_gap_closed"]
    assert gap["heuristic"]["mean"] == pytest.approx(0.0) and gap["oracle"]["mean"] == pytest.approx(1.0)


@pytest.mark.slow
def test_evaluate_writes_report_figures_and_is_deterministic(run_dir, tmp_path):
    out = tmp_path / "eval"
    result = _run(
        "evaluate",
        "--policy",
        os.fspath(run_dir),
        "--episodes",
        "3",
        "--seed",
        "1000",
        "--out",
        os.fspath(out),
        "--render",
        "--render-every",
        "150",
        "--no-progress",
    )
    assert result.returncode == 0, result.stderr
    assert "eff. speed m/s" in result.stdout and "heuristic" in result.stdout and "dominates" in result.stdout
    report = json.loads((out / "evaluation.json").read_text())
    _check_report(report, max_speed=1.3)
    for name in ("pareto.png", "example_episode.png"):
        assert (out / name).read_bytes().startswith(PNG)
    assert (out / "example_episode.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    # Same seed, same numbers (here in-process, against the subprocess's file).
    again = evaluate_policies(run_dir, 3, 1000, tmp_path / "again", render=True, render_every=150, progress=False)
    assert json.dumps(again, sort_keys=True) == json.dumps(report, sort_keys=True)
    other = evaluate_policies(run_dir, 3, 2000, tmp_path / "other", progress=False)
    assert other["policies"]["heuristic"] != report["policies"]["heuristic"]


@pytest.mark.slow
def test_evaluate_refuses_a_checkpoint_of_another_version_or_env(run_dir, tmp_path, capsys):
    source = run_dir / f"{ENV_NAME}.zip"
    for change, message in (
        ({"format": "leakgym.policy/9", "format_compatible": [9, 9]}, "leakgym.policy/9"),
        ({"observation_shape": [17]}, "shape"),
    ):
        with zipfile.ZipFile(source) as archive:
            entries = {n: archive.read(n) for n in archive.namelist()}
        data = json.loads(entries["data"])
        data[META_KEY].update(change)
        entries["data"] = json.dumps(data).encode()
        bad = tmp_path / "bad.zip"
        with zipfile.ZipFile(bad, "w") as archive:
            for n, blob in entries.items():
                archive.writestr(n, blob)
        assert (
            evaluate_main(
                ["--policy", os.fspath(bad), "--episodes", "1", "--out", os.fspath(tmp_path / "e"), "--no-progress"]
            )
            == 2
        )
        assert message in capsys.readouterr().err


def test_policy_cli_rejects_unknown_keys(capsys, tmp_path):
    assert policy_main(["--config", os.fspath(TINY), "--set", "n_timestep=5", "--out", os.fspath(tmp_path)]) == 2
    assert "n_timestep" in capsys.readouterr().err
    assert policy_main(["--config", os.fspath(tmp_path / "none.yaml"), "--out", os.fspath(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert ENV_ID in TINY.read_text()


def _ctrl_c_inside_compiled_code() -> SystemError:
    """The exception numba raises when a Ctrl-C lands in Python code it calls (its unpickling
    of constants): a SystemError caused by the KeyboardInterrupt."""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as inner:
            raise SystemError("<function _numba_unpickle> returned a result with an exception set") from inner
    except SystemError as exc:
        return exc


def test_a_ctrl_c_inside_compiled_code_stops_training_cleanly(tmp_path, monkeypatch):
    from leakgym_agents.speed.training import ctrl_c_caused, train_policy
    from stable_baselines3 import PPO

    wrapped = _ctrl_c_inside_compiled_code()
    assert ctrl_c_caused(wrapped) and ctrl_c_caused(KeyboardInterrupt())
    assert not ctrl_c_caused(SystemError("another failure")) and not ctrl_c_caused(ValueError("x"))

    def learn(self, *args, **kwargs):
        raise _ctrl_c_inside_compiled_code()

    monkeypatch.setattr(PPO, "learn", learn)
    with pytest.raises(KeyboardInterrupt) as stop:
        train_policy(TINY, tmp_path / "run", progress=False)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["status"] == "interrupted" and Path(str(stop.value)) == Path(run["last_checkpoint"])
    assert read_meta(run["last_checkpoint"])["status"] == "interrupted"

    def fails(self, *args, **kwargs):
        raise SystemError("another failure")

    monkeypatch.setattr(PPO, "learn", fails)
    with pytest.raises(SystemError, match="another failure"):
        train_policy(TINY, tmp_path / "other", progress=False)
