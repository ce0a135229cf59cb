"""Reliability and security guarantees, one test each (see docs/reliability.md).

Unsafe torch versions, outputs that are not provably ours, symlinked or foreign lock files,
a full disk inside ``torch.save``, check-then-use races, durability of renames, dataset
paths and checksums, non-finite config values, duplicate YAML keys, checkpoint statistics,
resume checks and the single env's episode end. Unit-level and fast; the short training
runs are marked ``slow``.
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import math
import os
import re
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
import tomllib
import torch

from leakgym.config.build import to_dict
from leakgym.config.checks import ConfigError
from leakgym.config.files import load_yaml
from leakgym.datasets import storage
from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset
from leakgym.datasets.storage import DatasetError, load_dataset
from leakgym.io.atomic import atomic_write_bytes
from leakgym.io.errors import CheckpointError, OutputError
from leakgym.io.locks import output_lock
from leakgym.learned.checkpoint import load_model, read_checkpoint, save_checkpoint
from leakgym.learned.model import LeakNet, ModelParams

ROOT = Path(__file__).resolve().parents[1]
TINY_DATA = ROOT / "configs" / "dataset" / "tiny.yaml"


def tiny_dataset_config(**splits):
    data = load_yaml(TINY_DATA)
    data["splits"] = splits or {"train": 8, "val": 4}
    return dataset_config(data)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reliability") / "data"
    generate_dataset(tiny_dataset_config(), out, seed=0, progress=False)
    return out


def leaknet_payload(window: int = 64) -> dict:
    params = ModelParams(channels=(4,), kernel_sizes=(5,), strides=(2,), hidden=8, templates=1, template_taps=5)
    model = LeakNet(window, params)
    return {
        "config": {},
        "model": to_dict(params),
        "normalisation": model.normalisation(),
        "detector": {"window_samples": window, "sample_rate_hz": 200.0, "stride": 8, "threshold": 1.0},
        "state_dict": model.state_dict(),
    }


class Opens:
    """Counts the opens of files whose name is ``name`` (``open`` and ``os.open``)."""

    def __init__(self, monkeypatch, name: str) -> None:
        self.count = 0
        real_open, real_os_open = builtins.open, os.open

        def counting_open(file, *args, **kwargs):
            if isinstance(file, (str, os.PathLike)) and Path(file).name == name:
                self.count += 1
            return real_open(file, *args, **kwargs)

        def counting_os_open(path, *args, **kwargs):
            if Path(path).name == name:
                self.count += 1
            return real_os_open(path, *args, **kwargs)

        monkeypatch.setattr(builtins, "open", counting_open)
        monkeypatch.setattr(io, "open", counting_open)
        monkeypatch.setattr(os, "open", counting_os_open)


# -- 1. torch versions ----------------------------------------------------------------------
def test_the_torch_floor_excludes_the_releases_with_loader_cves():
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (torch_spec,) = [d for d in dependencies if d.replace(" ", "").startswith("torch>=")]
    floor = tuple(int(x) for x in torch_spec.split(">=")[1].split(",")[0].split("."))
    assert floor >= (2, 10), torch_spec
    pins = (ROOT / "constraints.txt").read_text()
    assert "torch==2.13.0" in pins


@pytest.mark.parametrize("version", ["2.4.1", "2.5.1+cpu", "2.9.1"])
def test_an_old_torch_refuses_to_load_checkpoints(version, tmp_path, monkeypatch):
    path = tmp_path / "model.pt"
    save_checkpoint(path, leaknet_payload())
    read_checkpoint(path)  # loads on this torch
    monkeypatch.setattr(torch, "__version__", version)
    with pytest.raises(CheckpointError, match=rf"torch {re.escape(version)}.*CVE-2025-32434.*torch>=2\.10"):
        read_checkpoint(path)
    from leakgym_agents.speed.checkpoint import load_model as load_policy

    with pytest.raises(CheckpointError, match=rf"policy checkpoint .*torch {re.escape(version)}"):
        load_policy(tmp_path / "policy.zip", None)


# -- 2. dataset --overwrite -----------------------------------------------------------------
def test_overwrite_refuses_a_folder_that_is_not_a_dataset(dataset, tmp_path):
    parent = tmp_path / "data"
    shutil.copytree(dataset, parent / "small")
    (parent / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match=rf"--overwrite refuses '{re.escape(os.fspath(parent))}'.*manifest"):
        generate_dataset(tiny_dataset_config(), parent, seed=1, progress=False, overwrite=True)
    assert (parent / "notes.txt").read_text() == "keep me" and (parent / "small" / "manifest.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]  # nothing generated beside it


def test_overwrite_refuses_a_dataset_folder_holding_other_files(dataset, tmp_path):
    target = tmp_path / "data"
    shutil.copytree(dataset, target)
    shutil.copytree(dataset, target / "another")
    with pytest.raises(FileExistsError, match=r"holds 'another'"):
        generate_dataset(tiny_dataset_config(), target, seed=1, progress=False, overwrite=True)
    assert (target / "another" / "manifest.json").is_file()


def test_overwrite_replaces_a_dataset(dataset, tmp_path):
    target = tmp_path / "data"
    shutil.copytree(dataset, target)
    generate_dataset(tiny_dataset_config(), target, seed=1, progress=False, overwrite=True)
    assert json.loads((target / "manifest.json").read_text())["seed"] == 1


# -- 4. lock files --------------------------------------------------------------------------
def test_a_symlinked_lock_file_is_refused_and_its_target_kept(tmp_path):
    victim = tmp_path / "bashrc"
    victim.write_text("export PATH=...\n")
    (tmp_path / ".out.lock").symlink_to(victim)
    with pytest.raises(OutputError, match=r"\.out\.lock.*symbolic link"), output_lock(tmp_path / "out"):
        pass
    assert victim.read_text() == "export PATH=...\n" and (tmp_path / ".out.lock").is_symlink()


def test_a_lock_path_holding_another_file_is_not_emptied(tmp_path):
    other = tmp_path / ".out.lock"
    other.write_text("somebody's notes\n")
    with (
        pytest.raises(OutputError, match=r"\.out\.lock.*other than a leakgym owner record"),
        output_lock(tmp_path / "out"),
    ):
        pass
    assert other.read_text() == "somebody's notes\n"
    linked = tmp_path / ".linked.lock"
    (tmp_path / "keep").write_text("")
    os.link(tmp_path / "keep", linked)
    with pytest.raises(OutputError, match=r"\.linked\.lock.*2 names"), output_lock(tmp_path / "linked"):
        pass


def test_a_stale_lock_of_a_killed_run_is_reused(tmp_path):
    (tmp_path / ".out.lock").write_text(json.dumps({"pid": 1, "host": "elsewhere"}))
    with output_lock(tmp_path / "out", command="test") as lock:
        assert json.loads(lock.read_text())["command"] == "test"
    assert not (tmp_path / ".out.lock").exists()


# -- 5. a full disk inside torch.save -------------------------------------------------------
class FullDisk(io.FileIO):
    """A file whose writes fail with ENOSPC once ``room`` bytes are written."""

    room = 200

    def write(self, data):
        if self.tell() + len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(data)


def test_a_full_disk_inside_torch_save_is_one_line_and_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "best.pt"
    save_checkpoint(target, leaknet_payload())
    before = target.read_bytes()
    real_fdopen = os.fdopen

    def full_fdopen(fd, mode="r", *args, **kwargs):
        if "b" in mode and "w" in mode:
            return FullDisk(fd, "w", closefd=True)  # unbuffered: the failure comes inside torch.save
        return real_fdopen(fd, mode, *args, **kwargs)

    monkeypatch.setattr(os, "fdopen", full_fdopen)
    with pytest.raises(OutputError, match=r"writing '.*best\.pt' failed: No space left on device \(ENOSPC\)") as info:
        save_checkpoint(target, leaknet_payload())
    assert "\n" not in str(info.value)
    monkeypatch.undo()
    assert target.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["best.pt"]


def test_a_torch_writer_runtime_error_becomes_an_output_error(tmp_path, monkeypatch):
    target = tmp_path / "last.pt"
    save_checkpoint(target, leaknet_payload())
    before = target.read_bytes()

    def failing_save(obj, handle, *args, **kwargs):
        handle.write(b"PK")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OutputError, match=r"writing '.*last\.pt' failed: \[enforce fail.*left as it was"):
        save_checkpoint(target, leaknet_payload())
    assert target.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["last.pt"]


# -- 6 and 8. one read of each file ---------------------------------------------------------
def test_a_split_is_hashed_and_mapped_from_one_open(dataset, monkeypatch):
    data = load_dataset(dataset)
    opens = Opens(monkeypatch, "phi.npy")
    split = data.split("train")
    assert opens.count == 1
    assert isinstance(split["phi"], np.memmap) and not split["phi"].flags.writeable


def test_a_split_mapped_after_a_swap_is_refused(dataset, tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(dataset, copy)
    data = load_dataset(copy)
    phi = copy / "train" / "phi.npy"
    assert phi.is_file()
    array = np.load(phi)
    np.save(phi, array + 1.0)  # same shape and size, other bytes
    with pytest.raises(DatasetError, match=r"phi\.npy.*fails its checksum"):
        data.split("train")


@pytest.mark.parametrize("bad", ["../other/phi.npy", "/etc/passwd", "train/../../phi.npy", "C:\\phi.npy"])
def test_manifest_paths_outside_the_dataset_are_refused(dataset, tmp_path, bad):
    copy = tmp_path / "data"
    shutil.copytree(dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["splits"]["train"]["files"]["phi"]["path"] = bad
    storage.write_manifest(copy, manifest)
    with pytest.raises(DatasetError, match=r"leaves the dataset directory"):
        load_dataset(copy)


# -- 7. durability ----------------------------------------------------------------------------
def fsynced(monkeypatch) -> list[tuple[bool, int]]:
    """Record ``(is_directory, inode)`` of every fsync."""
    calls: list[tuple[bool, int]] = []
    real = os.fsync

    def spy(fd):
        st = os.fstat(fd)
        calls.append((stat.S_ISDIR(st.st_mode), st.st_ino))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    return calls


def test_an_atomic_write_fsyncs_its_directory_after_the_rename(tmp_path, monkeypatch):
    calls = fsynced(monkeypatch)
    atomic_write_bytes(tmp_path / "x.bin", b"data")
    assert (False, (tmp_path / "x.bin").stat().st_ino) in calls
    assert (True, tmp_path.stat().st_ino) in calls


def test_the_owner_record_of_a_partial_directory_is_written_atomically(tmp_path, monkeypatch):
    replaced = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (replaced.append(Path(b).name), real(a, b))[1])
    folder = storage._make_private_dir(tmp_path, ".x.", ".partial")
    assert storage.OWNER in replaced and json.loads((folder / storage.OWNER).read_text())["pid"] == os.getpid()


# -- 9. config values -----------------------------------------------------------------------
@pytest.mark.parametrize("field", ["static_friction_ratio", "detach_end_deg"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_contact_params_refuse_non_finite_values(field, value):
    from leakgym.physics.model_params import ContactParams

    with pytest.raises(ConfigError, match=rf"ContactParams\.{field}"):
        ContactParams(**{field: value})


def _model_float_fields():
    import dataclasses

    from leakgym.physics import model_params

    for cls in (
        model_params.TimingParams,
        model_params.RobotParams,
        model_params.ContactParams,
        model_params.NoiseParams,
        model_params.SensorParams,
    ):
        for field in dataclasses.fields(cls):
            if isinstance(getattr(cls(), field.name), float):
                yield pytest.param(cls, field.name, id=f"{cls.__name__}.{field.name}")


@pytest.mark.parametrize(("cls", "field"), list(_model_float_fields()))
def test_every_model_parameter_refuses_nan_and_infinities(cls, field):
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field}"):
            cls(**{field: value})


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_log_std_init_must_be_finite(value):
    from leakgym_agents.speed.config import PolicyKwargs

    with pytest.raises(ConfigError, match=r"log_std_init must be finite"):
        PolicyKwargs(log_std_init=value)
    assert PolicyKwargs(log_std_init=-1.0).log_std_init == -1.0


@pytest.mark.parametrize("text", ["infinity", "-Infinity", "nan", "inf", "+inf", "NaN"])
def test_overrides_convert_only_finite_numbers(text):
    from leakgym.config.overrides import parse_override

    assert parse_override(f"x={text}") == (["x"], text)
    assert parse_override("x=1e-3") == (["x"], 1e-3)


def test_a_non_finite_override_is_refused_by_a_numeric_field():
    from leakgym_agents.speed.config import load_train_config

    with pytest.raises(ConfigError, match=r"learning_rate"):
        load_train_config(ROOT / "configs" / "policy" / "tiny.yaml", ["learning_rate=infinity"])


def test_duplicate_yaml_keys_are_refused_naming_the_key_and_lines(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("seed: 0\ntraining:\n  epochs: 2\n  batch_size: 8\n  epochs: 5\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml.*'epochs' is given twice: on line 3 and again on line 5"):
        load_yaml(path)
    from leakgym.config.overrides import parse_override

    with pytest.raises(ConfigError, match=r"'a' is given twice"):
        parse_override("x={a: 1, a: 2}")


# -- 10. checkpoint statistics ----------------------------------------------------------------
def test_vecnormalize_epsilon_zero_is_refused():
    from leakgym_agents.speed.checkpoint import check_normalization

    stats = {
        "norm_obs": True,
        "norm_reward": False,
        "clip_obs": 10.0,
        "clip_reward": 10.0,
        "gamma": 0.99,
        "epsilon": 1e-8,
        "ret_mean": 0.0,
        "ret_var": 1.0,
        "ret_count": 1.0,
        "obs_mean": [0.0, 0.0],
        "obs_var": [0.0, 1.0],
        "obs_count": 10.0,
    }
    check_normalization(stats, 2)
    with pytest.raises(CheckpointError, match=r"epsilon"):
        check_normalization({**stats, "epsilon": 0.0}, 2)


def test_a_leaknet_normalisation_of_another_shape_is_a_checkpoint_error(tmp_path):
    payload = leaknet_payload()
    key = next(iter(payload["normalisation"]))
    payload["normalisation"][key] = [float(x) for x in np.ravel(payload["normalisation"][key])] + [0.0, 0.0]
    path = tmp_path / "bad.pt"
    save_checkpoint(path, payload)
    with pytest.raises(CheckpointError, match=rf"bad\.pt.*normalisation {key}"):
        load_model(path)


# -- 12. the single env ---------------------------------------------------------------------
def test_the_single_env_refuses_step_after_the_episode_end(small_kwargs):
    from gymnasium.error import ResetNeeded

    from leakgym.envs.pipe_inspection import PipeInspectionEnv

    env = PipeInspectionEnv(**{**small_kwargs, "episode": {"max_time_s": 0.5}})
    for _ in range(2):
        env.reset(seed=3)
        for _ in range(1000):
            _, _, terminated, truncated, _ = env.step(np.array([0.2]))
            if terminated or truncated:
                break
        assert terminated or truncated
        with pytest.raises(ResetNeeded, match=r"reset\(\)"):
            env.step(np.array([0.2]))


def test_a_nan_action_error_names_the_count_and_the_first_entries(quiet_detector):
    from leakgym.envs.vector import PipeInspectionVectorEnv

    env = PipeInspectionVectorEnv(64, detector=quiet_detector)
    env.reset(seed=0)
    actions = np.zeros((64, 1))
    actions[[3, 7, 9, 20, 30, 40, 50], 0] = np.nan
    with pytest.raises(ValueError) as info:
        env.step(actions)
    message = str(info.value)
    assert "7 of 64" in message and "[3]=nan" in message and "[7]=nan" in message and len(message) < 200


# -- 11. resume ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def classifier_run(dataset, tmp_path_factory) -> Path:
    from leakgym_agents.detection.config import classifier_config
    from leakgym_agents.detection.train import train_classifier

    out = tmp_path_factory.mktemp("classifier")
    config = classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"epochs": 1}})
    train_classifier(config, dataset, out, progress=False)
    return out


def _resume(classifier_run, dataset, tmp_path, checkpoint="last.pt", overrides=None):
    from leakgym_agents.detection.config import classifier_config
    from leakgym_agents.detection.train import train_classifier

    config = classifier_config(
        ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"epochs": 1}, **(overrides or {})}
    )
    return train_classifier(config, dataset, tmp_path / "out", resume=classifier_run / checkpoint, progress=False)


def test_classifier_resume_from_last_pt_continues(classifier_run, dataset, tmp_path):
    assert _resume(classifier_run, dataset, tmp_path, overrides={"threads": 2})["epochs"] == 1


def test_classifier_resume_refuses_best_pt(classifier_run, dataset, tmp_path):
    with pytest.raises(CheckpointError, match=r"best\.pt.*resume from the run's last\.pt"):
        _resume(classifier_run, dataset, tmp_path, "best.pt")


def test_classifier_resume_refuses_other_training_settings(classifier_run, dataset, tmp_path):
    with pytest.raises(CheckpointError, match=r"other settings \(training\.learning_rate: 0\.003 -> 0\.001"):
        _resume(classifier_run, dataset, tmp_path, overrides={"training": {"epochs": 1, "learning_rate": 0.001}})


def test_classifier_resume_refuses_another_dataset(classifier_run, dataset, tmp_path):
    from leakgym_agents.detection.config import classifier_config
    from leakgym_agents.detection.train import train_classifier

    other = tmp_path / "other"
    generate_dataset(tiny_dataset_config(), other, seed=5, progress=False)
    config = classifier_config(ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"epochs": 1}})
    with pytest.raises(CheckpointError, match=r"another dataset \(manifest sha256"):
        train_classifier(config, other, tmp_path / "out", resume=classifier_run / "last.pt", progress=False)


def test_a_replay_buffer_round_trips_without_pickles(tmp_path):
    from gymnasium import spaces
    from leakgym_agents.speed.replay import load_replay, replay_path, save_replay
    from stable_baselines3.common.buffers import ReplayBuffer

    obs, act = spaces.Box(-1, 1, (3,), np.float32), spaces.Box(-1, 1, (1,), np.float32)
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(16, obs, act, n_envs=2)  # 8 rows of 2 envs
    for _ in range(5):
        o = rng.random((2, 3), dtype=np.float32)
        buffer.add(o, o + 1, rng.random((2, 1), dtype=np.float32), rng.random(2), np.array([0.0, 1.0]), [{}, {}])
    path = save_replay(buffer, replay_path(tmp_path / "rl_model_10_steps.zip"))
    assert path.name == "rl_model_10_steps.replay.npz"
    with np.load(path, allow_pickle=False) as data:
        assert "pos" in data
    restored = ReplayBuffer(16, obs, act, n_envs=2)
    load_replay(restored, path)
    assert restored.pos == buffer.pos == 5 and not restored.full
    for field in ("observations", "next_observations", "actions", "rewards", "dones"):
        assert np.array_equal(getattr(restored, field), getattr(buffer, field))
    with pytest.raises(CheckpointError, match=r"rl_model_10_steps\.replay\.npz.*observations"):
        load_replay(ReplayBuffer(16, spaces.Box(-1, 1, (4,), np.float32), act, n_envs=2), path)


def test_progress_csv_is_written_atomically_in_sb3s_format(tmp_path, monkeypatch):
    from leakgym_agents.speed.run_dir import run_logger
    from stable_baselines3.common.logger import CSVOutputFormat

    replaced = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (replaced.append(Path(b).name), real(a, b))[1])
    logger = run_logger(tmp_path / "run", tensorboard=False)
    reference = CSVOutputFormat(os.fspath(tmp_path / "reference.csv"))
    rows = [{"a": 1, "b": "x,y"}, {"a": 2, "c": 0.5}, {"b": 'q"'}]
    for row in rows:
        for key, value in row.items():
            logger.record(key, value)
        logger.dump(0)
        reference.write(row, {key: None for key in row})
    reference.close()
    assert replaced.count("progress.csv") == len(rows)
    assert (tmp_path / "run" / "progress.csv").read_text() == (tmp_path / "reference.csv").read_text()


# -- 3. sweeps --------------------------------------------------------------------------------
def _hold_lock(path: Path):
    import subprocess
    import sys

    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import sys; from leakgym.io.locks import output_lock\n"
                f"with output_lock({os.fspath(path)!r}, command='sweep'):\n"
                "    print('locked', flush=True); sys.stdin.read()"
            ),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout.readline().strip() == "locked"
    return child


@pytest.mark.slow
def test_a_sweep_trial_held_by_another_process_is_not_deleted(tmp_path, monkeypatch):
    from leakgym_agents import sweep_trials
    from leakgym_agents.speed import training

    from leakgym.io.errors import OutputBusyError

    def no_training(*args, **kwargs):
        raise AssertionError("trained a trial that another process holds")

    monkeypatch.setattr(training, "train_policy", no_training)
    folder = tmp_path / "trials" / "seed0-abc"
    (folder / "policy").mkdir(parents=True)
    (folder / "policy" / "progress.csv").write_text("still training\n")
    child = _hold_lock(folder)
    try:
        with pytest.raises(OutputBusyError, match=r"seed0-abc.*another run"):
            sweep_trials.run_trial("configs/policy/tiny.yaml", sweep_trials.Trial((), 0), os.fspath(folder), 1, 0)
        assert (folder / "policy" / "progress.csv").read_text() == "still training\n"
    finally:
        child.communicate("")


@pytest.mark.slow
def test_a_second_sweep_into_the_same_folder_fails_at_once(tmp_path, capsys):
    from leakgym_agents import sweep

    config = tmp_path / "sweep.yaml"
    config.write_text("policy_config: configs/policy/tiny.yaml\nseeds: [0]\n")
    out = tmp_path / "sweep"
    child = _hold_lock(out)
    try:
        assert sweep.main(["--config", os.fspath(config), "--out", os.fspath(out), "--backend", "local"]) == 1
    finally:
        child.communicate("")
    assert "is being written by another run" in capsys.readouterr().err
    assert not (out / "sweep.json").exists()


def test_the_sweep_summary_markdown_is_written_atomically(tmp_path, monkeypatch):
    from leakgym_agents import sweep
    from leakgym_agents.distributed import Backend
    from leakgym_agents.sweep_trials import load_sweep_config

    monkeypatch.setattr(sweep, "run_tasks", lambda f, tasks, backend, **kw: [{"trial_id": "t"} for _ in tasks])
    monkeypatch.setattr(sweep, "aggregate", lambda results, seed: {"trials": len(results)})
    monkeypatch.setattr(sweep, "format_markdown", lambda summary: "# summary\n")
    monkeypatch.setattr(sweep, "seeds_figure", lambda *args: None)
    replaced = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (replaced.append(Path(b).name), real(a, b))[1])
    config = tmp_path / "sweep.yaml"
    config.write_text("policy_config: configs/policy/tiny.yaml\nseeds: [0, 1]\n")
    sweep.run_sweep(load_sweep_config(config), tmp_path / "out", Backend(kind="local"), log=lambda _: None)
    assert "summary.md" in replaced and (tmp_path / "out" / "summary.md").read_text() == "# summary\n"


# -- 13. workers ----------------------------------------------------------------------------
def _pool_task(i: int, folder: str) -> int:
    """Task 0 kills its worker the first time; every run of every task is logged."""
    import time

    with open(os.path.join(folder, f"runs-{i}"), "a") as handle:
        handle.write("run\n")
    if i == 0 and not os.path.exists(os.path.join(folder, "died")):
        open(os.path.join(folder, "died"), "w").close()
        time.sleep(0.3)
        os._exit(3)
    time.sleep(1.5 if i else 0.0)
    return i * 10


def _numba_threads() -> int:
    import numba

    return numba.config.NUMBA_NUM_THREADS


@pytest.mark.slow
def test_a_worker_starts_with_its_thread_limits():
    """Numba reads NUMBA_NUM_THREADS once, when the worker imports it: the worker's
    environment must hold it from the start, or a kernel compiled later fails."""
    from leakgym_agents.distributed import Backend, run_tasks

    assert run_tasks(_numba_threads, [()], Backend(kind="local", workers=1)) == [1]


@pytest.mark.slow
def test_a_dead_worker_costs_only_its_own_task_a_retry(tmp_path):
    from leakgym_agents.distributed import Backend, run_tasks

    backend = Backend(kind="local", workers=3, max_retries=1)
    assert run_tasks(_pool_task, [(i, os.fspath(tmp_path)) for i in range(3)], backend) == [0, 10, 20]
    runs = {i: (tmp_path / f"runs-{i}").read_text().count("run") for i in range(3)}
    assert runs == {0: 2, 1: 1, 2: 1}


@pytest.mark.slow
def test_a_task_whose_worker_keeps_dying_is_named(tmp_path):
    from leakgym_agents.distributed import Backend, run_tasks

    backend = Backend(kind="local", workers=3, max_retries=0)
    with pytest.raises(RuntimeError, match=r"task 0 \(first\) failed: its worker process died 1 times"):
        run_tasks(_pool_task, [(i, os.fspath(tmp_path)) for i in range(3)], backend, names=["first", "b", "c"])


class FakeRay:
    """Enough of Ray's API for the driver side of ``_run_ray`` and ``init_ray``."""

    class WorkerCrashedError(Exception):
        pass

    def __init__(self) -> None:
        self.init_kwargs: dict = {}
        self.cancelled: list = []

    def is_initialized(self):
        return bool(self.init_kwargs)

    def init(self, **kwargs):
        self.init_kwargs = kwargs

    def remote(self, **options):
        def wrap(function):
            class Remote:
                @staticmethod
                def remote(*args):
                    return ("ref", args)

            return Remote

        return wrap

    def wait(self, pending, num_returns=1):
        return pending[:1], pending[1:]

    def get(self, ref):
        if ref[1][0] == 2:
            raise self.WorkerCrashedError("the worker died")
        return ref[1][0]

    def cancel(self, ref):
        self.cancelled.append(ref)


def test_ray_errors_name_the_task_and_workers_get_their_env_on_a_cluster(monkeypatch):
    import sys

    from leakgym_agents import distributed

    fake = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(distributed, "ray_available", lambda: True)
    backend = distributed.Backend(kind="ray", address="ray://cluster:10001")
    with pytest.raises(RuntimeError, match=r"task 2 \(seed2-x\) failed: WorkerCrashedError: the worker died"):
        distributed.run_tasks(
            lambda x: x, [(0,), (1,), (2,), (3,)], backend, names=["seed0-x", "seed1-x", "seed2-x", "seed3-x"]
        )
    assert fake.init_kwargs["address"] == "ray://cluster:10001"
    assert fake.init_kwargs["runtime_env"]["env_vars"] == distributed.WORKER_ENV
    assert fake.cancelled == [("ref", (3,))]


# -- policies: durability, one read, reproducibility (short runs) -------------------------------
SHORT_POLICY = ["n_timesteps=256", "n_steps=64", "batch_size=64", "eval_freq=128", "save_freq=0", "n_eval_episodes=1"]


def _train_short(out: Path, *extra: str) -> Path:
    from leakgym_agents.speed.training import train_policy

    return train_policy(
        ROOT / "configs" / "policy" / "tiny.yaml", out, progress=False, overrides=SHORT_POLICY + list(extra)
    )


def _weights(final: Path) -> dict:
    from gymnasium import spaces
    from leakgym_agents.speed.checkpoint import load_model as load_policy
    from leakgym_agents.speed.checkpoint import read_meta

    meta = read_meta(final)
    space = spaces.Box(-np.inf, np.inf, shape=tuple(meta["observation_shape"]), dtype=np.float32)
    model, _ = load_policy(final, space)
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A short PPO run, with every fsync recorded."""
    out = tmp_path_factory.mktemp("short_policy")
    calls: list[tuple[bool, int]] = []
    real = os.fsync

    def spy(fd):
        st = os.fstat(fd)
        calls.append((stat.S_ISDIR(st.st_mode), st.st_ino))
        return real(fd)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "fsync", spy)
        final = _train_short(out)
    return out, final, calls


@pytest.mark.slow
def test_the_evaluation_npz_is_fsynced_before_its_rename(short_run):
    out, _, calls = short_run
    assert (False, (out / "evaluations.npz").stat().st_ino) in calls
    assert (True, out.stat().st_ino) in calls


@pytest.mark.slow
def test_the_policy_loader_and_shipping_read_the_zip_once(short_run, tmp_path, monkeypatch):
    from gymnasium import spaces
    from leakgym_agents.ship import ship_policy
    from leakgym_agents.speed.checkpoint import load_model as load_policy
    from leakgym_agents.speed.checkpoint import read_meta

    _, final, _ = short_run
    space = spaces.Box(-np.inf, np.inf, shape=tuple(read_meta(final)["observation_shape"]), dtype=np.float32)
    opens = Opens(monkeypatch, final.name)
    load_policy(final, space)
    assert opens.count == 1
    opens.count = 0
    shipped = ship_policy(final, tmp_path)
    assert opens.count == 1
    # Shipping rewrites the zip (training state and pickles stripped); the weights are the source's.
    shipped_weights, source_weights = _weights(shipped), _weights(final)
    assert shipped_weights.keys() == source_weights.keys()
    assert all(torch.equal(value, shipped_weights[name]) for name, value in source_weights.items())


@pytest.mark.slow
def test_policy_training_is_bit_for_bit_from_a_seed_and_on_one_or_two_threads(short_run, tmp_path):
    _, final, _ = short_run
    reference = _weights(final)
    again = _weights(_train_short(tmp_path / "again"))
    two_threads = _weights(_train_short(tmp_path / "threads", "torch_threads=2"))
    other_seed = _weights(_train_short(tmp_path / "seed", "seed=1"))
    for name, value in reference.items():
        assert torch.equal(value, again[name]), name
        assert torch.equal(value, two_threads[name]), name
    assert any(not torch.equal(value, other_seed[name]) for name, value in reference.items())


TINY_SAC = """
leakgym/PipeInspection-v0:
  algo: sac
  n_envs: 2
  n_timesteps: 128
  policy: MlpPolicy
  policy_kwargs: {net_arch: [16]}
  normalize: {norm_obs: true, norm_reward: false}
  env_kwargs:
    detector: {kind: matched_filter, calibration_samples: 6000, speed_bins: 6}
    scenario: {section_length: 4.0, joint_spacing: 2.0, start_margin: 0.5, min_feature_gap: 0.3}
    episode: {max_time_s: 8.0}
  buffer_size: 1000
  learning_starts: 32
  batch_size: 16
  train_freq: 1
  gradient_steps: 1
  eval_freq: 0
  save_freq: 64
  seed: 0
"""


@pytest.mark.slow
def test_sac_resume_keeps_its_replay_buffer(tmp_path, monkeypatch):
    from leakgym_agents.speed import training

    config = tmp_path / "sac.yaml"
    config.write_text(TINY_SAC)
    out = tmp_path / "run"
    training.train_policy(config, out, progress=False)
    checkpoint = out / "rl_model_64_steps.zip"
    with np.load(out / "rl_model_64_steps.replay.npz", allow_pickle=False) as data:
        saved = data["observations"].copy()
    # 64 env-steps over 2 envs are 32 collection steps; SB3 stores a step's transition after
    # its callbacks run, so the checkpoint written at step 64 holds the first 31.
    assert saved.shape[0] == 31
    restored = {}
    real = training.load_replay

    def spy(buffer, path):
        real(buffer, path)
        restored["observations"] = buffer.observations[: buffer.pos].copy()

    monkeypatch.setattr(training, "load_replay", spy)
    training.train_policy(config, out, progress=False, resume=checkpoint)
    assert np.array_equal(restored["observations"], saved)


# -- optional extras: tensorboard present and absent -----------------------------------------
def _without_tensorboard(monkeypatch) -> None:
    """Make tensorboard look uninstalled: its imports fail and ``find_spec`` finds nothing."""
    import importlib.util
    import sys

    for name in ("tensorboard", "torch.utils.tensorboard"):
        monkeypatch.setitem(sys.modules, name, None)  # a None entry makes the import raise ImportError
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name.split(".")[0] == "tensorboard" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def _classifier_with_tensorboard(dataset, out: Path, progress: bool = False) -> Path:
    from leakgym_agents.detection.config import classifier_config
    from leakgym_agents.detection.train import train_classifier

    config = classifier_config(
        ROOT / "configs" / "classifier" / "tiny.yaml", {"training": {"epochs": 1}, "tensorboard": True}
    )
    train_classifier(config, dataset, out, progress=progress)
    return out


def _same_state(a: Path, b: Path) -> bool:
    left, right = read_checkpoint(a)["state_dict"], read_checkpoint(b)["state_dict"]
    return left.keys() == right.keys() and all(torch.equal(left[k], right[k]) for k in left)


def test_the_classifier_trains_the_same_without_tensorboard(classifier_run, dataset, tmp_path, monkeypatch, capsys):
    _without_tensorboard(monkeypatch)
    out = _classifier_with_tensorboard(dataset, tmp_path / "out", progress=True)
    assert "note: TensorBoard logging off: tensorboard is not installed" in capsys.readouterr().out
    assert not (out / "tensorboard").exists()
    assert _same_state(out / "last.pt", classifier_run / "last.pt")


def test_the_classifier_logs_to_tensorboard_when_present(classifier_run, dataset, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = _classifier_with_tensorboard(dataset, tmp_path / "out")
    events = EventAccumulator(os.fspath(out / "tensorboard"))
    events.Reload()
    assert {"epoch/train_loss", "epoch/learning_rate"} <= set(events.Tags()["scalars"])
    assert _same_state(out / "last.pt", classifier_run / "last.pt")


def _same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_policy_training_is_the_same_without_tensorboard(short_run, tmp_path, monkeypatch):
    _, final, _ = short_run
    _without_tensorboard(monkeypatch)
    out = tmp_path / "run"
    other = _train_short(out)
    assert json.loads((out / "run.json").read_text())["tensorboard"] is False
    assert not list(out.rglob("events.out.tfevents.*"))
    assert _same_weights(_weights(other), _weights(final))


@pytest.mark.slow
def test_policy_training_logs_to_tensorboard_when_present(short_run):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out, _, _ = short_run
    assert json.loads((out / "run.json").read_text())["tensorboard"] is True
    events = EventAccumulator(os.fspath(out))
    events.Reload()
    assert "eval/mean_reward" in events.Tags()["scalars"]


# -- 11. a resumed policy run -------------------------------------------------------------------
@pytest.mark.slow
def test_a_resumed_policy_run_is_reproducible(tmp_path):
    from leakgym_agents.speed.training import train_policy

    out = tmp_path / "run"
    _train_short(out, "n_timesteps=512", "save_freq=256")
    resumed = []
    for name in ("a", "b"):
        copy = tmp_path / name
        shutil.copytree(out, copy)
        resumed.append(_weights(train_policy(None, copy, progress=False, resume=copy / "rl_model_256_steps.zip")))
    assert _same_weights(*resumed)


# -- the guarantees table ---------------------------------------------------------------------
def test_the_guarantees_table_lists_every_test_here_and_nothing_else():
    docs = (ROOT / "docs" / "reliability.md").read_text(encoding="utf-8")
    table = docs.split("## Guarantees and the tests that back them", 1)[1]
    listed = dict(re.findall(r"`(test_\w+)`( \(slow\))?", table))
    tests = {name: value for name, value in globals().items() if name.startswith("test_") and callable(value)}
    assert set(listed) - set(tests) == set(), "listed in docs/reliability.md but not defined here"
    assert set(tests) - set(listed) == set(), "defined here but not listed in docs/reliability.md"
    slow = {name for name, test in tests.items() if any(m.name == "slow" for m in getattr(test, "pytestmark", []))}
    assert {name for name, mark in listed.items() if mark} == slow, "'(slow)' must follow each slow test's name"
