"""Window datasets: labels against the simulator, determinism, chunked writing, the manifest,
interrupted runs and strict configs."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from leakgym.datasets.generate import FIELDS, generate_dataset, simulate_batch
from leakgym.datasets.config import KIND_NAMES, dataset_config
from leakgym.datasets.storage import DatasetError, load_dataset, verify_dataset
from leakgym.datasets.storage import NpyAppender
from leakgym.config.files import load_yaml
from leakgym.physics.contact import FEATURE_LEAK
from leakgym.scenario import Scenario, feature_row
from leakgym.simulator import BatchSimulator
from leakgym.config.checks import ConfigError

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "dataset" / "tiny.yaml"
LEAK, CLEAN, JOINT, DEPOSIT, SPEED_CHANGE = range(5)


def tiny(splits=None, **overrides):
    """The tiny config, with its splits replaced by ``splits`` if given."""
    data = load_yaml(TINY)
    if splits is not None:
        data["splits"] = splits
    return dataset_config(data, **overrides)


def small_config():
    return tiny({"train": 120, "val": 40})


def file_digests(directory: Path) -> dict[str, str]:
    return {
        p.relative_to(directory).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


CONSTANT = {"constant": 1.0, "jitter": 0.0, "accelerate": 0.0, "stop": 0.0, "reversal": 0.0}


@pytest.fixture(scope="module")
def batch():
    # No leaks at joints here (each trace holds one feature): test_leaks_at_joints_... covers them.
    config = dataset_config(TINY, sampling={"profiles": CONSTANT, "leaks_at_joints": False})
    params, sampling = config.split_params("train")
    return config, params, simulate_batch(params, sampling, config, 96, np.random.default_rng(3))


def test_labels_match_the_simulators_truth(batch):
    config, params, data = batch
    kind, n = data["kind"], data["kind"].size
    assert set(np.unique(kind)) == set(range(len(KIND_NAMES)))  # every kind drawn
    trace = config.trace_samples("train")
    assert data["forces"].shape == (n, trace, 2) and data["speed"].shape == (n, trace)
    leak_fz, other_fz = np.abs(data["truth"][..., 0]), np.abs(data["truth"][..., 1])
    has_feature = np.isin(kind, (LEAK, JOINT, DEPOSIT))
    # The event sample is where the simulator's own position passes the feature.
    nearest = np.argmin(np.abs(data["position"] - data["feature_position"][:, None]), axis=1)
    np.testing.assert_array_equal(data["event_sample"][has_feature], nearest[has_feature])
    assert np.all(data["event_sample"][~has_feature] == -1)
    step = params.timing.samples_per_control_step
    assert np.all(data["event_sample"][has_feature] >= config.window_samples - step)
    assert np.all(data["event_sample"][has_feature] < config.window_samples)
    # Leak traces: the leak force is present and peaks at the label; nothing else pushes.
    leak = kind == LEAK
    np.testing.assert_array_equal(data["leak"], leak)
    np.testing.assert_allclose(data["fz_peak"][leak], leak_fz[leak].max(axis=1), rtol=1e-6)
    assert np.all(data["fz_peak"][leak] > 0) and np.all(other_fz[leak] == 0)
    bumps = np.isin(kind, (JOINT, DEPOSIT))
    assert np.all(data["other_fz_peak"][bumps] > 0) and np.all(leak_fz[bumps] == 0)
    quiet = np.isin(kind, (CLEAN, SPEED_CHANGE))
    assert np.all(leak_fz[quiet] == 0) and np.all(other_fz[quiet] == 0)
    # Leak parameters within the scenario ranges; NaN where there is no leak.
    sc = params.scenario
    d_mm = data["diameter"][leak] * 1e3
    assert np.all((d_mm >= sc.leak_diameter_mm_range[0] * 0.999) & (d_mm <= sc.leak_diameter_mm_range[1] * 1.001))
    p_bar = data["pressure"] / 1e5
    assert np.all((p_bar >= sc.pressure_bar_range[0] * 0.999) & (p_bar <= sc.pressure_bar_range[1] * 1.001))
    assert np.all((data["phi"][leak] >= 0) & (data["phi"][leak] < 2 * np.pi))
    assert np.all(np.isnan(data["phi"][~leak])) and np.all(np.isnan(data["diameter"][~leak]))
    # Speeds: constant (and of the labelled direction) except for the speed changes.
    speed = data["speed"]
    constant = kind != SPEED_CHANGE
    np.testing.assert_allclose(speed[constant], speed[constant][:, :1].repeat(trace, axis=1), atol=1e-6)
    assert np.all(np.sign(speed[:, 0]) == data["direction"])
    assert np.all(np.ptp(speed[kind == SPEED_CHANGE], axis=1) > 1e-3)
    lo, hi = config.split_params("train")[1].speed_range
    assert np.all((np.abs(speed[constant][:, 0]) >= lo - 1e-6) & (np.abs(speed[constant][:, 0]) <= hi + 1e-6))


def test_leak_traces_are_reproduced_from_their_labels():
    """Noise off and a nominal drum: re-simulating a leak from the stored labels alone (angle,
    diameter, pressure, speed, event sample) with a fresh BatchSimulator gives the trace."""
    # v0 physics: the reference below loads plain scenarios (no per-section v1 friction and seal)
    config = dataset_config(
        TINY,
        env_version="v0",
        simulator={
            "noise": {"sensor_white": False, "roughness": False, "vibration": False, "drift": False},
            "scenario": {"drum_variation": 0.0},
        },
        sampling={"leak_fraction": 1.0, "profiles": CONSTANT},
    )
    params, sampling = config.split_params("train")
    data = simulate_batch(params, sampling, config, 6, np.random.default_rng(11))
    trace, pre = config.trace_samples("train"), 400
    band, approach = params.contact.band_length, params.contact.approach_length
    sim = BatchSimulator(params, 6, samples_per_step=pre + trace)
    start = 1.0
    for i in range(6):
        v = float(data["speed"][i, 0])
        # Where a robot started at `start` is at sample pre + event (positions after each sample).
        x = start + v * (pre + int(data["event_sample"][i]) + 1) / params.timing.sample_rate_hz
        row = feature_row(
            FEATURE_LEAK,
            x,
            float(data["phi"][i]),
            float(data["diameter"][i]),
            float(data["pressure"][i]),
            band,
            approach,
        )
        sim.load(
            i,
            Scenario(row[None], np.zeros(0), float(data["pressure"][i]), params.drum.lumped(), 0, 0.0, 9.0),
            position=start,
            speed=v,
        )
    out = sim.step(data["speed"][:, 0] / params.robot.max_speed)
    forces = out.forces[:, pre:]
    reference = np.abs(out.truth[:, pre:, 0]).max(axis=1)
    # Sub-sample placement differs by at most half a sample: the peaks agree to a few percent.
    np.testing.assert_allclose(data["fz_peak"], reference, rtol=0.05)
    for i in range(6):
        a, b = data["forces"][i].ravel(), forces[i].ravel()
        assert np.corrcoef(a, b)[0, 1] > 0.99
        assert np.abs(a - b).max() < 0.1 * np.abs(b).max()


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path):
    config = small_config()
    generate_dataset(config, tmp_path / "a", seed=5, progress=False)
    generate_dataset(config, tmp_path / "b", seed=5, progress=False)
    generate_dataset(config, tmp_path / "c", seed=6, progress=False)
    a, b, c = (file_digests(tmp_path / name) for name in "abc")
    assert a == b and "manifest.json" in a and len(a) == 1 + 2 * len(FIELDS)
    assert a["train/forces.npy"] != c["train/forces.npy"]
    # A split's bytes do not depend on which other splits the dataset has.
    generate_dataset(tiny({"val": 40}), tmp_path / "d", seed=5, progress=False)
    assert file_digests(tmp_path / "d")["val/forces.npy"] == a["val/forces.npy"]


def test_chunks_are_appended_and_the_files_load_memory_mapped(tmp_path):
    config = tiny({"train": 100}, batch_size=32)
    seen = []
    generate_dataset(config, tmp_path / "d", seed=1, progress=False, callback=lambda *a: seen.append(a))
    assert seen == [("train", 32, 100), ("train", 64, 100), ("train", 96, 100), ("train", 100, 100)]
    ds = load_dataset(tmp_path / "d", verify=True)
    split = ds.split("train")
    assert isinstance(split["forces"], np.memmap) and len(split) == 100
    manifest = ds.manifest
    assert manifest["seed"] == 1 and manifest["fields"]["forces"]["unit"] == "N"
    assert manifest["splits"]["train"]["kind_counts"] == {
        name: int(np.sum(split["kind"] == k)) for k, name in enumerate(KIND_NAMES)
    }
    # A call window is the trace slice the environment would pass.
    rows, calls = np.array([3, 7]), np.array([0, 2])
    forces, speed = split.windows(rows, calls)
    s, w = split.stride, split.window_samples
    np.testing.assert_array_equal(forces[1], split["forces"][7, 2 * s : 2 * s + w])
    np.testing.assert_array_equal(speed[0], split["speed"][3, :w])
    lag = split.call_lag(2)
    events = np.asarray(split["event_sample"])
    assert np.all(lag[events >= 0] == events[events >= 0] - 2 * s) and np.all(lag[events < 0] == -1)


def test_npy_appender_writes_what_numpy_reads(tmp_path):
    rng = np.random.default_rng(0)
    chunks = [rng.standard_normal((n, 3, 2)).astype(np.float32) for n in (4, 1, 5)]
    writer = NpyAppender(tmp_path / "x.npy", np.float32, (10, 3, 2))
    for chunk in chunks:
        writer.append(chunk)
    digest = writer.close()
    loaded = np.load(tmp_path / "x.npy", allow_pickle=False)
    np.testing.assert_array_equal(loaded, np.concatenate(chunks))
    assert digest == hashlib.sha256((tmp_path / "x.npy").read_bytes()).hexdigest()
    short = NpyAppender(tmp_path / "y.npy", np.float32, (10, 3, 2))
    short.append(chunks[0])
    with pytest.raises(ValueError, match="4 rows written, 10 expected"):
        short.close()


def test_checksums_catch_a_changed_or_missing_file(tmp_path):
    generate_dataset(small_config(), tmp_path / "d", seed=0, progress=False)
    verify_dataset(tmp_path / "d")
    target = tmp_path / "d" / "val" / "phi.npy"
    data = bytearray(target.read_bytes())
    data[-1] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"val/phi\.npy.*fails its checksum"):
        verify_dataset(tmp_path / "d")
    target.unlink()
    with pytest.raises(DatasetError, match=r"phi\.npy.*missing"):
        verify_dataset(tmp_path / "d")


def test_an_interrupted_run_leaves_nothing_that_looks_complete(tmp_path):
    config = tiny({"train": 100, "val": 40}, batch_size=32)

    def interrupt(split, written, total):
        if written >= 64:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate_dataset(config, tmp_path / "d", seed=0, progress=False, callback=interrupt)
    assert list(tmp_path.iterdir()) == []
    # Replacing an existing dataset: a failed run keeps the old one intact.
    generate_dataset(small_config(), tmp_path / "d", seed=0, progress=False)
    before = file_digests(tmp_path / "d")
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(config, tmp_path / "d", seed=9, progress=False, overwrite=True, callback=interrupt)
    assert file_digests(tmp_path / "d") == before and [p.name for p in tmp_path.iterdir()] == ["d"]
    with pytest.raises(FileExistsError, match="--overwrite"):
        generate_dataset(small_config(), tmp_path / "d", seed=0, progress=False)
    # A directory without a manifest is not a dataset.
    (tmp_path / "e").mkdir()
    with pytest.raises(DatasetError, match="no manifest.json"):
        load_dataset(tmp_path / "e")


@pytest.mark.parametrize(
    "override, message",
    [
        ({"sampling": {"leak_fraction": 1.5}}, r"leak_fraction must be in \[0, 1\]"),
        ({"sampling": {"leak_fractoin": 0.5}}, r"unknown key\(s\) sampling\.leak_fractoin"),
        ({"window_samples": "128"}, r"window_samples must be an integer"),
        ({"simulator": {"noize": {}}}, r"simulator\.noize"),
        ({"splits": {"test": {"traces": 10, "sampling": {"speed_range": [0.5, 2.0]}}}}, r"exceeds robot\.max_speed"),
        (
            {"splits": {"test": {"traces": 10, "simulator": {"noise": {"sensor_noise_std": -1.0}}}}},
            r"split 'test'.*sensor_noise_std must be >= 0",
        ),
        ({"splits": {"test": {"tracs": 10}}}, r"splits\.test\.traces is required"),
    ],
)
def test_bad_config_names_the_field(override, message):
    with pytest.raises(ConfigError, match=message):
        dataset_config(TINY, **override)


def test_split_settings_override_the_common_ones():
    config = dataset_config(TINY)
    ood, _ = config.split_params("ood")
    base, _ = config.split_params("train")
    assert ood.noise.sensor_noise_std == pytest.approx(2.0 * base.noise.sensor_noise_std)
    assert ood.scenario.drum_variation == 0.12 and base.scenario.drum_variation == 0.03
    ideal, sampling = config.split_params("ideal")
    assert ideal.noise.sensor_white and not (ideal.noise.roughness or ideal.noise.vibration or ideal.noise.drift)
    assert sampling.kind_probabilities[0] == 1.0
    # The manifest's config rebuilds the same config.
    assert dataset_config(json.loads(json.dumps(config.to_dict()))) == config
    assert dataclasses.replace(config) == config


POLICY = {"constant": 0.0, "jitter": 1.0, "accelerate": 1.0, "stop": 1.0, "reversal": 1.0}


def test_speed_profiles_follow_the_drive_and_place_the_features():
    """Policy-like profiles: the NumPy speed loop that places the features reproduces the
    simulator's kinematics, each family's commands have its shape, and every feature is
    passed where the simulator's own position says, at speed."""
    from leakgym.datasets.generate import START_POSITION
    from leakgym.datasets.profiles import (
        PROFILE_ACCELERATE,
        PROFILE_JITTER,
        PROFILE_NAMES,
        PROFILE_REVERSAL,
        PROFILE_STOP,
        kinematics,
    )

    config = dataset_config(TINY, sampling={"profiles": POLICY})
    params, sampling = config.split_params("train")
    data = simulate_batch(params, sampling, config, 120, np.random.default_rng(5))
    profile, commands, pre = data["profile"], data["commands"], data["preroll"]
    assert set(np.unique(profile)) == set(range(1, len(PROFILE_NAMES)))
    t, r = params.timing, params.robot
    pos, vel = kinematics(
        START_POSITION,
        data["start_speed"],
        commands,
        t.samples_per_control_step,
        t.substeps_per_sample,
        t.substep_s,
        r.speed_time_constant_s,
        r.max_acceleration,
    )
    np.testing.assert_allclose(pos[:, pre:], data["position"], atol=1e-9)
    np.testing.assert_allclose(vel[:, pre:], data["speed"], atol=1e-6)
    # The drive's limit holds, and the accelerations reach it.
    accel = np.diff(data["speed"], axis=1) * t.sample_rate_hz
    assert np.abs(accel).max() <= r.max_acceleration * (1 + 1e-4)
    assert np.abs(accel[profile == PROFILE_ACCELERATE]).max() > 0.99 * r.max_acceleration
    assert np.all(np.abs(commands) <= r.max_speed)
    v0 = data["start_speed"][:, None]
    jitter = profile == PROFILE_JITTER
    assert np.all(np.abs(commands[jitter] - v0[jitter]).max(axis=1) > 0)
    stop = (profile == PROFILE_STOP) & (data["kind"] != SPEED_CHANGE)
    zeros = commands[stop] == 0
    assert np.all(zeros.any(axis=1)) and np.all(zeros.sum(axis=1) <= sampling.profiles.stop_steps[1])
    assert np.all(np.where(zeros, v0[stop], commands[stop]) == v0[stop])  # back to v_0 after the stop
    rev = (profile == PROFILE_REVERSAL) & (data["kind"] != SPEED_CHANGE)
    assert np.all(np.sign(commands[rev][:, -1]) == -np.sign(v0[rev][:, 0]))
    has_feature = data["event_sample"] >= 0
    nearest = np.argmin(np.abs(data["position"] - data["feature_position"][:, None]), axis=1)
    np.testing.assert_array_equal(data["event_sample"][has_feature], nearest[has_feature])
    gap = np.abs(
        data["position"][has_feature, data["event_sample"][has_feature]] - data["feature_position"][has_feature]
    )
    assert gap.max() < 1.5e-3  # within a sample's travel at the fastest speed
    leak = data["leak"]
    at_event = np.abs(data["speed"][leak, data["event_sample"][leak]])
    assert np.all(at_event >= 0.5 * sampling.speed_range[0]) and np.all(data["fz_peak"][leak] > 0)


def test_jitter_holds_each_value_for_its_steps():
    from leakgym.datasets.profiles import SpeedProfileParams, command_schedule, draw_profiles

    params = SpeedProfileParams(constant=0.0, jitter=1.0, jitter_hold_steps=(3, 3), jitter_std=(0.1, 0.1))
    draw = draw_profiles(params, (0.5, 0.5), 200, 40, np.random.default_rng(0))
    commands = command_schedule(draw, np.full(200, 0.5), 40, 10, 1.3)
    changes = np.diff(commands, axis=1) != 0
    for row, phase in zip(changes, np.floor(draw["jitter_phase"] * 3).astype(int)):
        steps = np.flatnonzero(row) + 1  # first step of each new value
        assert np.all((steps + phase) % 3 == 0)
    assert abs(np.std(commands - 0.5) - 0.1) < 0.01


def test_env_version_sets_the_simulator_under_the_datasets_own_sections(monkeypatch):
    import leakgym.envs.config as env_config

    overlay = {"noise": {"sensor_noise_std": 0.05, "drift": False}}
    monkeypatch.setattr(env_config, "version_overrides", lambda version: overlay if version == "v1" else {})
    config = dataset_config(TINY, env_version="v1", simulator={"noise": {"sensor_noise_std": 0.02}})
    params = config.simulator_params("train")
    assert params.noise.sensor_noise_std == 0.02 and params.noise.drift is False
    base = dataset_config(TINY, env_version="v0").simulator_params("train")
    assert base.noise.drift is True and config.to_dict()["env_version"] == "v1"
    with pytest.raises(ConfigError, match="env_version"):
        dataset_config(TINY, env_version="v9")


def test_leaks_at_joints_take_the_env_share_and_leave_the_other_traces_as_they_were():
    """``sampling.leaks_at_joints`` puts scenario.leak_at_joint_fraction of the leaks on a joint's
    bead (within half its length, and the bead shows in the truth's other-feature force);
    every other trace is byte-identical to the data without it (the extra draws come last)."""
    config = dataset_config(TINY, sampling={"profiles": CONSTANT, "leaks_at_joints": True})
    params, sampling = config.split_params("train")
    assert sampling.leaks_at_joints and params.scenario.leak_at_joint_fraction == pytest.approx(0.3)
    n = 600
    on = simulate_batch(params, sampling, config, n, np.random.default_rng(11))
    off = simulate_batch(
        params, dataclasses.replace(sampling, leaks_at_joints=False), config, n, np.random.default_rng(11)
    )
    leak = on["leak"]
    at = np.isfinite(on["joint_position"])
    assert not np.any(at & ~leak) and np.all(np.isnan(off["joint_position"]))
    share = at[leak].mean()
    sd = math.sqrt(0.3 * 0.7 / leak.sum())
    assert abs(share - 0.3) < 4 * sd, (share, leak.sum())
    # Within the joint zone: the leak sits within half the bead's length of the joint's centre.
    gap = np.abs(on["joint_position"][at] - on["feature_position"][at])
    assert np.all(gap <= 0.5 * on["confounder_size"][at] + 1e-12)
    assert np.all(np.isnan(on["confounder_size"][leak & ~at]))
    # The bead is simulated: the truth's joint/deposit force is nonzero only where it is.
    assert np.all(on["other_fz_peak"][at] > 0) and np.all(off["other_fz_peak"][leak] == 0)
    same = ~at
    for name in FIELDS:
        a, b = on[name][same], off[name][same]
        assert np.array_equal(a, b, equal_nan=True), name
    # The leak itself is unchanged; only the bead's force is added to its traces.
    assert np.array_equal(on["fz_peak"][at], off["fz_peak"][at])
    assert not np.array_equal(on["forces"][at], off["forces"][at])


def _randomised_and_plain(tmp_path, randomisation: dict):
    """A 3-batch train split with ``randomisation`` and the same split without: (config,
    plain split, randomised split, its manifest entry), after checking the labels agree."""
    plain = tiny({"train": 120}, batch_size=40)
    randomised = tiny({"train": {"traces": 120, **randomisation}}, batch_size=40)
    generate_dataset(plain, tmp_path / "plain", seed=5, progress=False)
    generate_dataset(randomised, tmp_path / "rand", seed=5, progress=False)
    a, b = load_dataset(tmp_path / "plain").split("train"), load_dataset(tmp_path / "rand").split("train")
    for name in ("kind", "phi", "diameter", "speed", "pressure"):  # (fz_peak feels the roughness)
        np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]))
    return randomised, a, b, json.loads((tmp_path / "rand" / "manifest.json").read_text())["splits"]["train"]


def _assert_second_batch_is(tmp_path, plain, randomised, fixed_spec: dict) -> None:
    """The randomised split's second batch has the forces of a split fixed at its setting."""
    generate_dataset(
        tiny({"train": {"traces": 120, **fixed_spec}}, batch_size=40), tmp_path / "fixed", seed=5, progress=False
    )
    fixed = load_dataset(tmp_path / "fixed").split("train")
    rows = slice(40, 80)
    np.testing.assert_array_equal(np.asarray(fixed["forces"][rows]), np.asarray(randomised["forces"][rows]))
    assert not np.array_equal(np.asarray(plain["forces"][rows]), np.asarray(randomised["forces"][rows]))


def test_noise_scale_range_scales_each_batch_and_keeps_the_draws(tmp_path):
    # Batches of 40 traces: three batches, three noise factors; the draws (labels) stay those of
    # the split without randomisation, and a batch's forces equal those of a fixed-scale split.
    randomised, a, b, manifest = _randomised_and_plain(tmp_path, {"noise_scale_range": [0.5, 2.0]})
    scales = manifest["batch_noise_scales"]
    assert len(scales) == 3 and all(0.5 <= s <= 2.0 for s in scales) and len(set(scales)) == 3
    _assert_second_batch_is(tmp_path, a, b, {"noise_scale": scales[1]})
    # The manifest's config rebuilds the same config; both settings at once are refused.
    assert dataset_config(json.loads(json.dumps(randomised.to_dict()))) == randomised
    with pytest.raises(ConfigError, match="noise_scale_range"):
        tiny({"train": {"traces": 10, "noise_scale": 2.0, "noise_scale_range": [0.5, 2.0]}})
    with pytest.raises(ConfigError, match="noise_scale_range"):
        tiny({"train": {"traces": 10, "noise_scale_range": [2.0, 0.5]}})


def test_drum_variation_range_draws_each_batch_its_spread_and_keeps_the_draws(tmp_path):
    # As the noise factor: per-batch spreads on a stream of their own; a batch equals a split
    # whose scenario has that batch's spread, and the labels are those of the plain split.
    randomised, a, b, manifest = _randomised_and_plain(tmp_path, {"drum_variation_range": [0.01, 0.2]})
    spreads = manifest["batch_drum_variations"]
    assert "batch_noise_scales" not in manifest
    assert len(spreads) == 3 and all(0.01 <= s <= 0.2 for s in spreads) and len(set(spreads)) == 3
    _assert_second_batch_is(tmp_path, a, b, {"simulator": {"scenario": {"drum_variation": spreads[1]}}})
    assert dataset_config(json.loads(json.dumps(randomised.to_dict()))) == randomised
    with pytest.raises(ConfigError, match="drum_variation_range"):
        tiny({"train": {"traces": 10, "drum_variation_range": [0.1, 0.9]}})
    with pytest.raises(ConfigError, match="drum_variation_range"):
        tiny({"train": {"traces": 10, "drum_variation_range": [0.2, 0.1]}})
