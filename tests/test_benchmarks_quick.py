"""Every benchmark script's ``--quick`` mode runs to the end (slow tier), and the scripts without one are named."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
# Not benchmarks: the package, the result-file writer, the renderer, the bit-identity check.
NOT_BENCHMARKS = {"__init__.py", "_result.py", "report.py", "trajectory_hash.py"}
# Scripts whose full run is already short or whose inputs (a trained run, a dataset) a quick
# mode cannot make up; each is run by hand with the arguments in its docstring.
WITHOUT_QUICK = {
    "bench_checksums.py",
    "bench_dataset_workers.py",
    "bench_detection_bootstrap.py",
    "bench_detection_eval.py",
    "bench_detector_speed_robustness.py",
    "bench_leaknet_latency.py",
    "bench_phi_efficiency.py",
    "bench_policy.py",
    "bench_threshold_by_speed.py",
    "physics_figures.py",
    "search_policy.py",
    "sweep_decision_period.py",
}


def scripts() -> list[Path]:
    return sorted(p for p in BENCHMARKS.glob("*.py") if p.name not in NOT_BENCHMARKS)


def has_quick(path: Path) -> bool:
    return re.search(r"""["']--quick["']""", path.read_text()) is not None


def test_every_script_has_a_quick_mode_or_is_named():
    names = {p.name for p in scripts()}
    missing = sorted(p.name for p in scripts() if not has_quick(p) and p.name not in WITHOUT_QUICK)
    assert not missing, f"benchmark scripts without --quick: {missing}"
    stale = sorted(WITHOUT_QUICK - {p.name for p in scripts() if not has_quick(p)})
    assert not stale, f"WITHOUT_QUICK names scripts that are gone or now have --quick: {stale}"
    assert names


@pytest.mark.slow
@pytest.mark.parametrize("script", [p for p in scripts() if has_quick(p)], ids=lambda p: p.name)
def test_quick_mode_runs(script, tmp_path):
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    result = subprocess.run(
        [sys.executable, str(script), "--quick"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
