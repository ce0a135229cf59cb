"""The shipped configs load, and configs/env/default.yaml states exactly the code's defaults."""

from __future__ import annotations

from pathlib import Path

from leakgym.envs.config import InspectionConfig, build_config

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_default_env_yaml_equals_code_defaults():
    # If this fails, a default changed in code or in the YAML: keep the two in step.
    assert build_config(CONFIGS / "env" / "default.yaml") == InspectionConfig()
