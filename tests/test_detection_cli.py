"""The learned-detection CLI end to end on the tiny configs (dataset -> classifier ->
evaluate-detector, each in a subprocess), its errors, and the evaluation's use of the bound."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from leakgym_agents.detection.evaluate import events, ideal_metrics
from leakgym_agents.cli import main
from leakgym.datasets.generate import generate_dataset
from leakgym.datasets.storage import load_dataset
from leakgym.estimation.crb import phi_fz_crb

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    if check and result.returncode != 0:
        raise AssertionError(f"train.py {' '.join(args)} failed ({result.returncode}):\n{result.stderr[-3000:]}")
    return result


@pytest.mark.slow
def test_dataset_classifier_evaluate_end_to_end(tmp_path):
    data, runs = tmp_path / "data", tmp_path / "run"
    out = run("dataset", "--config", "configs/dataset/tiny.yaml", "--out", str(data), "--no-progress", "--verify")
    assert "traces/s" in out.stdout and (data / "manifest.json").is_file()
    out = run(
        "classifier",
        "--config",
        "configs/classifier/tiny.yaml",
        "--data",
        str(data),
        "--out",
        str(runs),
        "--no-progress",
        "--set",
        "training.epochs=2",
    )
    assert "best epoch" in out.stdout
    assert {"best.pt", "last.pt", "history.json", "summary.json"} <= {p.name for p in runs.iterdir()}
    out = run(
        "evaluate-detector",
        "--checkpoint",
        str(runs / "best.pt"),
        "--data",
        str(data),
        "--out",
        str(runs / "eval"),
        "--baselines",
        "",
        "--km-distance",
        "20",
        "--km-speed",
        "1.0",
        "--km-envs",
        "4",
        "--crb-traces",
        "12",
        "--genie-noise-traces",
        "32",
        "--genie-speed-bins",
        "2",
        "--no-progress",
    )
    assert "leaknet" in out.stdout and "genie bound" in out.stdout
    metrics = json.loads((runs / "eval" / "metrics.json").read_text())
    test = metrics["splits"]["test"]["methods"]["leaknet"]
    assert 0.0 <= test["roc_auc"] <= 1.0 and set(test["detection_rate_at_false_positive_rate"]) == {
        "0.1",
        "0.01",
        "0.001",
    }
    assert {"mae_deg", "rmse_deg"} <= set(test["phi"]["all"])
    # Diameter bins start at the data's smallest leak (v1: 0.5-3 mm).
    assert [b["range"] for b in test["phi"]["by_diameter_mm"]] == [[0.5, 1.0], [1.0, 1.5], [1.5, 2.0], [2.0, 3.0]]
    assert "false_positive_rate_deposit" in test["at_threshold"] and "log_rmse" in test["fz"]["all"]
    assert test["false_alarms_per_km"] == metrics["false_alarms_per_km"]["leaknet"]["false_alarms_per_km"]
    assert metrics["false_alarms_per_km"]["leaknet"]["km"] >= 0.02
    assert "ood" in metrics["splits"] and metrics["inference"]["leaknet"]["windows_per_s"] > 0
    ideal = metrics["ideal"]["methods"]["leaknet"]
    assert ideal["traces"] > 0 and ideal["bound_rmse_deg"] > 0 and ideal["mid_snr"]["n"] > 0
    refined = metrics["ideal"]["refined"]
    assert set(refined) == {"leaknet_ml"} and refined["leaknet_ml"]["traces"] > 0
    genie = metrics["splits"]["test"]["genie"]
    assert genie["traces"] == metrics["splits"]["test"]["methods"]["leaknet"]["traces"]
    assert 0.0 <= genie["detectors"]["leaknet"]["genie_recall"] <= 1.0 and 0.0 <= genie["roc_auc"] <= 1.0
    assert len(genie["noise_model"]["speed_edges_m_s"]) == 3
    # The angle and size against their bounds under the same noise model, and recrossed leaks.
    est = genie["estimation"]
    assert est["leaks"] == genie["leaks"] and est["phi_bound_rms_deg"] > 0
    assert est["detectors"]["leaknet"]["phi_ratio"] > 0 and "diameter_ratio" in est["detectors"]["leaknet"]
    assert {"recrossed", "crossed_once"} <= set(genie) and "pipe-noise CRLB" in out.stdout
    for name in (
        "roc.png",
        "phi_error_vs_snr.png",
        "confusion_by_kind.png",
        "example_traces.png",
        "genie_recall_vs_speed.png",
    ):
        assert (runs / "eval" / name).read_bytes()[:8] == PNG


@pytest.mark.parametrize(
    "args, message",
    [
        (
            [
                "dataset",
                "--config",
                "configs/dataset/tiny.yaml",
                "--out",
                "{tmp}/d",
                "--set",
                "sampling.speedrange=[1,2]",
            ],
            "sampling.speedrange",
        ),
        (
            ["classifier", "--config", "configs/classifier/tiny.yaml", "--data", "{tmp}/nothing", "--out", "{tmp}/r"],
            "does not exist",
        ),
        (
            [
                "classifier",
                "--config",
                "configs/classifier/tiny.yaml",
                "--data",
                "{tmp}",
                "--out",
                "{tmp}/r",
                "--set",
                "training.batch_size=one",
            ],
            "training.batch_size must be an integer",
        ),
        (
            ["evaluate-detector", "--checkpoint", "{tmp}/missing.pt", "--data", "{tmp}", "--out", "{tmp}/e"],
            "does not exist",
        ),
        (
            [
                "evaluate-detector",
                "--checkpoint",
                "{tmp}/missing.pt",
                "--data",
                "{tmp}",
                "--out",
                "{tmp}/e",
                "--standstill-speed",
                "-0.01",
            ],
            "standstill_speed must be >= 0",
        ),
    ],
)
def test_errors_name_the_problem_and_exit_2(tmp_path, capsys, args, message):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in args]) == 2
    assert message in capsys.readouterr().err


def test_help_lists_the_options(capsys):
    for command, option in (
        ("dataset", "--seed"),
        ("classifier", "--resume"),
        ("evaluate-detector", "--km-distance"),
        ("evaluate-detector", "--standstill-speed"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main([command, "--help"])
        assert exit_.value.code == 0
        text = capsys.readouterr().out
        assert option in text and "example:" in text


def test_evaluation_compares_against_the_cramer_rao_bound(tmp_path):
    """The ideal block's bound is the estimation package's bound for the very window each
    trace's chosen call saw, and efficiency is bound / RMSE per SNR bin."""
    generate_dataset(ROOT / "configs" / "dataset" / "tiny.yaml", tmp_path / "d", seed=2, progress=False)
    dataset = load_dataset(tmp_path / "d")
    split = dataset.split("ideal")
    params = dataset.simulator_params("ideal")
    rows = np.arange(8)
    calls = np.ones((8, split.calls))
    calls[:, 1] = 2.0  # every trace's strongest call is call 1
    truth = np.asarray(split["phi"][rows], dtype=np.float64)
    error = np.radians(np.linspace(-3.0, 3.0, 8))
    outputs = {
        "score": calls,
        "phi": (truth + error)[:, None].repeat(split.calls, 1),
        "size": np.ones_like(calls),
        "lag": np.full_like(calls, 10.0),
    }
    ev = events(outputs, split.stride)
    result = ideal_metrics(split, rows, ev, params, split.window_samples)
    lag = np.asarray(split["event_sample"][rows]) - split.stride
    phi_std, _ = phi_fz_crb(
        params,
        truth,
        np.asarray(split["fz_peak"][rows], dtype=np.float64),
        np.asarray(split["speed"][rows][:, 0], dtype=np.float64),
        np.asarray(split["diameter"][rows], dtype=np.float64),
        window_samples=split.window_samples,
        event_sample=lag,
        unknown_time=True,
    )
    assert result["traces"] == 8
    expected = math.degrees(math.sqrt(np.mean(phi_std**2)))
    assert result["bound_rmse_deg"] == pytest.approx(expected, rel=1e-9)
    assert result["phi"]["rmse_deg"] == pytest.approx(math.sqrt(np.mean(np.linspace(-3, 3, 8) ** 2)), rel=1e-6)
    for b in result["bins"]:
        if b["n"]:
            assert b["efficiency"] == pytest.approx(b["bound_rmse_deg"] / b["rmse_deg"], rel=1e-9)
