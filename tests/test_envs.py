"""The single env, the native vector env and their equivalence, seeding, pickling and errors."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import SMALL, EnergyDetector
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import leakgym
from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.config.checks import ConfigError

ENV_ID = "leakgym/PaperInspection-v0"


def random_actions(seed: int, steps: int, n: int) -> np.ndarray:
    """Speed commands that mostly go forward, sometimes reverse, so episodes both terminate
    and truncate."""
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(0.55, 0.6, size=(steps, n, 1)), -1.0, 1.0).astype(np.float32)


def test_checkers_pass_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ENV_ID)  # default config and the default matched-filter detector
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.slow
def test_registration_with_module_prefix_in_fresh_interpreter():
    code = (
        "import gymnasium as gym; env = gym.make('leakgym:leakgym/PaperInspection-v0', "
        "detector=None); obs, _ = env.reset(seed=0); print(obs.shape[0])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) == env_observation_size()


def env_observation_size() -> int:
    return PipeInspectionEnv().observation_space.shape[0]


def test_spec_kwargs_are_json_and_make_vec_defaults_to_native():
    spec = gym.spec(ENV_ID)
    json.dumps(spec.kwargs)
    assert spec.vector_entry_point == "leakgym.envs.vector:PipeInspectionVectorEnv"
    venv = gym.make_vec(ENV_ID, num_envs=3, **SMALL)
    assert isinstance(venv.unwrapped, PipeInspectionVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_single_env_types_and_fresh_outputs(small_kwargs):
    env = PipeInspectionEnv(**small_kwargs)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs2, reward, terminated, truncated, info2 = env.step(np.array([0.5], dtype=np.float32))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert obs2 is not obs and not np.shares_memory(obs, obs2)
    snapshot = obs2.copy()
    obs2[:] = 123.0  # the caller may scribble on what it got ...
    obs3, *_, info3 = env.step(np.array([0.5], dtype=np.float32))
    assert not np.shares_memory(obs2, obs3) and info3 is not info2
    env2 = PipeInspectionEnv(**small_kwargs)
    env2.reset(seed=3)
    again, *_ = env2.step(np.array([0.5], dtype=np.float32))
    np.testing.assert_array_equal(again, snapshot)  # ... without changing the env's state
    for key in ("reward_time", "reward_found", "reward_false_alarm", "reward_missed"):
        assert type(info2[key]) is float


def play(env, seed: int, actions: np.ndarray):
    obs, _ = env.reset(seed=seed)
    record = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        record.append(np.concatenate([obs, [reward, terminated, truncated]]))
        if terminated or truncated:
            break
    return np.stack(record[1:])


def test_same_seed_same_episode_and_different_seeds_diverge(small_kwargs):
    actions = random_actions(0, 150, 1)[:, 0]
    a = play(PipeInspectionEnv(**small_kwargs), 11, actions)
    b = play(PipeInspectionEnv(**small_kwargs), 11, actions)
    c = play(PipeInspectionEnv(**small_kwargs), 12, actions)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[: len(c)], c[: len(a)])


def test_every_reset_draws_a_new_scenario(small_kwargs):
    env = PipeInspectionEnv(**small_kwargs)
    env.reset(seed=5)
    first = env.core.sim.features.copy()
    env.reset()
    assert not np.array_equal(first, env.core.sim.features)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_vector_env_matches_sync_vector_env_of_single_envs(mode):
    n, steps = 4, 420
    kwargs = {**SMALL, "detector": EnergyDetector()}
    native = PipeInspectionVectorEnv(n, autoreset_mode=mode, **kwargs)
    reference = SyncVectorEnv([lambda: PipeInspectionEnv(**kwargs) for _ in range(n)], autoreset_mode=mode)
    obs_n, _ = native.reset(seed=100)
    obs_r, _ = reference.reset(seed=100)
    np.testing.assert_array_equal(obs_n, obs_r)
    actions = random_actions(1, steps, n)
    ends = 0
    seen_terminated = seen_truncated = False
    for a in actions:
        out_n = native.step(a)
        out_r = reference.step(a)
        for x, y in zip(out_n[:4], out_r[:4]):
            np.testing.assert_array_equal(x, y)
        info_n, info_r = out_n[4], out_r[4]
        for key in ("reward_found", "reward_false_alarm", "reward_missed", "leaks_found"):
            mask = info_r.get(f"_{key}", np.zeros(n, bool))
            np.testing.assert_array_equal(info_n[f"_{key}"], mask)
            np.testing.assert_array_equal(info_n[key][mask], info_r[key][mask])
        done = out_n[2] | out_n[3]
        ends += int(done.sum())
        seen_terminated |= bool(out_n[2].any())
        seen_truncated |= bool(out_n[3].any())
        if mode == AutoresetMode.SAME_STEP and done.any():
            for i in np.flatnonzero(done):
                np.testing.assert_array_equal(info_n["final_obs"][i], info_r["final_obs"][i])
                assert info_n["final_info"]["reward_missed"][i] == info_r["final_info"]["reward_missed"][i]
        if mode == AutoresetMode.DISABLED and done.any():
            native.reset(options={"reset_mask": done.copy()})
            reference.reset(options={"reset_mask": done.copy()})
    assert ends >= n  # every sub-env finished at least one episode, so autoreset was exercised
    # Both kinds of ending happened across the run.
    assert native.core.sim.time.max() > 0
    assert seen_terminated and seen_truncated


def test_vector_subenvs_differ_and_terminated_truncated_are_separate():
    venv = PipeInspectionVectorEnv(6, **{**SMALL, "episode": {"max_time_s": 5.0}}, detector=EnergyDetector())
    venv.reset(seed=0)
    assert len({venv.core.sim.features[i].tobytes() for i in range(6)}) == 6
    commands = np.array([[1.0], [1.0], [1.0], [0.05], [0.05], [-0.3]], dtype=np.float32)
    seen_term = seen_trunc = False
    for _ in range(300):
        _, _, terminated, truncated, _ = venv.step(commands)
        assert not np.any(terminated & truncated)
        seen_term |= bool(terminated[:3].any())
        seen_trunc |= bool(truncated[3:].any())
    assert seen_term and seen_trunc


def test_vector_env_returns_fresh_arrays():
    venv = PipeInspectionVectorEnv(3, **SMALL, detector=EnergyDetector())
    obs0, _ = venv.reset(seed=1)
    out1 = venv.step(np.full((3, 1), 0.5, dtype=np.float32))
    keep = [x.copy() for x in out1[:4]]
    out2 = venv.step(np.full((3, 1), 0.5, dtype=np.float32))
    for x, y in zip(out1[:4], out2[:4]):
        assert not np.shares_memory(x, y)
    for x, k in zip(out1[:4], keep):
        np.testing.assert_array_equal(x, k)
    assert not np.shares_memory(obs0, out1[0])


def test_pickle_round_trip_continues_identically(small_kwargs):
    env = PipeInspectionEnv(**small_kwargs)
    env.reset(seed=9)
    for _ in range(30):
        env.step(np.array([0.6], dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(40):
        a = env.step(np.array([0.4], dtype=np.float32))
        b = clone.step(np.array([0.4], dtype=np.float32))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
    venv = PipeInspectionVectorEnv(2, **SMALL)  # default detector pickles too
    venv.reset(seed=0)
    venv.step(np.full((2, 1), 0.5, dtype=np.float32))
    venv_clone = pickle.loads(pickle.dumps(venv))
    for a in random_actions(3, 40, 2):
        out, out_clone = venv.step(a), venv_clone.step(a)
        for x, y in zip(out[:4], out_clone[:4]):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(out[4]["detector_score"], out_clone[4]["detector_score"])


def test_reversing_flips_the_friction_torque():
    env = PipeInspectionEnv(
        noise={"sensor_white": False, "roughness": False, "vibration": False, "drift": False},
        sensor={"fsr_effects": False},
        detector=EnergyDetector(),
        scenario={
            "section_length": 4.0,
            "joint_spacing": 2.0,
            "start_margin": 0.5,
            "leak_count_range": [1, 1],
            "deposits": False,
            "joints": False,
        },
    )
    env.reset(seed=2)
    leak = env.core.leak_position[0, 0]
    forward = []
    while env.core.sim.position[0] < leak + 0.3:
        env.step(np.array([0.3], dtype=np.float32))
        forward.append(env.core.forces[0, -20:].copy())
    backward = []
    while env.core.sim.position[0] > leak - 0.3:
        env.step(np.array([-0.3], dtype=np.float32))
        backward.append(env.core.forces[0, -20:].copy())
    f, b = np.concatenate(forward), np.concatenate(backward)
    peak_f, peak_b = f[np.abs(f).sum(axis=1).argmax()], b[np.abs(b).sum(axis=1).argmax()]
    assert np.abs(peak_f).max() > 0.01
    assert np.all(np.sign(peak_f) == -np.sign(peak_b))
    assert env.core.reversals[0] >= 1


def test_render_rgb_array(small_kwargs):
    env = PipeInspectionEnv(render_mode="rgb_array", **small_kwargs)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([0.5], dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # something was drawn
    assert PipeInspectionEnv(**small_kwargs).render() is None


class TestBadInput:
    def test_step_before_reset(self, small_kwargs):
        with pytest.raises(RuntimeError, match="before reset"):
            PipeInspectionEnv(**small_kwargs).step(np.array([0.5], dtype=np.float32))

    @pytest.mark.parametrize("action", [np.array([0.1, 0.2]), np.zeros((2, 2)), np.array([np.nan]), np.array([np.inf])])
    def test_bad_actions_are_refused(self, small_kwargs, action):
        env = PipeInspectionEnv(**small_kwargs)
        env.reset(seed=0)
        with pytest.raises(ValueError, match="action"):
            env.step(action)

    def test_out_of_range_actions_are_clipped(self, small_kwargs):
        a, b = PipeInspectionEnv(**small_kwargs), PipeInspectionEnv(**small_kwargs)
        a.reset(seed=0)
        b.reset(seed=0)
        np.testing.assert_array_equal(a.step(np.array([7.0]))[0], b.step(np.array([1.0]))[0])

    @pytest.mark.parametrize("seed", [1.5, "7", -1, True, [1]])
    def test_bad_seeds(self, small_kwargs, seed):
        with pytest.raises(TypeError, match="seed"):
            PipeInspectionEnv(**small_kwargs).reset(seed=seed)

    def test_bad_vector_seed(self):
        with pytest.raises(TypeError, match="seed"):
            PipeInspectionVectorEnv(2, **SMALL, detector=EnergyDetector()).reset(seed=[1, 2, 3])

    @pytest.mark.parametrize(
        "kwargs, field",
        [
            ({"noise": {"roughnes": True}}, "roughnes"),
            ({"reward": {"found_reward": "ten"}}, "found_reward"),
            ({"scenario": {"leak_count_range": [0, 2.5]}}, "leak_count_range"),
            ({"bogus": {}}, "bogus"),
            ({"drum": {"inertia_xx": -1.0}}, "inertia_xx"),
            ({"drum": {"inertia_yy": 0.0}}, "inertia_yy"),
            ({"drum": {"spring_stiffness": [1490.0, float("nan"), 1490.0, 1490.0]}}, "spring_stiffness"),
            ({"drum": {"spring_radii": [0.0175, 0.0175, -0.01, 0.0175]}}, "spring_radii"),
            ({"drum": {"sensor_angles_rad": [0.5, 0.5 + np.pi]}}, "sensor_angles_rad"),
            ({"scenario": {"pressure_bar_range": [1.0, float("inf")]}}, "pressure_bar_range"),
            ({"robot": {"max_speed": 0.0}}, "max_speed"),
            ({"timing": {"substep_s": 3e-4}}, "substep_s"),
        ],
    )
    def test_config_errors_name_the_field(self, kwargs, field):
        with pytest.raises(ConfigError, match=field):
            PipeInspectionEnv(detector=EnergyDetector(), **kwargs)

    def test_unobservable_angles_allowed_when_not_required(self):
        env = PipeInspectionEnv(
            detector=EnergyDetector(), drum={"sensor_angles_rad": [0.5, 0.5 + np.pi], "require_observable": False}
        )
        env.reset(seed=0)

    def test_yaml_config_file(self, tmp_path):
        path = tmp_path / "env.yaml"
        path.write_text("scenario:\n  section_length: 5.0\nreward:\n  found_reward: 3.0\n")
        env = PipeInspectionEnv(config=str(path), reward={"missed_penalty": 1.0}, detector=EnergyDetector())
        assert env.config.scenario.section_length == 5.0
        assert env.config.reward.found_reward == 3.0 and env.config.reward.missed_penalty == 1.0
        path.write_text("scenario:\n  section_lenght: 5.0\n")
        with pytest.raises(ConfigError, match="section_lenght"):
            PipeInspectionEnv(config=str(path), detector=EnergyDetector())

    def test_bad_detector(self):
        with pytest.raises(TypeError, match="score_windows"):
            PipeInspectionEnv(detector=object())


def expected_return(config, steps: int, dt: float, alarms, leak_position, leak_phi) -> tuple[float, int, int]:
    """The episode's return recomputed from the reward settings and the alarm log alone:
    each alarm is matched to the nearest leak not yet found within the match tolerance
    (found: reward plus the angle bonus), else a re-check if a found leak is that near (0),
    else a false alarm; each leak never found costs the miss penalty. Returns the return,
    the leaks found and the false alarms."""
    rew, tol = config.reward, config.episode.match_tolerance
    total = -rew.time_cost_per_s * dt * steps
    found = np.zeros(leak_position.size, dtype=bool)
    false_alarms = 0
    for position, phi in alarms:
        distance = np.abs(leak_position - position)
        open_near = np.flatnonzero(~found & (distance <= tol))
        if open_near.size:
            k = open_near[np.argmin(distance[open_near])]
            found[k] = True
            error = abs((phi - leak_phi[k] + np.pi) % (2.0 * np.pi) - np.pi) / np.radians(rew.phi_accuracy_scale_deg)
            total += rew.found_reward + rew.phi_accuracy_reward * np.exp(-(error**2))
        elif np.any(distance <= tol):
            pass  # a re-check of a found leak: neither rewarded nor penalised
        else:
            false_alarms += 1
            total -= rew.false_alarm_penalty
    total -= rew.missed_penalty * (leak_position.size - found.sum())
    return total, int(found.sum()), false_alarms


@pytest.mark.parametrize("seed", [4, 1])
def test_rewards_and_info_terms_add_up(seed):
    env = PipeInspectionEnv(**SMALL, detector=EnergyDetector())
    env.reset(seed=seed)
    total = 0.0
    steps = 0
    alarms = []
    while True:
        _, reward, terminated, truncated, info = env.step(np.array([0.4], dtype=np.float32))
        steps += 1
        parts = sum(info[k] for k in ("reward_time", "reward_found", "reward_false_alarm", "reward_missed"))
        assert reward == pytest.approx(parts, abs=1e-12)
        total += reward
        if info["alarm"]:
            alarms.append((info["alarm_position"], info["alarm_phi"]))
        if terminated or truncated:
            break
    assert info["episode_return"] == pytest.approx(total)
    assert info["leaks_found"] + info["missed"] == info["leaks_total"]
    # Against a return recomputed independently from the config and the alarms raised.
    count = int(env.core.leak_count[0])
    expected, found, false_alarms = expected_return(
        env.config, steps, env.core.dt, alarms, env.core.leak_position[0, :count], env.core.leak_phi[0, :count]
    )
    assert len(alarms) >= 2 and found >= 1 and false_alarms >= 1  # alarms fired, of both kinds
    assert total == pytest.approx(expected, abs=1e-9)
    assert (info["leaks_found"], info["false_alarms"], info["alarms"]) == (found, false_alarms, len(alarms))


def test_version_is_exposed():
    assert isinstance(leakgym.__version__, str)
    # One source: the installed distribution's metadata, which pyproject.toml sets.
    from importlib import metadata
    from pathlib import Path

    import tomllib

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    with open(pyproject, "rb") as handle:
        assert leakgym.__version__ == tomllib.load(handle)["project"]["version"] == "0.2.0"
    assert metadata.version("leakgym")  # installed (an editable install keeps its install-time version)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("env_id", leakgym.envs.ENV_IDS)
def test_registered_ids_build_their_version(env_id):
    from leakgym.envs.config import build_config
    from leakgym.envs.registry import env_info

    info = env_info(env_id)
    spec = gym.spec(env_id)
    assert spec.kwargs["version"] == info.version
    if info.deprecated:
        assert spec.entry_point == "leakgym.envs.registry:make_deprecated"
        assert spec.kwargs == {"version": info.version, "deprecated_id": env_id}
    else:
        assert spec.entry_point == "leakgym.envs.pipe_inspection:PipeInspectionEnv"
        assert spec.vector_entry_point == "leakgym.envs.vector:PipeInspectionVectorEnv"
        assert spec.kwargs == {"version": info.version}
    env = gym.make(env_id, detector=EnergyDetector())
    assert env.unwrapped.config == build_config(version=info.version)


def _overlay_differences(before: str, after: str):
    """Fields in which ``after`` differs from ``before``, and the keys of ``after``'s overlay."""
    import dataclasses
    from pathlib import Path

    import yaml

    from leakgym.envs.config import build_config

    overlay = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs" / "env" / f"{after}.yaml").read_text())
    old, new = build_config(version=before), build_config(version=after)

    def plain(value):
        return list(value) if isinstance(value, tuple) else value

    differing = set()
    for section in dataclasses.fields(old):
        a, b = getattr(old, section.name), getattr(new, section.name)
        if not dataclasses.is_dataclass(a):
            continue
        for f in dataclasses.fields(a):
            if plain(getattr(a, f.name)) != plain(getattr(b, f.name)):
                differing.add((section.name, f.name))
    listed = {(section, key) for section, block in overlay.items() for key in block}
    assert differing <= listed
    for section, key in listed:
        assert plain(getattr(getattr(new, section), key)) == overlay[section][key], (section, key)
    return differing


def test_v1_differs_from_v0_exactly_as_its_overlay_says():
    """v1 = the v0 defaults + configs/env/v1.yaml: every key of the overlay takes its value
    in v1, and no field outside the overlay differs."""
    differing = _overlay_differences("v0", "v1")
    # The documented switches of v1 (docs/physics.md, "The v1 physical envelope"; the task changes).
    assert {
        ("contact", "friction_model"),
        ("contact", "end_stop"),
        ("sensor", "hysteresis"),
        ("noise", "roughness_model"),
        ("reward", "miss_timing"),
        ("episode", "decision_period_s"),
        ("observation", "mode"),
    } <= differing


def test_v2_differs_from_v1_exactly_as_its_overlay_says():
    """v2 = v1 + configs/env/v2.yaml, which only makes batches invariant (the physics and the
    task stay v1's)."""
    assert _overlay_differences("v1", "v2") == {("episode", "batch_invariant")}


def test_v3_differs_from_v2_only_in_its_normal_generator():
    """v3 = v2 + configs/env/v3.yaml: the ziggurat normals, nothing else."""
    assert _overlay_differences("v2", "v3") == {("noise", "normal_generator")}


def test_v4_differs_from_v3_only_in_its_kernel_layout():
    """v4 = v3 + configs/env/v4.yaml: the robots-innermost kernel, nothing else."""
    assert _overlay_differences("v3", "v4") == {("timing", "kernel_layout")}
