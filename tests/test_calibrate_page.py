"""The "Calibrate to your robot" page's commands run, in order, on the shipped example.

The page's Python blocks run in test_docs_examples.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
import yaml

PAGE = Path(__file__).resolve().parents[1] / "docs" / "calibrate.md"
BASH = re.compile(r"^```bash\n(.*?)^```", re.MULTILINE | re.DOTALL)


def page_commands() -> list[list[str]]:
    """The ``python train.py ...`` lines of the page's bash blocks, as argument lists."""
    commands = []
    for block in BASH.findall(PAGE.read_text(encoding="utf-8")):
        for line in block.splitlines():
            if line.startswith("python train.py "):
                commands.append(shlex.split(line)[2:])
    return commands


def test_the_page_walks_every_stage():
    assert [c[0] for c in page_commands()] == ["identify", "dataset", "classifier", "evaluate-detector"]


@pytest.mark.slow
def test_the_page_commands_run_on_the_shipped_example(tmp_path, monkeypatch):
    from leakgym_agents.cli import main

    monkeypatch.chdir(tmp_path)  # outside a checkout: the example and the configs resolve to the shipped copies
    for argv in page_commands():
        assert main(argv) == 0, argv
    overlay = yaml.safe_load((tmp_path / "out/identified/identified.yaml").read_text())
    report = json.loads((tmp_path / "out/identified/report.json").read_text())
    assert report["drum"]["estimates"]["wn1"]["identified"]
    # The command keeps the version's hysteresis fraction: the overlay has no sensor section.
    assert "hysteresis_fraction" not in report["drum"]["estimates"]
    assert set(overlay) == {"drum", "noise"}
    manifest = json.loads((tmp_path / "data/calibrated/manifest.json").read_text())
    assert "sensor_noise_std" in json.dumps(manifest)  # the overlay's noise reached the dataset's simulator
    assert (tmp_path / "runs/calibrated/eval/metrics.json").is_file()
