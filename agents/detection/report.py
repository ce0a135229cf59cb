"""The detection table, in markdown, from ``evaluate-detector``'s ``metrics.json``.

``benchmarks/bench_detection_eval.py --run RUN`` writes it to ``RUN/eval/detection_table.md``
with the inference rate and training time it measures.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

MODEL, BASELINE = "leaknet", "matched_filter"


def _num(value: float | None, digits: int, unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}{unit}"


def _pair(
    model: float | None, baseline: float | None, digits: int, unit: str = "", higher_better: bool = True
) -> tuple[str, str]:
    """Two cells, the better one bold."""
    a, b = _num(model, digits, unit), _num(baseline, digits, unit)
    if a != "-" and b != "-" and model != baseline:
        if (model > baseline) == higher_better:
            a = f"**{a}**"
        else:
            b = f"**{b}**"
    return a, b


def _range(r, unit: str) -> str:
    return f"{r[0]:g}-{r[1]:g} {unit}"


def detection_table(
    metrics: Mapping[str, Any], inference_rate: float | None = None, train_minutes: float | None = None
) -> str:
    """Markdown table of LeakNet against the matched filter: detection, phi MAE by diameter,
    speed and pressure bin (test split), 90 % interval coverage, the policy-speed and OOD
    splits, the idealised split's RMSE against the Cramér-Rao bound per bin of the bound, false
    alarms per km, inference rate and training time."""
    rows: list[tuple[str, str, str]] = []

    def add(label: str, cells: tuple[str, str]) -> None:
        rows.append((label, *cells))

    splits = metrics.get("splits", {})
    test = splits.get("test", {}).get("methods", {})
    m, f = test.get(MODEL, {}), test.get(BASELINE, {})
    if m:
        add("ROC-AUC, all leaks", _pair(m["roc_auc"], f.get("roc_auc"), 3))
        add("ROC-AUC, leaks >= 2 mm at >= 2 bar", _pair(m["subset"]["roc_auc"], f.get("subset", {}).get("roc_auc"), 4))
        add(
            "phi MAE, all leaks",
            _pair(
                m["phi"]["all"]["mae_deg"], f.get("phi", {}).get("all", {}).get("mae_deg"), 2, "°", higher_better=False
            ),
        )
        for key, unit, name in (
            ("by_diameter_mm", "mm", "diameter"),
            ("by_speed_m_s", "m/s", "speed"),
            ("by_pressure_bar", "bar", "pressure"),
        ):
            fb = f.get("phi", {}).get(key, [{}] * len(m["phi"][key]))
            for mb, bb in zip(m["phi"][key], fb):
                if mb["n"]:
                    add(
                        f"phi MAE, {name} {_range(mb['range'], unit)} (n {mb['n']})",
                        _pair(mb["mae_deg"], bb.get("mae_deg"), 2, "°", higher_better=False),
                    )
        large_m, large_f = m["phi"].get("from_diameter"), f.get("phi", {}).get("from_diameter", {})
        if large_m:
            low = f"{large_m['min_diameter_mm']:g} mm"
            for key, unit, name in (("by_speed_m_s", "m/s", "speed"), ("by_pressure_bar", "bar", "pressure")):
                fb = large_f.get(key, [{}] * len(large_m[key]))
                for mb, bb in zip(large_m[key], fb):
                    if mb["n"]:
                        add(
                            f"phi MAE, leaks >= {low}, {name} {_range(mb['range'], unit)} (n {mb['n']})",
                            _pair(mb["mae_deg"], bb.get("mae_deg"), 2, "°", higher_better=False),
                        )
        interval = m.get("phi_interval_90")
        if interval:
            cov = [f"{_range(b['range'], 'mm')}: {b['coverage']:.3f}" for b in interval["by_diameter_mm"] if b["n"]]
            rows.append(("90 % angle-interval coverage (target 0.85-0.95 from 2 mm)", "; ".join(cov), ""))
    for split, title in (
        ("policy", "policy-speed split"),
        ("ood", "OOD split (drum spread 4x, noise 2x, unseen speeds)"),
    ):
        block = splits.get(split, {}).get("methods", {})
        if MODEL not in block:
            continue
        sm, sf = block[MODEL], block.get(BASELINE, {})
        add(f"{title}: ROC-AUC, all leaks", _pair(sm["roc_auc"], sf.get("roc_auc"), 3))
        add(
            f"{title}, >= 2 mm at >= 2 bar: ROC-AUC",
            _pair(sm["subset"]["roc_auc"], sf.get("subset", {}).get("roc_auc"), 4),
        )
        add(
            f"{title}, >= 2 mm at >= 2 bar: phi MAE",
            _pair(
                sm["subset"]["phi"]["mae_deg"],
                sf.get("subset", {}).get("phi", {}).get("mae_deg"),
                2,
                "°",
                higher_better=False,
            ),
        )
    ideal = metrics.get("ideal", {}).get("methods", {})
    if MODEL in ideal and "by_bound_deg" in ideal[MODEL]:
        fb = ideal.get(BASELINE, {}).get("by_bound_deg", [{}] * len(ideal[MODEL]["by_bound_deg"]))
        for mb, bb in zip(ideal[MODEL]["by_bound_deg"], fb):
            if mb["n"] >= 5:
                add(
                    f"white noise only, bound {_range(mb['bound_deg'], 'deg')} (n {mb['n']}): phi RMSE / bound "
                    f"(target <= 1.41 for 0.5-5 deg)",
                    _pair(_ratio(mb), _ratio(bb), 2, "x", higher_better=False),
                )
    refined = metrics.get("ideal", {}).get("refined", {})
    if "leaknet_ml" in refined:
        fb = refined.get("matched_filter_ml", {}).get("by_bound_deg", [{}] * len(refined["leaknet_ml"]["by_bound_deg"]))
        for mb, bb in zip(refined["leaknet_ml"]["by_bound_deg"], fb):
            if mb["n"] >= 5:
                add(
                    f"white noise only, with the maximum-likelihood refit (refine_ml; the filter calibrated on the "
                    f"white noise), bound {_range(mb['bound_deg'], 'deg')} (n {mb['n']}): phi RMSE / bound",
                    _pair(_ratio(mb), _ratio(bb), 2, "x", higher_better=False),
                )
    fa = metrics.get("false_alarms_per_km", {})
    if MODEL in fa:
        add(
            "false alarms per km on leak-free pipe (in the environment)",
            _pair(
                fa[MODEL]["false_alarms_per_km"],
                fa.get(BASELINE, {}).get("false_alarms_per_km"),
                1,
                higher_better=False,
            ),
        )
    if inference_rate is not None:
        rows.append(("inference, windows/s (matched-filter inputs included)", f"{inference_rate:,.0f}", ""))
    if train_minutes is not None:
        rows.append(("training time", f"{train_minutes:.1f} min", ""))
    lines = ["| test split (constant speeds) unless stated | LeakNet | matched filter |", "|---|---:|---:|"]
    lines += [f"| {label} | {a} | {b} |" for label, a, b in rows]
    return "\n".join(lines) + "\n"


def _ratio(b: Mapping[str, Any]) -> float | None:
    rmse, bound = b.get("rmse_deg"), b.get("bound_rmse_deg")
    if rmse is None or bound is None or not bound or not math.isfinite(rmse):
        return None
    return rmse / bound
