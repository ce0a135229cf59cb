"""The constant-speed inspection command: detections against ground truth and the figure."""

from __future__ import annotations

import numpy as np
import pytest

from leakgym.inspection import detection_table, main, plot_inspection, run_inspection
from leakgym.physics import contact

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
    config.write_text(
        "scenario:\n  section_length: 4.0\n  joint_spacing: 2.0\n  start_margin: 0.5\n"
        "  min_feature_gap: 0.3\n  leak_count_range: [1, 1]\n"
    )
    assert main(["--config", str(config), "--seed", "2", "--out", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert "true leaks:" in out and "figure:" in out and (tmp_path / "f.png").stat().st_size > 10_000


def test_bad_speed_is_refused():
    with pytest.raises(ValueError, match="speed_command"):
        run_inspection(0.0)


def test_inspect_cli_defaults_to_a_seed_whose_section_holds_a_leak(tmp_path, capsys):
    import re

    from leakgym.envs.config import build_config

    config = tmp_path / "env.yaml"
    config.write_text(
        "scenario:\n  section_length: 4.0\n  joint_spacing: 2.0\n  start_margin: 0.5\n"
        "  min_feature_gap: 0.3\n  leak_count_range: [0, 1]\n"
    )
    params = build_config(str(config), version="v1").simulator

    def chosen(*flags):
        assert main(["--version", "v1", "--config", str(config), *flags, "--out", str(tmp_path / "f.png")]) == 0
        out = capsys.readouterr().out
        return int(re.search(r"PipeInspection-v1, seed (\d+)\)", out).group(1)), out

    def widest_mm(seed):
        leaks = params.sample_scenario(np.random.default_rng(seed)).leaks
        return np.max(leaks[:, contact.COL_SIZE], initial=-1.0) * 1e3  # -1: no leak

    # Checked without the library function: the section holds a leak that wide, and no earlier one does.
    for flags, least in (((), 2.0), (("--min-leak-mm", "2.9"), 2.9), (("--min-leak-mm", "0"), 0.0)):
        seed, out = chosen(*flags)
        assert widest_mm(seed) >= least and all(widest_mm(s) < least for s in range(seed)), flags
        found, total = map(int, re.search(r"found (\d+)/(\d+) leaks", out).groups())
        assert total == 1 and 0 <= found <= 1


def test_first_seed_with_leaks_rejects_a_negative_diameter():
    from leakgym.inspection import first_seed_with_leaks

    with pytest.raises(ValueError, match="min_diameter_mm.*-1"):
        first_seed_with_leaks(0, min_diameter_mm=-1.0)
