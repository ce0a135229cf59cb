"""Evaluation bins (diameter and pressure from the data's ranges, the bound bins of the idealised
split) and the detection table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from leakgym.datasets.config import dataset_config
from leakgym_agents.detection.evaluate import bin_edges, split_bins
from leakgym_agents.detection.metrics import bound_bins
from leakgym_agents.detection.report import detection_table

TINY = Path(__file__).resolve().parents[1] / "configs" / "dataset" / "tiny.yaml"


def test_bins_start_at_the_datas_smallest_leak():
    assert bin_edges(0.5, 3.0, (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)) == (0.5, 1.0, 1.5, 2.0, 3.0)
    assert bin_edges(1.0, 8.0, (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)) == (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
    v1 = split_bins(dataset_config(TINY), "test")
    assert v1["diameter_mm"] == (0.5, 1.0, 1.5, 2.0, 3.0) and v1["pressure_bar"] == (2.0, 3.0, 4.0, 5.0, 6.0)
    v0 = split_bins(dataset_config(TINY, env_version="v0"), "test")
    assert v0["diameter_mm"] == (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)


def test_bound_bins_compare_the_rmse_with_the_bound():
    rng = np.random.default_rng(0)
    bound = np.repeat([0.3, 2.0], 4000)
    err = rng.standard_normal(bound.size) * bound * np.where(bound < 1.0, 1.0, 2.0)  # efficient, then 2x
    bins = {tuple(b["bound_deg"]): b for b in bound_bins(bound, err)}
    assert bins[(0.2, 0.5)]["n"] == 4000 and bins[(0.2, 0.5)]["efficiency"] == pytest.approx(1.0, abs=0.03)
    assert bins[(2.0, 5.0)]["variance_efficiency"] == pytest.approx(0.25, abs=0.02)
    assert bins[(0.5, 1.0)]["n"] == 0 and np.isnan(bins[(0.5, 1.0)]["rmse_deg"])


def test_the_detection_table_bolds_the_better_method():
    phi = {
        "all": {"mae_deg": 3.0},
        "by_diameter_mm": [{"range": [0.5, 1.0], "n": 10, "mae_deg": 20.0}],
        "by_speed_m_s": [],
        "by_pressure_bar": [],
    }
    base = {
        "roc_auc": 0.8,
        "subset": {"roc_auc": 0.99, "phi": {"mae_deg": 2.0}},
        "phi": {**phi, "by_diameter_mm": [{"range": [0.5, 1.0], "n": 10, "mae_deg": 15.0}]},
    }
    model = {
        "roc_auc": 0.9,
        "subset": {"roc_auc": 0.98, "phi": {"mae_deg": 1.0}},
        "phi": {
            **phi,
            "from_diameter": {
                "min_diameter_mm": 1.5,
                "by_pressure_bar": [],
                "by_speed_m_s": [{"range": [0.1, 0.3], "n": 7, "mae_deg": 4.0}],
            },
        },
    }
    base["phi"]["from_diameter"] = {
        "min_diameter_mm": 1.5,
        "by_pressure_bar": [],
        "by_speed_m_s": [{"range": [0.1, 0.3], "n": 7, "mae_deg": 5.0}],
    }
    metrics = {
        "splits": {"test": {"methods": {"leaknet": model, "matched_filter": base}}},
        "false_alarms_per_km": {
            "leaknet": {"false_alarms_per_km": 2.0},
            "matched_filter": {"false_alarms_per_km": 80.0},
        },
    }
    metrics["ideal"] = {
        "refined": {
            "leaknet_ml": {
                "by_bound_deg": [{"bound_deg": [0.5, 1.0], "n": 9, "rmse_deg": 0.8, "bound_rmse_deg": 0.75}]
            },
            "matched_filter_ml": {
                "by_bound_deg": [{"bound_deg": [0.5, 1.0], "n": 9, "rmse_deg": 0.9, "bound_rmse_deg": 0.75}]
            },
        }
    }
    table = detection_table(metrics, inference_rate=60_000.0, train_minutes=4.2)
    lines = table.splitlines()
    assert lines[0].startswith("| test split") and lines[1] == "|---|---:|---:|"
    assert "| ROC-AUC, all leaks | **0.900** | 0.800 |" in lines
    assert "| phi MAE, diameter 0.5-1 mm (n 10) | 20.00° | **15.00°** |" in lines
    assert "| phi MAE, leaks >= 1.5 mm, speed 0.1-0.3 m/s (n 7) | **4.00°** | 5.00° |" in lines
    assert any(
        "maximum-likelihood refit" in line and "0.5-1 deg (n 9)" in line and "| **1.07x** | 1.20x |" in line
        for line in lines
    )
    assert any("false alarms per km" in line and "**2.0**" in line for line in lines)
    assert "| inference, windows/s (matched-filter inputs included) | 60,000 |  |" in lines
