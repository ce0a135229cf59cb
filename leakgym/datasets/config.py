"""Configuration of a window dataset: trace layout, what is drawn, and the splits.

A dataset config is a YAML mapping (``configs/dataset/*.yaml``) read strictly: unknown keys,
wrong types and non-physical values raise :class:`~leakgym.config.checks.ConfigError` naming the
field. The ``simulator`` section has the same sections as the environment config (``drum``,
``contact``, ``noise``, ``sensor``, ``robot``, ``timing``, ``scenario``), so a detector
trained on a dataset sees the physics of the environment built from the same sections. Leak
diameter and pressure ranges, confounder (joint, deposit) ranges and the drum spread are read
from its ``scenario`` section.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..config.checks import FRACTION, MAPPING, NONNEGATIVE, ConfigError, checked, integer, interval, one_of, validate
from ..config.build import from_dict, to_dict
from ..config.plain import merge, to_plain
from ..config.files import load_yaml, read_mapping
from ..envs.config import ENV_VERSIONS
from .profiles import SpeedProfileParams
from ..envs.config import build_config

# Window kinds: 0 is a leak, the others are the negatives (each a deliberate confounder).
KIND_NAMES = ("leak", "clean", "joint", "deposit", "speed_change")
KIND_LEAK, KIND_CLEAN, KIND_JOINT, KIND_DEPOSIT, KIND_SPEED_CHANGE = range(len(KIND_NAMES))
NEGATIVE_KINDS = KIND_NAMES[1:]
SIMULATOR_SECTIONS = ("drum", "contact", "noise", "sensor", "robot", "timing", "scenario")


@dataclass(frozen=True)
class SamplingParams:
    """How the traces of a split are drawn (speeds, class balance, confounders).

    Parameters
    ----------
    leak_fraction : float
        Share of traces with a leak passing under the membrane.
    speed_range : (float, float)
        Range of the constant travel speed ``|v|``, m/s, uniform.
    reverse_fraction : float
        Share of traces driven backwards (``v < 0``; friction, and so the leak torque, flips).
    clean_weight, joint_weight, deposit_weight, speed_change_weight : float
        Relative shares of the negative kinds: clean pipe, a joint bead, a deposit, and a
        speed change (a new speed command inside the trace, possibly a reversal).
    speed_change_reverse_fraction : float
        Share of speed changes whose new command reverses the direction of travel.
    profiles : SpeedProfileParams
        The speed-profile families every trace (any kind) draws from: constant speed, command
        jitter, accelerations, stops, reversals (:mod:`.profiles`). The default is constant
        speeds only.
    leaks_at_joints : bool
        Put the share ``scenario.leak_at_joint_fraction`` of the leak traces at a joint, as the
        environment places its leaks: the trace then also holds a joint bead centred within
        half its length of the leak (``confounder_size`` and ``confounder_load`` give the
        bead). False (the default, the datasets made before): no leak sits at a joint.
    """

    leak_fraction: float = checked(0.5, FRACTION)
    speed_range: tuple[float, float] = checked((0.1, 1.1), interval(positive=True))
    reverse_fraction: float = checked(0.25, FRACTION)
    clean_weight: float = checked(0.2, NONNEGATIVE)
    joint_weight: float = checked(0.3, NONNEGATIVE)
    deposit_weight: float = checked(0.3, NONNEGATIVE)
    speed_change_weight: float = checked(0.2, NONNEGATIVE)
    speed_change_reverse_fraction: float = checked(0.3, FRACTION)
    profiles: SpeedProfileParams = field(default_factory=SpeedProfileParams)
    leaks_at_joints: bool = False

    def __post_init__(self) -> None:
        validate(self)
        if self.leak_fraction < 1.0 and sum(getattr(self, f"{k}_weight") for k in NEGATIVE_KINDS) <= 0.0:
            raise ConfigError(
                f"{type(self).__name__}: the negative kind weights are all zero but leak_fraction="
                f"{self.leak_fraction!r} < 1 asks for negatives"
            )

    @property
    def kind_probabilities(self) -> tuple[float, ...]:
        """Probabilities of ``KIND_NAMES`` (leak first)."""
        weights = [getattr(self, f"{k}_weight") for k in NEGATIVE_KINDS]
        total = sum(weights)
        negatives = [(1.0 - self.leak_fraction) * w / total if total > 0 else 0.0 for w in weights]
        return (self.leak_fraction, *negatives)


@dataclass(frozen=True)
class SplitSpec:
    """One split: its size and how it departs from the dataset's common settings.

    Parameters
    ----------
    traces : int
        Number of traces.
    noise_scale : float
        Every pipe and sensor noise magnitude times this (``NoiseParams.scaled``).
    noise_scale_range : (float, float), optional
        Domain randomisation of the noise: each batch of ``batch_size`` traces draws its own
        factor, log-uniform in this range, on its own random stream (so the traces' draws are
        those of a split without it). Replaces ``noise_scale``; default: one factor.
    drum_variation_range : (float, float), optional
        Domain randomisation of the drum's manufacturing spread: each batch draws its own
        ``scenario.drum_variation`` (the log-normal spread of every spring, inertia, damping
        and sensor gain), log-uniform in this range, on a stream of its own. Replaces the
        scenario's value; default: that value for every batch.
    sampling : mapping
        Overrides of the dataset's ``sampling`` keys.
    simulator : mapping
        Overrides of the dataset's ``simulator`` sections, key by key.
    """

    traces: int = checked(check=integer(minimum=1))
    noise_scale: float = checked(1.0, NONNEGATIVE)
    noise_scale_range: tuple[float, float] | None = checked(None, interval(positive=True, optional=True))
    drum_variation_range: tuple[float, float] | None = checked(None, interval(positive=True, optional=True))
    sampling: Mapping[str, Any] = checked(default_factory=dict, check=MAPPING)
    simulator: Mapping[str, Any] = checked(default_factory=dict, check=MAPPING)

    def __post_init__(self) -> None:
        validate(self)
        if self.noise_scale_range is not None and self.noise_scale != 1.0:
            raise ConfigError(
                f"SplitSpec: give noise_scale or noise_scale_range, not both "
                f"(got {self.noise_scale!r} and {list(self.noise_scale_range)!r})"
            )
        if self.drum_variation_range is not None and self.drum_variation_range[1] > 0.5:
            raise ConfigError(
                f"SplitSpec.drum_variation_range must lie in (0, 0.5] (the scenario's "
                f"drum_variation range), got {list(self.drum_variation_range)!r}"
            )


@dataclass(frozen=True)
class DatasetConfig:
    """A whole dataset.

    Parameters
    ----------
    window_samples : int
        Samples W of one detector window (at the sensor rate).
    calls_per_trace : int
        Successive detector calls C each trace covers. A trace holds ``L = W + (C - 1) S``
        samples (S = ``timing.samples_per_control_step``): call ``k`` sees samples
        ``k S .. k S + W - 1``, exactly the windows the environment passes the detector.
    preroll_samples : int
        Samples simulated and dropped before each trace, so the drum and the noise are in
        their steady state (the drum starts at rest).
    batch_size : int
        Robots simulated together; also the chunk written to disk at a time.
    simulator : mapping
        Environment-style simulator sections (see the module docstring), or the path of an
        env YAML holding them (e.g. the overlay ``train.py identify`` writes).
    sampling : SamplingParams
    splits : mapping of str to SplitSpec
    env_version : str
        The environment version whose simulator settings the dataset starts from
        (``leakgym.envs.config.version_overrides``: ``"v0"`` is the dataclass defaults); the
        ``simulator`` sections and each split's overrides apply on top of them, so the same
        config regenerates its data for a newer physics by changing this one key.
    """

    window_samples: int = checked(128, integer(minimum=8))
    calls_per_trace: int = checked(7, integer(minimum=1))
    preroll_samples: int = checked(192, integer(minimum=0))
    batch_size: int = checked(4096, integer(minimum=1))
    simulator: Mapping[str, Any] = field(default_factory=dict)
    sampling: SamplingParams = field(default_factory=SamplingParams)
    splits: Mapping[str, SplitSpec] = field(default_factory=dict)
    env_version: str = checked("v0", one_of(ENV_VERSIONS))

    def __post_init__(self) -> None:
        validate(self)
        if not self.splits:
            raise ConfigError("DatasetConfig.splits must name at least one split")
        for name in self.splits:
            if not isinstance(name, str) or not name.isidentifier():
                raise ConfigError(f"DatasetConfig.splits: split name {name!r} must be an identifier")
        unknown = sorted(set(self.simulator) - set(SIMULATOR_SECTIONS))
        if unknown:
            raise ConfigError(
                f"unknown simulator section(s) {', '.join('simulator.' + k for k in unknown)}; "
                f"valid: {', '.join(SIMULATOR_SECTIONS)}"
            )
        for name in self.splits:
            self.split_params(name)  # every split must build (errors name the split)

    # -- derived -----------------------------------------------------------------------
    def simulator_params(self, split: str | None = None):
        """The :class:`~leakgym.simulator.SimulatorParams` of ``split`` (or the common one)."""

        sections = dict(self.simulator)
        spec = self.splits[split] if split is not None else None
        if spec is not None:
            unknown = sorted(set(spec.simulator) - set(SIMULATOR_SECTIONS))
            if unknown:
                raise ConfigError(
                    f"unknown simulator section(s) {', '.join(f'splits.{split}.simulator.{k}' for k in unknown)}"
                )
            sections = merge(sections, spec.simulator)
        params = build_config(sections, version=self.env_version).simulator
        if spec is not None and spec.noise_scale != 1.0:
            params = dataclasses.replace(params, noise=params.noise.scaled(spec.noise_scale))
        return params

    def split_params(self, split: str) -> tuple[Any, SamplingParams]:
        """``(SimulatorParams, SamplingParams)`` of ``split``, validated."""
        spec = self.splits[split]
        try:
            # Key by key, so a split can change one profile weight and keep the others.
            sampling = from_dict(
                SamplingParams, merge(to_dict(self.sampling), _plain(spec.sampling)), prefix=f"splits.{split}.sampling."
            )
            params = self.simulator_params(split)
        except ConfigError as exc:
            raise ConfigError(f"split {split!r}: {exc}") from None
        if sampling.speed_range[1] > params.robot.max_speed:
            raise ConfigError(
                f"splits.{split}.sampling.speed_range={list(sampling.speed_range)} exceeds "
                f"robot.max_speed={params.robot.max_speed!r}"
            )
        return params, sampling

    def stride(self, split: str | None = None) -> int:
        """Samples S between successive detector calls (the control step)."""
        return int(self.simulator_params(split).timing.samples_per_control_step)

    def trace_samples(self, split: str | None = None) -> int:
        """Samples L of one stored trace."""
        return self.window_samples + (self.calls_per_trace - 1) * self.stride(split)

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON-able data (what the manifest stores)."""
        return {
            "env_version": self.env_version,
            "window_samples": self.window_samples,
            "calls_per_trace": self.calls_per_trace,
            "preroll_samples": self.preroll_samples,
            "batch_size": self.batch_size,
            "simulator": _plain(self.simulator),
            "sampling": to_dict(self.sampling),
            "splits": {
                name: {
                    "traces": s.traces,
                    "noise_scale": s.noise_scale,
                    **({} if s.noise_scale_range is None else {"noise_scale_range": list(s.noise_scale_range)}),
                    **(
                        {} if s.drum_variation_range is None else {"drum_variation_range": list(s.drum_variation_range)}
                    ),
                    "sampling": _plain(s.sampling),
                    "simulator": _plain(s.simulator),
                }
                for name, s in self.splits.items()
            },
        }


def _plain(value: Any) -> Any:
    return to_plain(value, finite=True)


def dataset_config(
    config: str | os.PathLike | Mapping[str, Any] | DatasetConfig | None = None, **overrides: Any
) -> DatasetConfig:
    """Build a :class:`DatasetConfig` from a YAML path, a mapping or defaults, then overrides.

    ``splits`` entries are mappings of :class:`SplitSpec` fields; a bare integer is read as
    ``{"traces": n}``.
    """
    if isinstance(config, DatasetConfig):
        if not overrides:
            return config
        config = config.to_dict()
    data = read_mapping(config, "dataset config", overrides)
    splits = data.get("splits", {})
    if not isinstance(splits, Mapping):
        raise ConfigError(f"splits must be a mapping of split name to settings, got {splits!r}")
    built = {}
    for name, spec in splits.items():
        if isinstance(spec, int) and not isinstance(spec, bool):
            spec = {"traces": spec}
        if not isinstance(spec, Mapping):
            raise ConfigError(f"splits.{name} must be a mapping or a trace count, got {spec!r}")
        if "traces" not in spec:
            raise ConfigError(f"splits.{name}.traces is required")
        built[name] = from_dict(SplitSpec, spec, prefix=f"splits.{name}.")
    data["splits"] = built
    if isinstance(data.get("simulator"), (str, os.PathLike)):  # an env YAML, e.g. an identified overlay
        data["simulator"] = load_yaml(data["simulator"])
    if "simulator" in data and not isinstance(data["simulator"], Mapping):
        raise ConfigError(f"simulator must be a mapping of sections, got {data['simulator']!r}")
    return from_dict(DatasetConfig, data)
