"""One ``--set`` parser for every command: numbers, YAML values and errors alike."""

from __future__ import annotations

import pytest

from leakgym.overrides import apply_overrides, parse_override, parse_overrides
from leakgym.validation import ConfigError
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.speed.training import load_train_config


@pytest.mark.parametrize("text, value", [("a=1e-3", 1e-3), ("a=3.0e-4", 3e-4), ("a=5", 5), ("a=true", True),
                                         ("a=[4, 4]", [4, 4]), ("a=runs/x/best.pt", "runs/x/best.pt"),
                                         ("a=nan", "nan"), ("a=", None)])
def test_values_are_read_as_yaml_with_exponents_as_numbers(text, value):
    assert parse_override(text) == (["a"], value)


def test_nested_keys_build_mappings_and_conflicts_are_named():
    assert parse_overrides(["training.epochs=5", "training.learning_rate=1e-3", "model.hidden=64"]) == {
        "training": {"epochs": 5, "learning_rate": 1e-3}, "model": {"hidden": 64}}
    with pytest.raises(ConfigError, match="training.epochs"):
        apply_overrides({"training": {"epochs": 5}}, ["training.epochs.x=1"])
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("training.epochs")


def test_classifier_and_policy_commands_accept_the_same_number_text():
    clf = classifier_config("configs/classifier/tiny.yaml", parse_overrides(["training.learning_rate=1e-3"]))
    assert clf.training.learning_rate == pytest.approx(1e-3)
    pol = load_train_config("configs/policy/tiny.yaml", ["learning_rate=1e-3"])
    assert pol.hyperparams.learning_rate == pytest.approx(1e-3)
