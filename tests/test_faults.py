"""Faults in one process: corrupt inputs of every kind, a full disk, a busy output, stale
partial directories of dead runs, and the permissions of what is written.

The kill -9 tests, which run the commands in subprocesses, are in ``test_faults_runs.py``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from leakgym.datasets.storage import DatasetError, load_dataset, verify_dataset
from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset
from leakgym.datasets import storage
from leakgym.envs.config import build_config
from leakgym.config.files import load_yaml
from leakgym.io.errors import OutputBusyError, OutputError
from leakgym.io.atomic import atomic_write_bytes, current_umask
from leakgym.io.failpoints import FAILPOINTS_ENV
from leakgym.io.locks import output_lock
from leakgym.io.owner import owner_record, owner_state
from leakgym.io.errors import CheckpointError
from leakgym.learned.checkpoint import read_checkpoint, save_checkpoint
from leakgym.config.checks import ConfigError
from leakgym_agents.cli import main as cli_main
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.detection.train import train_classifier
from leakgym_agents.speed.config import load_train_config

ROOT = Path(__file__).resolve().parents[1]
TINY_DATA = ROOT / "configs" / "dataset" / "tiny.yaml"
TINY_CLASSIFIER = ROOT / "configs" / "classifier" / "tiny.yaml"
SPLITS = {"train": 160, "val": 80}


def tiny_config(**splits):
    data = load_yaml(TINY_DATA)
    data["splits"] = splits or SPLITS
    return dataset_config(data)


def digests(directory: Path) -> dict[str, str]:
    return {
        p.relative_to(directory).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def flip(path: Path, offset: int, mask: int = 0xFF) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("faults") / "data"
    generate_dataset(tiny_config(), out, seed=0, progress=False)
    return out


@pytest.fixture
def copy(dataset, tmp_path) -> Path:
    target = tmp_path / "data"
    shutil.copytree(dataset, target)
    return target


def dead_pid() -> int:
    """The PID of a process that has exited (a fresh child, waited for)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


# -- datasets: checksums and corrupt files ------------------------------------------------
def test_a_flipped_byte_in_an_array_is_refused_when_its_split_is_used(copy):
    flip(copy / "val" / "phi.npy", -1)
    ds = load_dataset(copy)  # the cheap checks on open pass: the size and header are intact
    ds.split("train")
    with pytest.raises(DatasetError, match=r"val/phi\.npy.*split 'val', field 'phi'.*fails its checksum"):
        ds.split("val")
    with pytest.raises(DatasetError, match=r"val/phi\.npy.*fails its checksum"):
        load_dataset(copy, verify=True)
    assert load_dataset(copy, verify=False).split("val")["phi"].shape == (80,)  # explicitly unchecked


def test_the_classifier_command_refuses_a_flipped_byte(copy, tmp_path, capsys):
    flip(copy / "val" / "phi.npy", -1)
    code = cli_main(
        [
            "classifier",
            "--config",
            os.fspath(TINY_CLASSIFIER),
            "--data",
            os.fspath(copy),
            "--out",
            os.fspath(tmp_path / "run"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "val/phi.npy" in err and "fails its checksum" in err and "Traceback" not in err
    assert not (tmp_path / "run" / "last.pt").exists()


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda f: f.write_bytes(f.read_bytes()[:-7]), r"is truncated: \d+ bytes, its header and the manifest say"),
        (lambda f: f.write_bytes(f.read_bytes() + b"\0"), r"is too long"),
        (lambda f: f.write_bytes(f.read_bytes()[:40]), r"no valid \.npy header|truncated"),
        (lambda f: f.write_bytes(b"garbage"), r"no valid \.npy header"),
        (lambda f: flip(f, 0), r"no valid \.npy header"),
        (lambda f: f.unlink(), r"is missing"),
    ],
)
def test_damaged_arrays_are_refused_on_open_naming_the_file(copy, damage, message):
    damage(copy / "train" / "forces.npy")
    with pytest.raises(DatasetError, match=r"train/forces\.npy.*" + message):
        load_dataset(copy, verify=False)


def test_every_flipped_byte_of_an_array_is_caught(copy):
    """Header or data, any single byte: an error naming the file, never other data."""
    target = copy / "train" / "speed.npy"
    good = target.read_bytes()
    rng = np.random.default_rng(0)
    offsets = sorted(set(range(128)) | set(rng.integers(128, len(good), 60).tolist()))
    for offset in offsets:
        mask = int(rng.integers(1, 256))
        data = bytearray(good)
        data[offset] ^= mask
        target.write_bytes(bytes(data))
        with pytest.raises(DatasetError, match=r"train/speed\.npy"):
            load_dataset(copy).split("train")
    target.write_bytes(good)
    load_dataset(copy).split("train")


def test_a_damaged_manifest_is_refused(copy):
    manifest = copy / "manifest.json"
    good = manifest.read_bytes()
    original = json.loads(good)
    manifest.write_bytes(good[: len(good) // 2])
    with pytest.raises(DatasetError, match=r"manifest\.json.*not readable JSON"):
        load_dataset(copy)
    # A changed number (valid JSON, plausible content) fails the manifest's own checksum.
    manifest.write_bytes(good.replace(b'"seed": 0', b'"seed": 1', 1))
    with pytest.raises(DatasetError, match=r"manifest\.json.*fails its checksum"):
        load_dataset(copy)
    unsigned = dict(original)
    del unsigned["manifest_sha256"]
    manifest.write_text(json.dumps(unsigned))
    with pytest.raises(DatasetError, match="no manifest_sha256"):
        load_dataset(copy)
    rng = np.random.default_rng(1)
    for offset in rng.integers(0, len(good), 80):
        data = bytearray(good)
        data[offset] ^= int(rng.integers(1, 128))  # ASCII-preserving masks too: valid JSON happens
        manifest.write_bytes(bytes(data))
        try:
            loaded = load_dataset(copy).manifest
        except DatasetError as exc:
            assert "manifest.json" in str(exc)
        else:  # only a change JSON does not see (whitespace) may load, and then it is the same
            assert {**loaded, "manifest_sha256": original["manifest_sha256"]} == original


# -- checkpoints and configs ----------------------------------------------------------------
@pytest.fixture(scope="module")
def classifier_run(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("classifier")
    config = classifier_config(TINY_CLASSIFIER, {"training": {"epochs": 1}})
    train_classifier(config, dataset, out, progress=False)
    return out


def _same_checkpoint(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict) and isinstance(y, dict):
            if not _same_checkpoint(x, y):
                return False
        elif isinstance(x, torch.Tensor):
            if not (isinstance(y, torch.Tensor) and torch.equal(x, y)):
                return False
        elif not (x == y or (x != x and y != y)):
            return False
    return True


def test_every_damaged_classifier_checkpoint_is_refused(classifier_run, tmp_path):
    good_path = classifier_run / "best.pt"
    good = good_path.read_bytes()
    reference = read_checkpoint(good_path)
    target = tmp_path / "best.pt"
    for length in (0, 10, 100, len(good) // 2, len(good) - 30, len(good) - 1):
        target.write_bytes(good[:length])
        with pytest.raises(CheckpointError, match=r"best\.pt.*corrupt"):
            read_checkpoint(target)
    rng = np.random.default_rng(2)
    refused = 0
    for offset in rng.integers(0, len(good), 120):
        data = bytearray(good)
        data[offset] ^= int(rng.integers(1, 256))
        target.write_bytes(bytes(data))
        try:
            loaded = read_checkpoint(target)
        except CheckpointError as exc:
            assert "best.pt" in str(exc)
            refused += 1
        else:  # a byte the zip format does not use for content (padding, attributes)
            assert _same_checkpoint(loaded, reference), f"byte {offset} changed what loads"
    # Every flip is refused or harmless (above); the zip's padding and attribute bytes, which
    # hold no content, are about a sixth of a checkpoint this small (100 of these 120 flips
    # hit content), so most flips must reach the refusal path.
    assert refused >= 90


def test_a_full_disk_while_saving_a_checkpoint_keeps_the_old_one(classifier_run, tmp_path, monkeypatch):
    target = tmp_path / "best.pt"
    shutil.copy(classifier_run / "best.pt", target)
    before = target.read_bytes()
    data = read_checkpoint(target)

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError, match=r"best\.pt.*No space left on device \(ENOSPC\).*left as it was"):
        save_checkpoint(target, {k: v for k, v in data.items() if k not in ("format", "leakgym_version")})
    monkeypatch.undo()
    assert target.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["best.pt"]


@pytest.mark.parametrize(
    "path, load",
    [
        (TINY_DATA, dataset_config),
        (TINY_CLASSIFIER, classifier_config),
        (ROOT / "configs" / "policy" / "tiny.yaml", load_train_config),
        (ROOT / "configs" / "env" / "default.yaml", build_config),
    ],
)
def test_damaged_yaml_configs_give_config_errors(path, load, tmp_path):
    """Truncated or byte-flipped YAML: a ConfigError (the file's name for what YAML cannot
    read, the field's for what validation refuses), never a raw traceback. A flip that
    still gives a valid config (a digit) is indistinguishable from an edit, and is used."""
    good = path.read_bytes()
    target = tmp_path / path.name
    rng = np.random.default_rng(3)
    cases = [good[:n] for n in rng.integers(1, len(good), 15)]
    for offset in rng.integers(0, len(good), 40):
        data = bytearray(good)
        data[offset] ^= int(rng.integers(1, 256))
        cases.append(bytes(data))
    errors = 0
    for case in cases:
        target.write_bytes(case)
        try:
            load(target)
        except ConfigError as exc:
            errors += 1
            if "YAML" in str(exc) or "UTF-8" in str(exc):
                assert path.name in str(exc)
    assert errors > 10
    target.write_bytes(b"\xff\xfe binary")
    with pytest.raises(ConfigError, match=rf"{path.name}.*not UTF-8"):
        load(target)


# -- a full disk, a busy output ------------------------------------------------------------
def test_a_full_disk_while_writing_a_dataset_keeps_the_previous_one(dataset, tmp_path, monkeypatch, capsys):
    out = tmp_path / "data"
    shutil.copytree(dataset, out)
    before = digests(out)
    calls = {"n": 0}
    write = storage.NpyAppender._write

    def filling(self, data):
        calls["n"] += 1
        if calls["n"] > 20:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(self, data)

    monkeypatch.setattr(storage.NpyAppender, "_write", filling)
    with pytest.raises(
        OutputError,
        match=r"'.*data'.*No space left on device \(ENOSPC\).*left as it was and the "
        r"partial output was removed",
    ):
        generate_dataset(tiny_config(), out, seed=3, progress=False, overwrite=True)
    assert digests(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["data"]
    # Through the command: one line, no traceback, nothing at a new --out.
    calls["n"] = 0
    code = cli_main(
        [
            "dataset",
            "--config",
            os.fspath(TINY_DATA),
            "--out",
            os.fspath(tmp_path / "new"),
            "--set",
            "splits.train=160",
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def full_disk_for(monkeypatch, name: str) -> list[str]:
    """Make the fsync of the atomic write of the file ``name`` fail with ENOSPC; returns the
    temporary files it failed for."""
    real, hit = os.fsync, []

    def fsync(fd):
        written = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
        if written.startswith(f".{name}.") and written.endswith(".tmp"):  # atomic_open's temporary
            hit.append(written)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return hit


def test_a_full_disk_while_writing_the_manifest(tmp_path, monkeypatch):
    hit = full_disk_for(monkeypatch, storage.MANIFEST)
    with pytest.raises(OutputError, match=r"manifest\.json.*ENOSPC") as failure:
        generate_dataset(tiny_config(train=40), tmp_path / "d", seed=0, progress=False)
    assert len(hit) == 1 and "owner" not in str(failure.value)
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_while_writing_the_owner_record(tmp_path, monkeypatch):
    hit = full_disk_for(monkeypatch, storage.OWNER)
    with pytest.raises(OutputError, match=r"\.owner\.json.*ENOSPC.*nothing was written"):
        generate_dataset(tiny_config(train=40), tmp_path / "d", seed=0, progress=False)
    assert len(hit) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_second_writer_of_the_same_output_fails_at_once(dataset, tmp_path, capsys):
    out = tmp_path / "data"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from leakgym.io.locks import output_lock\n"
            f"with output_lock({os.fspath(out)!r}, command='dataset'):\n"
            "    print('locked', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "locked\n"
        code = cli_main(["dataset", "--config", os.fspath(TINY_DATA), "--out", os.fspath(out), "--no-progress"])
        err = capsys.readouterr().err
        assert code == 1 and f"pid {holder.pid}" in err and "being written by another run (" in err
        assert ", dataset); wait for it" in err and "Traceback" not in err
        with pytest.raises(OutputBusyError, match="another run"):
            train_classifier(classifier_config(TINY_CLASSIFIER), dataset, out, progress=False)
        assert not out.exists()
    finally:
        holder.communicate("", timeout=60)
    assert list(tmp_path.iterdir()) == []  # the lock file goes with its holder
    with output_lock(out), output_lock(out):  # re-entrant within one process
        pass


@pytest.mark.slow
def test_failpoints_kill_at_the_chosen_hit():
    code = (
        "from leakgym.io.failpoints import failpoint\n"
        "for i in range(5):\n"
        "    failpoint('demo', f'file{i}.txt'); print(i, flush=True)\n"
    )
    for spec, printed in [("demo@3", "0\n1\n"), ("demo:file4.*", "0\n1\n2\n3\n"), ("other", "0\n1\n2\n3\n4\n")]:
        child = subprocess.run(
            [sys.executable, "-c", code],
            env={**os.environ, FAILPOINTS_ENV: spec},
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert child.stdout == printed
        assert child.returncode == (0 if spec == "other" else -9)


# -- stale partial directories and temporary files ----------------------------------------
def _partial(parent: Path, name: str, tag: str, record) -> Path:
    folder = parent / f".{name}.{tag}.partial"
    (folder / "train").mkdir(parents=True)
    (folder / "train" / "forces.npy").write_bytes(b"half")
    if record is not None:
        (folder / storage.OWNER).write_text(json.dumps(record))
    return folder


@pytest.mark.slow
def test_partial_directories_of_dead_runs_are_removed_and_others_reported(tmp_path, caplog):
    me = owner_record()
    dead = {**me, "pid": dead_pid()}
    reused = {**me, "pid": os.getppid(), "process_start": -1}  # a live PID that started at another time
    elsewhere = {**me, "host": socket.gethostname() + "-other"}
    assert owner_state(dead) == owner_state(reused) == "dead" and owner_state(elsewhere) == "unknown"
    gone = [_partial(tmp_path, "data", "aaaaaaaa", dead), _partial(tmp_path, "data", "bbbbbbbb", reused)]
    kept = [
        _partial(tmp_path, "data", "cccccccc", elsewhere),
        _partial(tmp_path, "data", "dddddddd", None),
        _partial(tmp_path, "other", "eeeeeeee", dead),
    ]  # another output's: not ours to judge
    with caplog.at_level(logging.WARNING, logger="leakgym"):
        generate_dataset(tiny_config(train=40), tmp_path / "data", seed=0, progress=False)
    assert not any(p.exists() for p in gone) and all(p.exists() for p in kept)
    text = caplog.text
    assert text.count("removed the stale partial directory") == 2 and f"pid {dead['pid']}" in text
    assert text.count("rm -rf") == 2 and os.fspath(kept[1]) in text
    verify_dataset(tmp_path / "data")


@pytest.mark.slow
def test_temporary_files_of_dead_writers_are_removed(tmp_path):
    host = socket.gethostname()
    dead = tmp_path / f".x.json.abcdefgh.{dead_pid()}@{host}.tmp"
    alive = tmp_path / f".x.json.ijklmnop.{os.getppid()}@{host}.tmp"
    other = tmp_path / f".x.json.qrstuvwx.1@{host}-other.tmp"
    for path in (dead, alive, other):
        path.write_bytes(b"partial")
    atomic_write_bytes(tmp_path / "y.json", b"{}")
    assert not dead.exists() and alive.exists() and other.exists()


# -- permissions ----------------------------------------------------------------------------
@pytest.mark.parametrize("umask, file_mode, dir_mode", [(0o022, 0o644, 0o755), (0o027, 0o640, 0o750)])
def test_outputs_respect_the_umask(umask, file_mode, dir_mode, tmp_path):
    previous = os.umask(umask)
    try:
        assert current_umask() == umask
        generate_dataset(tiny_config(train=40, val=40), tmp_path / "data", seed=0, progress=False)
        generate_dataset(tiny_config(train=40, val=40), tmp_path / "data", seed=1, progress=False, overwrite=True)
        if umask == 0o022:
            config = classifier_config(TINY_CLASSIFIER, {"training": {"epochs": 1}})
            train_classifier(config, tmp_path / "data", tmp_path / "run", progress=False)
    finally:
        os.umask(previous)
    paths = [p for p in tmp_path.rglob("*")]
    assert len(paths) > 10
    for path in [tmp_path / "data", *paths]:
        mode = path.stat().st_mode & 0o777
        assert mode == (dir_mode if path.is_dir() else file_mode), f"{path}: {oct(mode)}"


# -- environments: a refused action changes nothing ------------------------------------------
@pytest.mark.parametrize("mode", ["next_step", "same_step", "disabled", "sb3"])
def test_a_refused_action_right_after_an_episode_end_changes_nothing(mode, small_kwargs):
    """The contract: NaN/inf actions raise ValueError and leave the env as it was, also when
    an autoreset is due (the native env in NEXT_STEP mode used to reset before refusing)."""
    from gymnasium.vector import AutoresetMode

    from leakgym.envs.vector import PipeInspectionVectorEnv
    from leakgym.sb3 import PipeInspectionSB3VecEnv

    def make():
        if mode == "sb3":
            env = PipeInspectionSB3VecEnv(3, seed=5, **small_kwargs)
            return env, env.reset
        env = PipeInspectionVectorEnv(3, autoreset_mode=AutoresetMode[mode.upper()], **small_kwargs)
        return env, lambda: env.reset(seed=5)[0]

    (a, reset_a), (b, reset_b) = make(), make()
    reset_a(), reset_b()
    action = np.full((3, 1), 0.7, dtype=np.float32)
    bad = action.copy()
    bad[1, 0] = np.nan
    refused = 0
    for _ in range(1500):
        out_a, out_b = a.step(action), b.step(action)
        assert np.array_equal(out_a[0], out_b[0]) and np.array_equal(out_a[1], out_b[1])
        done = out_a[2] if mode == "sb3" else out_a[2] | out_a[3]
        if done.any():
            for wrong in (bad, np.full((3, 1), np.inf, dtype=np.float32)):
                with pytest.raises(ValueError, match="finite"):
                    a.step(wrong)
                refused += 1
            if mode == "disabled":
                a.reset(options={"reset_mask": done}), b.reset(options={"reset_mask": done})
            if refused >= 4:
                break
    assert refused >= 4
