"""Every shipped config loads and validates (each kind with its own loader, the quickstart
profiles as the pipeline combines them), and configs/env/default.yaml states exactly the
code's defaults."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from leakgym.config.checks import ConfigError
from leakgym.config.files import load_yaml
from leakgym.datasets.config import DatasetConfig, dataset_config
from leakgym.envs.config import InspectionConfig, build_config
from leakgym.shipped import shipped_configs
from leakgym_agents.detection.config import ClassifierConfig, classifier_config
from leakgym_agents.pipeline import PROFILES
from leakgym_agents.speed.config import TrainConfig, build_train_config, load_train_config
from leakgym_agents.sweep_trials import grid_trials, load_sweep_config

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
SHIPPED = sorted(CONFIGS.glob("*/*.yaml"))


def test_default_env_yaml_equals_code_defaults():
    # If this fails, a default changed in code or in the YAML: keep the two in step.
    assert build_config(CONFIGS / "env" / "default.yaml") == InspectionConfig()


def test_the_package_ships_exactly_the_files_on_disk():
    assert SHIPPED, "no configs found"
    assert shipped_configs() == [str(p.relative_to(CONFIGS)) for p in SHIPPED]


def _load_env(path: Path) -> InspectionConfig:
    return build_config(path)


def _load_zoo(path: Path) -> TrainConfig:
    # rl-zoo3 takes the algorithm from the command line (written in the header) and reads
    # policy_kwargs as Python; the rest is leakgym's trainer block.
    text = path.read_text(encoding="utf-8")
    algo = re.search(r"--algo (\w+)", text).group(1)
    ((env_id, block),) = load_yaml(path).items()
    assert block["policy_kwargs"].startswith("dict(net_arch=[")
    block = {k: v for k, v in block.items() if k != "policy_kwargs"}
    return build_train_config({**block, "algo": algo}, env_id)


def _load_sweep(path: Path):
    cfg = load_sweep_config(path)
    # Every trial's config builds: the grid points, and a search space's ends and choices.
    for trial in grid_trials(cfg):
        load_train_config(ROOT / cfg.policy_config, list(trial.overrides))
    if cfg.search is not None:
        for key, (kind, *values) in cfg.search.space.items():
            for value in values if kind == "choice" else values[:2]:
                load_train_config(ROOT / cfg.policy_config, [*cfg.overrides, f"{key}={json.dumps(value)}"])
    return cfg


LOADERS = {
    "env": (_load_env, InspectionConfig),
    "dataset": (dataset_config, DatasetConfig),
    "classifier": (classifier_config, ClassifierConfig),
    "policy": (load_train_config, TrainConfig),
    "rl_zoo3": (_load_zoo, TrainConfig),
    "sweep": (_load_sweep, object),
}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_config_loads_and_validates(path):
    kind = path.parent.name
    assert kind in LOADERS, f"configs/{kind}/ is a new kind of config: add its loader to LOADERS"
    load, cls = LOADERS[kind]
    assert isinstance(load(path), cls)


def test_v1_overlay_builds_as_the_registered_version():
    assert build_config(version="v1") == build_config(CONFIGS / "env" / "v1.yaml")
    assert build_config(version="v1") != InspectionConfig()


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_quickstart_profiles_fit_together(name):
    # What the pipeline combines: a dataset, a classifier trained on it, and a policy that
    # runs that classifier in the loop (as a .pt checkpoint).
    profile = PROFILES[name]
    data = dataset_config(CONFIGS / profile.dataset)
    clf = classifier_config(CONFIGS / profile.classifier)
    tc = clf.training
    assert {tc.train_split, tc.val_split} <= set(data.splits), "the classifier's splits are the dataset's"
    band = tc.positive_lag_range
    assert band[1] < data.window_samples, "the leak band lies inside the window"
    assert band[1] - band[0] + 1 >= data.stride(tc.train_split), "every leak passes through the band"
    overrides = ["env_kwargs.detector=runs/quickstart/classifier/best.pt", *profile.policy_overrides]
    policy = load_train_config(CONFIGS / profile.policy, overrides)
    assert policy.env_kwargs["detector"].endswith(".pt")


@pytest.mark.parametrize(
    "detector",
    [
        "matched_filter",
        "input_reconstruction",
        "pretrained",
        "runs/x/best.pt",
        {"kind": "input_reconstruction", "method": "kalman"},
        {"checkpoint": "runs/x/best.pt"},
        None,
    ],
)
def test_policy_configs_accept_every_detector_make_detector_accepts(detector):
    from leakgym.detectors.factory import detector_spec

    detector_spec(detector)  # make_detector's own check
    cfg = load_train_config(CONFIGS / "policy" / "tiny.yaml")
    block = {**cfg.to_block(), "env_kwargs": {**cfg.env_kwargs, "detector": detector}}
    assert build_train_config(block, cfg.env_id).env_kwargs["detector"] == detector


@pytest.mark.parametrize("detector", ["fancy", {"kind": "fancy"}, 3])
def test_policy_configs_refuse_what_make_detector_refuses(detector):
    from leakgym.detectors.factory import make_detector

    cfg = load_train_config(CONFIGS / "policy" / "tiny.yaml")
    with pytest.raises((ConfigError, TypeError)):
        make_detector(detector, build_config().simulator)
    with pytest.raises(ConfigError, match="env_kwargs.detector"):
        load_train_config({cfg.env_id: {**cfg.to_block(), "env_kwargs": {"detector": detector}}})
