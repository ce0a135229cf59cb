"""One ``--set`` parser for every command: numbers, YAML values and errors alike."""

from __future__ import annotations

import pytest

from leakgym.config.overrides import apply_overrides, parse_override, parse_overrides
from leakgym.config.checks import ConfigError
from leakgym_agents.detection.config import classifier_config
from leakgym_agents.speed.config import load_train_config


@pytest.mark.parametrize(
    "text, value",
    [
        ("a=1e-3", 1e-3),
        ("a=3.0e-4", 3e-4),
        ("a=5", 5),
        ("a=true", True),
        ("a=[4, 4]", [4, 4]),
        ("a=runs/x/best.pt", "runs/x/best.pt"),
        ("a=nan", "nan"),
        ("a=", None),
    ],
)
def test_values_are_read_as_yaml_with_exponents_as_numbers(text, value):
    assert parse_override(text) == (["a"], value)


def test_nested_keys_build_mappings_and_conflicts_are_named():
    assert parse_overrides(["training.epochs=5", "training.learning_rate=1e-3", "model.hidden=64"]) == {
        "training": {"epochs": 5, "learning_rate": 1e-3},
        "model": {"hidden": 64},
    }
    with pytest.raises(ConfigError, match="training.epochs"):
        apply_overrides({"training": {"epochs": 5}}, ["training.epochs.x=1"])
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("training.epochs")


def test_classifier_and_policy_commands_accept_the_same_number_text():
    clf = classifier_config("configs/classifier/tiny.yaml", parse_overrides(["training.learning_rate=1e-3"]))
    assert clf.training.learning_rate == pytest.approx(1e-3)
    pol = load_train_config("configs/policy/tiny.yaml", ["learning_rate=1e-3"])
    assert pol.hyperparams.learning_rate == pytest.approx(1e-3)


def test_every_set_parser_is_the_one_parser_and_reads_1e_3_as_a_number():
    # The dataset/classifier commands and the policy/sweep commands once parsed --set apart
    # and disagreed on "1e-3" (YAML 1.1 reads it as a string).
    import importlib

    from leakgym.config import overrides as config
    from leakgym_agents.speed import config as training

    assert training.apply_overrides is config.apply_overrides
    for legacy in ("leakgym.overrides", "leakgym.validation"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(legacy)
    for text in ("1e-3", "1E-3", "1.0e-3", "0.001"):
        assert config.parse_overrides([f"a.b={text}"]) == {"a": {"b": 0.001}}
        ((path, value),) = [config.parse_override(f"a.b={text}")]
        assert path == ["a", "b"] and isinstance(value, float) and value == 0.001
