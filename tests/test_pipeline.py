"""The quickstart pipeline (the README's main command) runs end to end on the tiny profile."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_quickstart_tiny_profile_end_to_end(tmp_path):
    out = tmp_path / "qs"
    result = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--profile", "tiny", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for stage in range(1, 7):
        assert f"[{stage}/6]" in result.stdout
    assert "=== Summary ===" in result.stdout and "heuristic" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["detection"]) >= {"leaknet", "matched_filter", "input_reconstruction"}
    assert "PPO" in summary["policies"] and "heuristic" in summary["policies"]
    for path in summary["outputs"].values():
        assert Path(path).exists(), path
    assert (out / "classifier" / "best.pt").is_file()
    assert (out / "inspection.png").read_bytes()[:4] == b"\x89PNG"
    assert summary["versus_heuristic"]["line"] in result.stdout


@pytest.mark.parametrize(
    ("low", "high", "word"),
    [(0.2, 1.5, "better"), (-1.5, -0.2, "worse"), (-0.4, 1.2, "not distinguishable"), (-0.0, 0.0, "not")],
)
def test_heuristic_verdict_claims_only_what_the_interval_shows(low, high, word):
    from agents.pipeline import heuristic_verdict

    report = {"versus_heuristic": {"return_difference": {"mean": (low + high) / 2, "low": low, "high": high}}}
    verdict = heuristic_verdict(report, 40)
    assert verdict["verdict"].startswith(word)
    assert f"[{low:+.2f}, {high:+.2f}]" in verdict["line"]
    assert "40 sections" in verdict["verdict"]
    if word in ("better", "worse"):
        # A win or a loss holds for this run's policy on these sections, never for the method.
        assert verdict["verdict"].endswith("for this training run only")
    else:
        assert "better" not in verdict["line"] and "worse" not in verdict["line"]
    # Whatever the interval, the printed line says it does not cover another training run.
    assert "not training runs" in verdict["line"] and "another CPU" in verdict["line"]
