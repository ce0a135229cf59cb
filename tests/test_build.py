"""The env shells' one builder: argument checks, and the same parts in all three shells."""

from __future__ import annotations

import numpy as np
import pytest

from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.envs.build import build_env_parts
from leakgym.sb3 import PipeInspectionSB3VecEnv

from conftest import SMALL, EnergyDetector


@pytest.mark.parametrize("num_envs", [0, -1, 1.5, True, "2"])
def test_builder_refuses_bad_num_envs_naming_it(num_envs):
    with pytest.raises(ValueError, match=f"num_envs must be a positive int, got {num_envs!r}"):
        build_env_parts(num_envs, **SMALL, detector=EnergyDetector())


@pytest.mark.parametrize("shell", [PipeInspectionEnv, PipeInspectionVectorEnv, PipeInspectionSB3VecEnv])
def test_every_shell_refuses_an_unknown_render_mode(shell):
    with pytest.raises(ValueError, match="render_mode='human' is not supported"):
        shell(render_mode="human", **SMALL, detector=EnergyDetector())


def test_shells_hold_the_builders_parts():
    parts = build_env_parts(3, {"observation": {"mode": "features"}}, EnergyDetector(), **SMALL)
    assert parts.core.n == 3 and parts.core.config is parts.config and parts.core.detector is parts.detector
    assert parts.observation_space.shape == (parts.core.observation_size,)
    single = PipeInspectionEnv({"observation": {"mode": "features"}}, EnergyDetector(), **SMALL)
    vector = PipeInspectionVectorEnv(3, {"observation": {"mode": "features"}}, EnergyDetector(), **SMALL)
    sb3 = PipeInspectionSB3VecEnv(3, {"observation": {"mode": "features"}}, EnergyDetector(), **SMALL)
    for config, obs_space, act_space in (
        (single.config, single.observation_space, single.action_space),
        (vector.config, vector.single_observation_space, vector.single_action_space),
        (sb3.config, sb3.observation_space, sb3.action_space),
    ):
        assert config == parts.config
        assert obs_space == parts.observation_space and act_space == parts.action_space
    assert np.array_equal(single.observation_space.high, vector.single_observation_space.high)
