"""The results tables of the README and the docs are what the result files render to."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import report


def test_committed_tables_are_rendered_from_the_result_files():
    stale = [path.name for path, text in report.rendered().items() if path.read_text() != text]
    assert not stale, f"run python -m benchmarks.report: {stale} differ from the result files"


def _record(name="policy_x"):
    def stat(m, lo, hi):
        return {"mean": m, "low": lo, "high": hi}

    row = {
        "return": stat(-1.234, -2.0, -0.5),
        "recall": stat(0.5, 0.4, 0.6),
        "effective_speed_m_s": stat(0.71234, 0.7, 0.72),
        "false_alarms_per_km": stat(3.25, 2.0, 4.0),
    }
    return {
        "name": name,
        "kind": "policy_evaluation",
        "command": "python train.py evaluate --policy P",
        "commit": "0123456789abcdef",
        "machine": {"cpu_model": "CPU X", "cores": 2, "date": "2026-01-02T03:04:05+00:00"},
        "evaluation": {
            "detector": "matched_filter",
            "episodes": 10,
            "seeds": [1, 10],
            "policies": {"PPO": row, "constant 0.50 m/s": row},
            "dominance": {"PPO": {"best_constant": "constant 0.50 m/s"}},
        },
    }


def test_readme_block_against_a_hand_written_table(tmp_path):
    (tmp_path / "policy_x.json").write_text(json.dumps(_record()))
    block = report.readme_block(report.load_results(tmp_path))
    row = "| -1.23 [-2.00, -0.50] | 0.500 [0.400, 0.600] | 0.712 | 3.2 |"
    assert f"| matched filter | PPO {row}" in block
    assert f"| matched filter | best constant (0.50 m/s) {row}" in block
    assert block[-1] == (
        "- `benchmarks/results/policy_x.json`: `python train.py evaluate --policy P` at commit `0123456789` "
        "(CPU X, 2 cores, 2026-01-02)"
    )


@pytest.mark.parametrize("missing", ["command", "commit", "machine"])
def test_a_result_without_provenance_is_refused_by_name(tmp_path, missing):
    record = _record()
    del record[missing]
    (tmp_path / "policy_x.json").write_text(json.dumps(record))
    with pytest.raises(report.ResultFileError, match=rf"policy_x.json: result file lacks {missing}"):
        report.load_results(tmp_path)


def test_a_corrupt_result_is_named(tmp_path):
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(report.ResultFileError, match="broken.json: not a readable JSON"):
        report.load_results(tmp_path)


def test_missing_markers_are_named():
    with pytest.raises(ValueError, match="README.md: markers"):
        report.replace_block("no markers", "<!-- a -->", "<!-- b -->", ["x"], "README.md")


def _detector_metrics():
    def method(auc, mae):
        return {
            "roc_auc": auc,
            "phi": {"all": {"mae_deg": mae}},
            "subset": {"min_diameter_mm": 2.0, "min_pressure_bar": 2.0, "roc_auc": 0.99, "phi": {"mae_deg": 3.0}},
        }

    return {
        "splits": {"test": {"methods": {"leaknet": method(0.8713, 28.468), "matched_filter": method(0.811, 28.86)}}},
        "false_alarms_per_km": {"leaknet": {"false_alarms_per_km": 3.49}},
    }


def test_add_writes_a_record_with_provenance_and_the_detector_table_reads_it(tmp_path, monkeypatch):
    source = tmp_path / "metrics.json"
    source.write_text(json.dumps(_detector_metrics()))
    monkeypatch.setattr("benchmarks._result.RESULTS", tmp_path / "results")
    (tmp_path / "results").mkdir()
    path = report.add_result("detector_evaluation", "det", source, "python train.py evaluate-detector X", "a title")
    record = json.loads(path.read_text())
    assert record["command"] == "python train.py evaluate-detector X"
    assert record["machine"]["cores"] == os.cpu_count()
    assert record["kind"] == "detector_evaluation" and record["metrics"] == _detector_metrics()
    table = report.detector_table(report.load_results(tmp_path / "results"))
    assert (
        table[2] == "| LeakNet | test (constant speeds) | 0.871 | 28.47° | >= 2 mm at >= 2 bar | 0.9900 | 3.00° | 3.5 |"
    )
    assert table[3].startswith("| matched filter | test (constant speeds) | 0.811 | 28.86° |")
    assert table[3].endswith("|  |")


def test_add_refuses_an_unknown_kind(tmp_path):
    with pytest.raises(ValueError, match="kind='speed' is unknown"):
        report.add_result("speed", "x", tmp_path / "none.json", "cmd")


def _genie_cell(leaks, auc, gauss, recalls):
    return {
        "leaks": leaks,
        "roc_auc": auc,
        "gaussian_roc_auc": gauss,
        "white_roc_auc": 0.9,
        "detectors": {name: {"roc_auc": a, "recall": r, "genie_recall": g} for name, (a, r, g) in recalls.items()},
    }


def test_genie_block_against_a_hand_written_table():
    cell = _genie_cell(40, 0.9512, 0.9433, {"leaknet": (0.81, 0.3, 0.7), "matched_filter": (0.75, 0.5, 0.9)})
    empty = _genie_cell(0, float("nan"), float("nan"), {"leaknet": (0.5, 0.0, 0.0)})
    genie = {
        **cell,
        "by_diameter_mm": [{"range": [1.0, 1.5], **cell}, {"range": [1.5, 2.0], **empty}],
        "by_diameter_speed": [{"diameter_mm": [1.0, 1.5], "by_speed_m_s": [{"range": [0.3, 0.5], **cell}]}],
    }
    record = {**_record("det"), "kind": "detector_evaluation", "metrics": {"splits": {"test": {"genie": genie}}}}
    block = report.genie_block([record])
    row = "40 | 0.951 / 0.943 | 0.900 | 0.810 | 0.750 | 0.30 / 0.70 | 0.50 / 0.90 |"
    assert f"| det | test (constant speeds) | all leaks | {row}" in block
    assert f"| det | test (constant speeds) | 1-1.5 mm | {row}" in block
    assert f"| det | test (constant speeds) | 1-1.5 mm, 0.3-0.5 m/s | {row}" in block
    assert not any("1.5-2 mm" in line for line in block)  # bins without leaks are left out
    assert block[-1].startswith("- `benchmarks/results/det.json`")
    assert report.genie_block([_record()])[0].startswith("No result file holds the genie bound yet")


def _envelope_record():
    def static(version, leaks, at_joint, gt5, gt10, gt20, tilt_max):
        return {
            "version": version,
            "leaks": leaks,
            "at_joint": at_joint,
            "demand_gt5": gt5,
            "demand_gt10": gt10,
            "demand_gt20": gt20,
            "demand_max_deg": 47.081,
            "demand_median_deg": 3.114,
            "sensor_past_preload": 0.417,
            "tilt_max_deg": tilt_max,
            "tilt_gt5": 0.0,
            "sensor_past_preload_env": 0.0,
        }

    def dynamic(version, spun):
        return {
            "version": version,
            "passes": 4000,
            "spun_over": spun,
            "tilt_gt5": 0.405,
            "tilt_gt10": 0.0,
            "tilt_max_deg": 6.4,
            "tilt_median_deg": 0.961,
            "sensor_lifted": 0.015,
            "sensor_past_preload_abs": 0.029,
            "stopped_held_median_deg": 0.0021,
            "sensor_force_max": 2.851,
        }

    return {
        **_record("physics_envelope"),
        "kind": "physics_envelope",
        "sections": 100000,
        "passes": 4000,
        "seed": 0,
        "static": {
            "v0": static("v0", 148556, 0.0, 0.387, 0.221, 0.082, 47.081),
            "v1": static("v1", 148070, 0.29, 0.034, 2 / 148070, 0.0, 4.131),
        },
        "dynamic": {"v0": dynamic("v0", 0.25), "v1": dynamic("v1", 0.0)},
        "constants": {
            "v0": {"envelope": False, "preload_N": 2.0, "sensor_force_limit_N": 26.075},
            "v1": {"envelope": True, "preload_N": 2.0, "sensor_force_limit_N": 26.075},
        },
    }


def test_envelope_block_against_a_hand_written_table():
    block = report.envelope_block([_envelope_record()])
    assert block[0].startswith("Generated by `python -m benchmarks.report`: 100,000 sampled sections and 4,000 passes")
    for row in (
        "| leaks sampled (100,000 sections) | 148,556 | 148,070 (29.0 % at a joint) |",
        "| static demand > 10 deg | 22.1 % | 0.001 % (2 leaks) |",
        "| static demand > 20 deg | 8.2 % | 0 |",
        "| largest / median static demand | 47.08 / 3.11 deg | 47.08 / 3.11 deg |",
        "| demand drives a sensor past its 2 N preload | 41.7 % | 41.7 % |",
        "| static tilt with the envelope: largest, > 5 deg | (no envelope) | 4.13 deg, 0 |",
        "| passes (4,000): peak tilt > 5 deg | 40.5 % | 40.5 % |",
        "| passes: the drum spins over (peak tilt > 90 deg) | 25.0 % | 0 |",
        "| passes that stop on the leak: median tilt held | 0.002 deg | 0.002 deg |",
        "| passes: largest Eq. 13 force at a sensor (at most `k r` = 26.1 N) | 2.85 N | 2.85 N |",
    ):
        assert row in block, row
    assert block[-1].startswith("- `benchmarks/results/physics_envelope.json`: `python train.py evaluate --policy P`")
    assert report.envelope_block([_record()])[0].startswith("No result file holds these figures yet")


@pytest.mark.slow
def test_physics_envelope_writes_a_result_that_the_page_renders(tmp_path):
    from benchmarks import physics_envelope

    assert physics_envelope.main(["--sections", "20", "--passes", "4", "--out", str(tmp_path)]) == 0
    (record,) = report.load_results(tmp_path)
    assert record["command"] == "python benchmarks/physics_envelope.py --sections 20 --passes 4 --out " + str(tmp_path)
    assert record["sections"] == 20 and record["dynamic"]["v1"]["passes"] == 4
    assert record["static"]["v1"]["leaks"] > 0
    block = report.envelope_block([record])
    assert any(line.startswith("| leaks sampled (20 sections) |") for line in block)
    assert block[-1].startswith("- `benchmarks/results/physics_envelope.json`: `python benchmarks/physics_envelope.py")


def test_the_card_intervals_match_independent_references():
    from scipy.stats import binomtest

    ci = binomtest(47, 100).proportion_ci(method="wilson")
    np.testing.assert_allclose(report.wilson(47, 100), (ci.low, ci.high), rtol=1e-12)
    # Garwood's exact Poisson limits, as tabulated: 0 events -> [0, 3.689], 7 -> [2.814, 14.423].
    np.testing.assert_allclose(report.poisson_rate_interval(0, 1.0), (0.0, 3.689), atol=1e-3)
    np.testing.assert_allclose(report.poisson_rate_interval(7, 2.0), (2.814 / 2, 14.423 / 2), atol=1e-3)
    errors = np.abs(np.random.default_rng(1).normal(0.0, 10.0, 500))
    stored = {"n": errors.size, "mae_deg": errors.mean(), "rmse_deg": np.sqrt(np.mean(errors**2))}
    half = 1.959963984540054 * errors.std(ddof=1) / np.sqrt(errors.size)
    np.testing.assert_allclose(report.mae_interval(stored), (errors.mean() - half, errors.mean() + half), rtol=1e-12)


def test_the_auc_interval_covers_the_spread_of_simulated_aucs():
    """Hanley-McNeil's standard error against the spread of 400 binormal ROC-AUCs (rank formula)."""
    rng = np.random.default_rng(3)
    n_pos, n_neg = 150, 250
    aucs = []
    for _ in range(400):
        pos, neg = rng.normal(1.2, 1.0, n_pos), rng.normal(0.0, 1.0, n_neg)
        ranks = np.argsort(np.argsort(np.concatenate([pos, neg]))) + 1
        aucs.append((ranks[:n_pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
    mean = float(np.mean(aucs))
    low, high = report.auc_interval(mean, n_pos, n_neg)
    assert 0.8 < (high - low) / (2 * 1.959963984540054 * np.std(aucs)) < 1.25


def _manifest(tmp_path, results):
    entry = {
        "kind": "policy",
        "sha256": "ab" * 32,
        "env_id": "leakgym/PipeInspection-v4",
        "implementation_options": {"timing.kernel_layout": "robots_innermost"},
        "physics_digest": None,
        "detector": "pretrained",
        "detector_sha256": "cd" * 32,
        "trained_with": "0.1.0",
        "timesteps": 1000,
        "card": {"config": "configs/policy/p.yaml", "commit": "abc1234", "train_time_s": 12.4, "results": results},
    }
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps({"format": "leakgym.pretrained/1", "files": {"ppo.zip": entry}}))
    return path


def test_a_model_card_renders_its_manifest_fields_and_its_results_figures(tmp_path):
    (tmp_path / "policy_x.json").write_text(json.dumps(_record()))
    block = report.models_block(report.load_results(tmp_path), _manifest(tmp_path, ["policy_x"]))
    assert block[0] == "### Residual PPO speed policy (`ppo.zip`)"
    assert f"| SHA-256 | `{'ab' * 32}` |" in block
    assert "| implementation options | `timing.kernel_layout=robots_innermost` |" in block
    assert "| training time | 12 s |" in block
    assert f"| detector in the loop | `pretrained`, SHA-256 `{'cd' * 32}` |" in block
    assert "| matched filter | PPO | -1.23 [-2.00, -0.50] | 0.500 [0.400, 0.600] | 0.712 | 3.2 |" in block
    assert block[-1].startswith("- `benchmarks/results/policy_x.json`:")
    empty = report.models_block([], _manifest(tmp_path, []))
    assert "No held-out evaluation of this file is recorded yet." in empty


def test_a_card_naming_a_missing_result_is_refused_by_name(tmp_path):
    with pytest.raises(report.ResultFileError, match=r"ppo.zip: its card names the result 'gone'"):
        report.models_block([], _manifest(tmp_path, ["gone"]))


def _roundtrip_record():
    def cov(identified, covered, low, high):
        share = covered / identified if identified else float("nan")
        return {
            "draws": 3,
            "identified": identified,
            "covered": covered,
            "coverage": share,
            "coverage_interval_95": [low, high],
        }

    def side(rate, alarms):
        return {"detection_rate": rate, "false_alarms": alarms, "exceedance_mean": 0.02}

    return {
        **_record("identify_roundtrip"),
        "draws": 4,
        "seed": 10,
        "run_seconds": 8.0,
        "refused": [{"seed": 11, "error": "no tap excites the x axis"}],
        "coverage": {"wn1": cov(3, 2, 0.2077, 0.9385), "drift_std_per_sqrt_s": cov(0, 0, float("nan"), float("nan"))},
        "detector": {
            "draws": 3,
            "leaks": 48,
            "km": 0.5,
            "speeds_m_s": [0.3, 0.8],
            "diameter_mm": [0.7, 1.5],
            "true": side(0.5, 1),
            "identified": side(0.4375, 3),
            "detection_loss_mean": 0.0625,
            "detection_loss_interval_95": [-0.01, 0.135],
            "exceedance_ratio_median": 0.8,
        },
    }


def test_roundtrip_block_against_a_hand_written_table():
    assert report.roundtrip_block([_roundtrip_record()]) == [
        "Generated by `python -m benchmarks.report`: 4 hidden robots (seeds 10-13), 8 s leak-free runs.",
        "",
        "| parameter | identified | covered | coverage [95% CI] |",
        "|---|---|---|---|",
        "| `wn1` | 3/3 | 2 | 0.67 [0.21, 0.94] |",
        "| `drift_std_per_sqrt_s` | 0/3 | 0 | n/a [n/a, n/a] |",
        "",
        "- Identification refused 1 of the 4 draws (not counted in the coverage): "
        "seed 11: `no tap excites the x axis`.",
        "- Detector loss over 3 draws (48 leaks of 0.7-1.5 mm at 0.3 and 0.8 m/s): detection rate 0.500 calibrated "
        "on the true simulator, 0.438 on the identified one; loss +0.062 [95% CI -0.010, +0.135]; false alarms per "
        "km 2.0 true-calibrated, 6.0 identified-calibrated (over 0.50 km leak-free).",
        "- `benchmarks/results/identify_roundtrip.json`: `python train.py evaluate --policy P` at commit `0123456789` "
        "(CPU X, 2 cores, 2026-01-02)",
    ]
    two = _roundtrip_record()
    two["refused"] = [{"seed": 11, "error": "no tap"}, {"seed": 13, "error": "no tap"}]
    two["detector"] = None
    block = report.roundtrip_block([two])
    assert "- Identification refused 2 of the 4 draws (not counted in the coverage): seeds 11, 13: `no tap`." in block
    assert "- No draw compared detectors." in block
    assert report.roundtrip_block([_record()])[0].startswith("No result file holds these figures yet")


def test_a_result_names_its_command_as_a_user_would_retype_it(monkeypatch):
    import types

    from benchmarks import _result

    root = Path(_result.__file__).resolve().parent.parent
    monkeypatch.setattr(sys, "argv", [str(root / "benchmarks" / "bench_x.py"), "--quick"])
    monkeypatch.setitem(sys.modules, "__main__", types.SimpleNamespace(__spec__=None))
    assert _result._this_command() == "python benchmarks/bench_x.py --quick"
    spec = types.SimpleNamespace(name="benchmarks.bench_x")
    monkeypatch.setitem(sys.modules, "__main__", types.SimpleNamespace(__spec__=spec))
    assert _result._this_command() == "python -m benchmarks.bench_x --quick"


def _crlb_cell(leaks, bound, phi, fz):
    return {
        "leaks": leaks,
        "phi_bound_rms_deg": bound,
        "fz_bound_rms_rel": 0.05,
        "diameter_bound_rms_rel": 0.02,
        "detectors": {
            "leaknet": {"phi_rmse_deg": phi[0], "phi_ratio": phi[0] / bound, "fz_ratio": fz[0], "diameter_ratio": 3.0},
            "matched_filter": {"phi_rmse_deg": phi[1], "phi_ratio": phi[1] / bound, "fz_ratio": fz[1]},
        },
    }


def test_crlb_and_recrossed_blocks_against_hand_written_tables():
    cell = _crlb_cell(40, 2.0, (2.5, 4.0), (1.2, 1.5))
    estimation = {
        **cell,
        "by_diameter_mm": [{"range": [1.0, 1.5], **cell}, {"range": [1.5, 2.0], **_crlb_cell(0, 1.0, (1, 1), (1, 1))}],
        "by_diameter_speed": [{"diameter_mm": [1.0, 1.5], "by_speed_m_s": [{"range": [0.3, 0.5], **cell}]}],
        "phi_verdict": {
            "bound_range_deg": [0.5, 5.0],
            "max_ratio": 1.5,
            "min_leaks": 10,
            "cells": [{"diameter_mm": [1.0, 1.5], "speed_m_s": [0.3, 0.5]}],
            "detectors": {
                "leaknet": {"cells": 1, "within": 1, "worst_ratio": 1.25, "met": True},
                "matched_filter": {"cells": 1, "within": 0, "worst_ratio": 2.0, "met": False},
            },
        },
    }
    group = _genie_cell(12, 0.9, 0.9, {"leaknet": (0.29, 0.1, 0.8), "matched_filter": (0.7, 0.4, 0.9)})
    group["detectors"]["leaknet"]["phi_mae_deg"] = 31.25
    genie = {"estimation": estimation, "recrossed": group, "crossed_once": {**group, "leaks": 30}}
    record = {**_record("det"), "kind": "detector_evaluation", "metrics": {"splits": {"test": {"genie": genie}}}}
    block = report.genie_crlb_block([record])
    row = "40 | 2.00° | 2.50° (1.25x) | 4.00° (2.00x) | 5.0 % | 1.20x | 1.50x | 2.0 % | 3.00x |"
    assert f"| det | test (constant speeds) | all leaks | {row}" in block
    assert f"| det | test (constant speeds) | 1-1.5 mm | {row}" in block
    judged = row.replace("2.00° |", "2.00° * |", 1)
    assert f"| det | test (constant speeds) | 1-1.5 mm, 0.3-0.5 m/s | {judged}" in block
    assert not any("1.5-2 mm" in line for line in block)
    assert any(
        line.startswith("- det, test (constant speeds): cells of at least 10 leaks")
        and line.endswith("LeakNet 1 of 1 (met, worst 1.25x); matched filter 0 of 1 (not met, worst 2.00x)")
        for line in block
    )
    block = report.genie_recrossed_block([record])
    assert (
        "| det | test (constant speeds) | recrossed | 12 | 0.900 | 0.290 | 0.700 | 0.10 / 0.80 | 0.40 / 0.90 "
        "| 31.2° |  |" in block
    )
    assert any(line.startswith("| det | test (constant speeds) | passed once | 30 |") for line in block)
    assert report.genie_crlb_block([_record()])[0].startswith("No result file holds the bounds")
    assert report.genie_recrossed_block([_record()])[0].startswith("No result file holds recrossed leaks")
