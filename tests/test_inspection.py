"""The constant-speed inspection command: detections against ground truth and the figure."""

from __future__ import annotations

import numpy as np
import pytest

from leakgym.inspection import detection_table, main, plot_inspection, run_inspection

from conftest import SMALL


def test_inspection_records_the_pass_and_reports_every_leak(tmp_path):
    record = run_inspection(0.8, seed=3, **SMALL)
    assert record.position[0] < 0.05 and record.position[-1] >= 4.0 - 1e-9
    assert np.all(np.diff(record.position) >= 0)  # constant forward command
    table = detection_table(record, tolerance=0.15)
    assert table.count("\n") >= 2 + len(record.leaks)
    for leak in record.leaks:
        assert f"{leak[1]:10.2f}" in table
    path = plot_inspection(record, tmp_path / "pass.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_inspect_cli_prints_and_writes(tmp_path, capsys, monkeypatch):
    config = tmp_path / "env.yaml"
    config.write_text("scenario:\n  section_length: 4.0\n  joint_spacing: 2.0\n  start_margin: 0.5\n"
                      "  min_feature_gap: 0.3\n  leak_count_range: [1, 1]\n")
    assert main(["--config", str(config), "--seed", "2", "--out", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert "true leaks:" in out and "figure:" in out and (tmp_path / "f.png").stat().st_size > 10_000


def test_bad_speed_is_refused():
    with pytest.raises(ValueError, match="speed_command"):
        run_inspection(0.0)


def test_inspect_cli_defaults_to_a_seed_whose_section_holds_a_leak(tmp_path, capsys):
    import re

    from leakgym.envs.config import build_config
    from leakgym.inspection import first_seed_with_leaks

    config = tmp_path / "env.yaml"
    config.write_text("scenario:\n  section_length: 4.0\n  joint_spacing: 2.0\n  start_margin: 0.5\n"
                      "  min_feature_gap: 0.3\n  leak_count_range: [0, 1]\n")
    assert main(["--version", "v1", "--config", str(config), "--out", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    seed = int(re.search(r"PipeInspection-v1, seed (\d+)\)", out).group(1))
    assert seed == first_seed_with_leaks(0, build_config(str(config), version="v1"))
    found, total = map(int, re.search(r"found (\d+)/(\d+) leaks", out).groups())
    assert total == 1 and 0 <= found <= 1
