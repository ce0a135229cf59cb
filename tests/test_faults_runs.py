"""kill -9 at chosen points of the real commands (``train.py dataset``, ``classifier``,
``policy``, ``evaluate``), then the rerun or ``--resume``: it completes, and every file
present is complete and loads.

The commands run in subprocesses with ``LEAKGYM_FAILPOINTS`` set (see
:func:`leakgym.io.failpoints.failpoint`), which makes the process ``SIGKILL`` itself at an exact
point: mid-chunk, mid-checkpoint-write (the temporary file written, not yet moved into
place), between the two renames of a dataset replace. The tiny configs keep each command
to a few seconds.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium import spaces

from leakgym.datasets.storage import DatasetError, load_dataset, read_manifest, verify_dataset
from leakgym.datasets.generate import generate_dataset
from leakgym.config.files import load_yaml
from leakgym.io.failpoints import FAILPOINTS_ENV
from leakgym.learned.checkpoint import read_checkpoint

pytestmark = pytest.mark.slow  # every test runs the commands in subprocesses

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ROOT / "train.py"
TINY_DATA = ROOT / "configs" / "dataset" / "tiny.yaml"
TINY_CLASSIFIER = ROOT / "configs" / "classifier" / "tiny.yaml"
TINY_POLICY = ROOT / "configs" / "policy" / "tiny.yaml"


def command(args, failpoints: str | None = None, umask: int | None = None) -> subprocess.CompletedProcess:
    """Run ``train.py ARGS`` (optionally killed at ``failpoints``) and return the result with
    the child's ``pid`` attached."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop(FAILPOINTS_ENV, None)
    if failpoints:
        env[FAILPOINTS_ENV] = failpoints
    child = subprocess.Popen(
        [sys.executable, os.fspath(TRAIN), *map(os.fspath, args)],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.umask(umask)) if umask is not None else None,
    )
    out, err = child.communicate(timeout=300)
    result = subprocess.CompletedProcess(child.args, child.returncode, out, err)
    result.pid = child.pid
    if failpoints:
        assert result.returncode == -signal.SIGKILL, f"not killed at {failpoints}: {err[-2000:]}"
    else:
        assert result.returncode == 0, err[-3000:]
    return result


def hidden_leftovers(directory: Path) -> list[Path]:
    return sorted(p for p in directory.rglob(".*") if p.name.endswith((".tmp", ".partial", ".old", ".lock")))


def check_complete(directory: Path) -> int:
    """Open every visible file under ``directory`` the way the project reads it (or parse it
    fully for files only other tools read); return how many were checked."""
    from leakgym_agents.speed.checkpoint import load_model, read_meta

    checked = 0
    for path in sorted(directory.rglob("*")):
        if not path.is_file() or any(part.startswith(".") for part in path.relative_to(directory).parts):
            continue
        suffix = path.suffix
        if suffix == ".pt":
            read_checkpoint(path)
        elif suffix == ".zip":
            meta = read_meta(path)
            load_model(path, spaces.Box(-np.inf, np.inf, shape=tuple(meta["observation_shape"]), dtype=np.float32))
        elif suffix == ".json" and path.name != "manifest.json":
            json.loads(path.read_text())
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                [data[key] for key in data.files]
        elif suffix in (".yml", ".yaml"):
            yaml.safe_load(path.read_text())
        elif suffix == ".csv":
            lines = path.read_text().splitlines()
            assert lines and all(line.count(",") == lines[0].count(",") for line in lines), path
        elif suffix == ".png":
            data = path.read_bytes()
            assert data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82"), path
        elif suffix == ".pkl" or path.name == "manifest.json" or suffix == ".npy":
            continue  # .pkl: rl-zoo3's, never read by leakgym; datasets: verify_dataset
        elif path.name.startswith("events.out.tfevents."):
            continue  # TensorBoard's event log (written where tensorboard is installed), read by it alone
        else:
            raise AssertionError(f"unexpected file {path}")
        checked += 1
    return checked


def test_dataset_killed_mid_chunk_mid_manifest_and_mid_replace(tmp_path):
    out = tmp_path / "data"
    args = ["dataset", "--config", TINY_DATA, "--out", out, "--no-progress"]
    # 13 fields per chunk: the 30th append is the 4th field of the 3rd chunk of 'train'.
    killed = command(args, "npy.append@30")
    partials = list(tmp_path.glob(".data.*.partial"))
    assert not out.exists() and len(partials) == 1
    assert json.loads((partials[0] / ".owner.json").read_text())["pid"] == killed.pid
    rerun = command(args)
    assert f"removed the stale partial directory {partials[0]}" in rerun.stderr and f"pid {killed.pid}" in rerun.stderr
    assert hidden_leftovers(tmp_path) == [] and [p.name for p in tmp_path.iterdir()] == ["data"]
    verify_dataset(out)
    good = read_manifest(out)

    # Killed with the manifest's temporary file written but not moved in: the old dataset stays.
    command([*args, "--overwrite", "--seed", "1"], "atomic.written:manifest.json")
    assert read_manifest(out) == good
    assert len(list(tmp_path.glob(".data.*.partial"))) == 1
    # Killed between moving the old dataset aside and moving the new one in.
    command([*args, "--overwrite", "--seed", "1"], "dataset.swap")
    assert not out.exists()
    with pytest.raises(DatasetError, match="a replace of it was interrupted"):
        load_dataset(out)
    # The same command again: the old one is restored first, then replaced.
    rerun = command([*args, "--overwrite", "--seed", "1"])
    assert "restored the dataset" in rerun.stderr and rerun.stderr.count("removed the stale partial") == 1
    assert hidden_leftovers(tmp_path) == [] and read_manifest(out)["seed"] == 1
    verify_dataset(out)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    data = load_yaml(TINY_DATA)
    data["splits"] = {"train": 200, "val": 120}
    out = tmp_path_factory.mktemp("runs") / "data"
    generate_dataset(data, out, seed=0, progress=False)
    return out


def test_classifier_killed_mid_checkpoint_write_then_resumed(dataset, tmp_path):
    out = tmp_path / "run"
    args = [
        "classifier",
        "--config",
        TINY_CLASSIFIER,
        "--data",
        dataset,
        "--out",
        out,
        "--no-progress",
        "--set",
        "training.epochs=3",
        "--set",
        "training.patience=5",
    ]
    command(args, "atomic.written:last.pt@2")  # epoch 2's last.pt written, not moved in
    assert len(list(out.glob(".last.pt.*.tmp"))) == 1
    assert read_checkpoint(out / "last.pt")["training"]["epoch"] == 1
    assert check_complete(out) >= 3  # best.pt, last.pt, history.json
    command([*args, "--resume", out / "last.pt"])
    summary = json.loads((out / "summary.json").read_text())
    history = json.loads((out / "history.json").read_text())
    assert summary["epochs"] == 3 and [h["epoch"] for h in history] == [1, 2, 3]
    assert hidden_leftovers(out) == [] and check_complete(out) == 4


class Marker:
    """A pickle that would create a file if anything unpickled it."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_policy_and_evaluation_killed_then_resumed_and_rerun(tmp_path):
    from leakgym.io.errors import CheckpointError
    from leakgym_agents.speed.checkpoint import load_model, read_meta

    out = tmp_path / "run"
    args = ["policy", "--config", TINY_POLICY, "--out", out, "--no-progress"]
    # Killed while writing best_model.zip at the first evaluation (1024 steps), after the
    # periodic checkpoint of that step.
    command(args, "atomic.written:best_model.zip@1", umask=0o022)
    checkpoint = out / "rl_model_1024_steps.zip"
    assert checkpoint.is_file() and not (out / "best_model.zip").exists()
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    assert check_complete(out) >= 4
    # rl-zoo3's VecNormalize pickles are never read: make them hostile, resume, and see.
    marker = tmp_path / "unpickled"
    for pkl in out.rglob("*.pkl"):
        pkl.write_bytes(pickle.dumps(Marker(os.fspath(marker))))
    command(["policy", "--resume", checkpoint, "--no-progress"], umask=0o022)  # config and --out: the checkpoint's
    meta = read_meta(out / "leakgym-PipeInspection-v4.zip")
    assert meta["num_timesteps"] == 2048 and meta["status"] == "completed"
    assert json.loads((out / "run.json").read_text())["status"] == "completed"
    assert hidden_leftovers(out) == [] and check_complete(out) >= 8

    evaluate = ["evaluate", "--policy", out, "--episodes", "2", "--seed", "0", "--no-progress"]
    command(evaluate, "atomic.written:evaluation.json", umask=0o022)
    report = out / "eval_0_2"
    assert not (report / "evaluation.json").exists()
    command(evaluate, umask=0o022)
    assert hidden_leftovers(out) == [] and check_complete(report) == 3
    assert not marker.exists()
    for path in [out, *out.rglob("*")]:
        mode = path.stat().st_mode & 0o777
        assert mode == (0o755 if path.is_dir() else 0o644), f"{path}: {oct(mode)}"

    # The VecNormalize statistics inside the zip are checked before use.
    space = spaces.Box(-np.inf, np.inf, shape=tuple(meta["observation_shape"]), dtype=np.float32)
    for change in (
        {"obs_var": meta["normalization"]["obs_var"][:-1]},
        {"obs_var": [-1.0] * len(meta["normalization"]["obs_var"])},
        {"obs_count": 0.0},
        {"ret_var": None},
    ):
        bad = tmp_path / "bad.zip"
        with zipfile.ZipFile(checkpoint) as archive:
            entries = {name: archive.read(name) for name in archive.namelist()}
        data = json.loads(entries["data"])
        data["leakgym_meta"]["normalization"].update(change)
        entries["data"] = json.dumps(data).encode()
        with zipfile.ZipFile(bad, "w") as archive:
            for name, blob in entries.items():
                archive.writestr(name, blob)
        with pytest.raises(CheckpointError, match=r"bad\.zip.*VecNormalize statistics are invalid"):
            load_model(bad, space)
    # And every damaged byte of a policy zip is refused, or changes nothing that loads.
    good = checkpoint.read_bytes()
    reference, _ = load_model(checkpoint, space)
    damaged = tmp_path / "damaged.zip"
    rng = np.random.default_rng(4)
    refused = 0
    for offset in rng.integers(0, len(good), 40):
        blob = bytearray(good)
        blob[offset] ^= int(rng.integers(1, 256))
        damaged.write_bytes(bytes(blob))
        try:
            model, loaded_meta = load_model(damaged, space)
        except CheckpointError as exc:
            assert "damaged.zip" in str(exc)
            refused += 1
        else:
            assert loaded_meta == read_meta(checkpoint)
            for a, b in zip(model.policy.state_dict().values(), reference.policy.state_dict().values()):
                assert np.array_equal(a.numpy(), b.numpy())
    assert refused > 30


def test_two_commands_writing_the_same_dataset_never_interleave(tmp_path):
    """Started together: one wins; the other fails at once saying who holds the output (or,
    if it started after the winner finished, replaces it whole with --overwrite)."""
    out = tmp_path / "data"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop(FAILPOINTS_ENV, None)
    children = [
        subprocess.Popen(
            [
                sys.executable,
                os.fspath(TRAIN),
                "dataset",
                "--config",
                os.fspath(TINY_DATA),
                "--out",
                os.fspath(out),
                "--seed",
                str(seed),
                "--overwrite",
                "--no-progress",
            ],
            env=env,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in (1, 2)
    ]
    results = [(child.pid, *child.communicate(timeout=300), child.returncode) for child in children]
    codes = sorted(code for *_, code in results)
    assert codes in ([0, 0], [0, 1]), results
    for pid, _, err, code in results:
        if code == 1:
            winner = next(p for p, *_, c in results if c == 0)
            assert f"is being written by another run (pid {winner}" in err and "Traceback" not in err
    verify_dataset(out)  # every array matches the one manifest: nothing from the other run
    assert read_manifest(out)["seed"] in (1, 2) and hidden_leftovers(tmp_path) == []


@pytest.mark.parametrize("kind", ["classifier", "policy"])
def test_training_killed_early_then_rerun_from_scratch(kind, dataset, tmp_path):
    """Killed before any checkpoint exists (the first one half-written): the same command run
    again completes, and no leftovers remain."""
    out = tmp_path / "run"
    if kind == "classifier":
        args = [
            "classifier",
            "--config",
            TINY_CLASSIFIER,
            "--data",
            dataset,
            "--out",
            out,
            "--no-progress",
            "--set",
            "training.epochs=2",
        ]
        command(args, "atomic.opened:last.pt@1")
        assert not (out / "last.pt").exists()
    else:
        args = ["policy", "--config", TINY_POLICY, "--out", out, "--no-progress"]
        command(args, "atomic.opened:rl_model_1024_steps.zip@1")
        assert not list(out.glob("rl_model_*_steps.zip"))
    command(args)
    assert hidden_leftovers(out) == [] and check_complete(out) >= 3
