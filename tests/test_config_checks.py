"""Checks declared on dataclass fields (leakgym.config): one error style everywhere, and the
values they store."""

from __future__ import annotations

import re
from dataclasses import dataclass

import pytest

from leakgym.config.checks import (
    POSITIVE,
    ConfigError,
    checked,
    each,
    in_range,
    integer,
    interval,
    one_of,
    optional,
    validate,
)
from leakgym.datasets.config import SamplingParams
from leakgym.envs.config import ObservationParams, RewardParams
from leakgym.estimation.input_reconstruction import ReconstructionConfig
from leakgym.learned.model import ModelParams
from leakgym.physics.drum_params import DrumParams
from leakgym.physics.model_params import ContactParams, NoiseParams, TimingParams
from leakgym.scenario import ScenarioParams
from leakgym_agents.detection.config import TrainingParams
from leakgym_agents.distributed import Backend
from leakgym_agents.speed.baselines import HeuristicParams
from leakgym_agents.speed.config import PolicyKwargs, PPOParams, TrainConfig

# Section.field must be <condition>, got <value>
STYLE = re.compile(r"(?P<where>[A-Z]\w*\.\w+(\[\d+\])?) must (be|have) .+, got (?P<value>.+)")


@pytest.mark.parametrize(
    "build, where, value",
    [
        (lambda: RewardParams(found_reward=-1.0), "RewardParams.found_reward", "-1.0"),
        (lambda: RewardParams(miss_timing="later"), "RewardParams.miss_timing", "'later'"),
        (lambda: ObservationParams(window_samples=0), "ObservationParams.window_samples", "0"),
        (lambda: ContactParams(friction_model="coulomb"), "ContactParams.friction_model", "'coulomb'"),
        (lambda: NoiseParams(sensor_white=1), "NoiseParams.sensor_white", "1"),
        (lambda: TimingParams(substep_s=float("nan")), "TimingParams.substep_s", "nan"),
        (lambda: ScenarioParams(drum_variation=0.9), "ScenarioParams.drum_variation", "0.9"),
        (lambda: ScenarioParams(leak_count_range=(2, 1)), "ScenarioParams.leak_count_range[1]", "1"),
        (lambda: DrumParams(inertia_xx=-1.0), "DrumParams.inertia_xx", "-1.0"),
        (lambda: SamplingParams(leak_fraction=1.5), "SamplingParams.leak_fraction", "1.5"),
        (lambda: TrainingParams(epochs=0), "TrainingParams.epochs", "0"),
        (lambda: ModelParams(kernel_sizes=(8, 5, 3)), "ModelParams.kernel_sizes[0]", "8"),
        (lambda: PPOParams(gamma=1.5), "PPOParams.gamma", "1.5"),
        (lambda: PolicyKwargs(activation_fn="sigmoid"), "PolicyKwargs.activation_fn", "'sigmoid'"),
        (lambda: TrainConfig(device="tpu"), "TrainConfig.device", "'tpu'"),
        (lambda: HeuristicParams(joint_command=0.0), "HeuristicParams.joint_command", "0.0"),
        (lambda: Backend(kind="slurm"), "Backend.kind", "'slurm'"),
        (lambda: ReconstructionConfig(method="wiener"), "ReconstructionConfig.method", "'wiener'"),
    ],
)
def test_every_config_dataclass_names_section_field_and_value_in_one_style(build, where, value):
    with pytest.raises(ConfigError) as info:
        build()
    match = STYLE.fullmatch(str(info.value))
    assert match, f"not in the common style: {info.value}"
    assert match["where"] == where
    assert match["value"].split(" (")[0] == value


@dataclass(frozen=True)
class _Example:
    rate: float = checked(1.0, POSITIVE)
    span: tuple[float, float] = checked((0, 1), interval())
    widths: tuple[int, ...] = checked((4,), each(integer(minimum=1)))
    kind: str = checked("a", one_of(("a", "b")))
    share: float | None = checked(None, optional(in_range(0, 1, high_open=True)))
    flag: bool = False

    def __post_init__(self) -> None:
        validate(self)


def test_declared_checks_store_only_what_they_normalise():
    example = _Example(rate=2, span=[1, 3])
    assert example.span == (1.0, 3.0) and isinstance(example.span, tuple)  # intervals are stored
    assert example.rate == 2 and isinstance(example.rate, int)  # a scalar check leaves the value
    with pytest.raises(ConfigError, match=r"_Example\.share must be in \[0, 1\), got 1\.0"):
        _Example(share=1.0)
    with pytest.raises(ConfigError, match=r"_Example\.widths\[1\] must be >= 1, got 0"):
        _Example(widths=(3, 0))
    with pytest.raises(ConfigError, match=r"_Example\.flag must be true or false, got 'yes'"):
        _Example(flag="yes")
    with pytest.raises(ConfigError, match=r"_Example\.span must have low <= high"):
        _Example(span=(2.0, 1.0))
