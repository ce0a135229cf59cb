"""Render the README's tables and the docs' leaderboard from the result files in ``benchmarks/results/``.

Run ``python -m benchmarks.report`` after adding or replacing a result file: it rewrites the
text between ``<!-- results:start -->`` and ``<!-- results:end -->`` in ``README.md``, between
``<!-- leaderboard:start -->`` and ``<!-- leaderboard:end -->`` in ``docs/benchmarks.md``, the
detectors against the genie bound between ``<!-- genie:start -->`` and ``<!-- genie:end -->``
in ``docs/detection_bound.md`` (and there the angle and size against their Cramér-Rao bounds
under the pipe noise between ``<!-- genie-crlb:start -->`` and ``<!-- genie-crlb:end -->``, and
the recrossed leaks between ``<!-- genie-recrossed:start -->`` and
``<!-- genie-recrossed:end -->``), the physics page's envelope table between
``<!-- envelope:start -->`` and ``<!-- envelope:end -->`` in ``docs/physics.md``, the
identification round trip between ``<!-- roundtrip:start -->`` and ``<!-- roundtrip:end -->`` in
``docs/calibrate.md``, the README's table of environments between
``<!-- environments:start -->`` and ``<!-- environments:end -->`` from
``leakgym.envs.registry.ENV_TABLE``, and the leaderboard of ``docs/leaderboard.md`` between
``<!-- rows:start -->`` and ``<!-- rows:end -->`` from the row files of
``benchmarks/results/leaderboard/`` (:mod:`leakgym.benchmark.protocol`), and the shipped models'
cards between ``<!-- models:start -->`` and ``<!-- models:end -->`` in ``docs/models.md`` (from
``leakgym/pretrained/manifest.json`` and the result files each card names). ``--check`` writes
nothing and fails if any of them differs from what it would write. Every figure comes from a
JSON file that names its command, commit and machine
(``benchmarks/_result.py``); a file without them is refused by name.

``--add KIND NAME PATH --command CMD`` turns the JSON a command wrote (``train.py evaluate``'s
``evaluation.json``: kind ``policy_evaluation``; ``train.py evaluate-detector``'s
``metrics.json``: kind ``detector_evaluation``) into ``benchmarks/results/NAME.json`` with this
checkout's commit and this machine's block, then renders; run it on the machine that ran CMD.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

from leakgym.io.atomic import atomic_write_bytes

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
REQUIRED = ("name", "command", "commit", "machine")
# (file, start marker, end marker, the function that renders the block from the result records)
TARGETS = (
    ("README.md", "<!-- results:start -->", "<!-- results:end -->", "readme_block"),
    ("README.md", "<!-- environments:start -->", "<!-- environments:end -->", "environments_block"),
    ("docs/benchmarks.md", "<!-- leaderboard:start -->", "<!-- leaderboard:end -->", "leaderboard_block"),
    ("docs/detection_bound.md", "<!-- genie:start -->", "<!-- genie:end -->", "genie_block"),
    ("docs/detection_bound.md", "<!-- genie-crlb:start -->", "<!-- genie-crlb:end -->", "genie_crlb_block"),
    (
        "docs/detection_bound.md",
        "<!-- genie-recrossed:start -->",
        "<!-- genie-recrossed:end -->",
        "genie_recrossed_block",
    ),
    ("docs/leaderboard.md", "<!-- rows:start -->", "<!-- rows:end -->", "rows_block"),
    ("docs/physics.md", "<!-- envelope:start -->", "<!-- envelope:end -->", "envelope_block"),
    ("docs/models.md", "<!-- models:start -->", "<!-- models:end -->", "models_block"),
    ("docs/calibrate.md", "<!-- roundtrip:start -->", "<!-- roundtrip:end -->", "roundtrip_block"),
)
MANIFEST = ROOT / "leakgym" / "pretrained" / "manifest.json"
Z95 = 1.959963984540054  # two-sided 95 % normal quantile
ROWS = "leaderboard"  # the leaderboard's row files: a folder of the results folder (rows_block's input)
# Rows of a policy table, in order: an evaluation's own policy names, then the best constant speed.
POLICY_ROWS = ("PPO", "heuristic", "oracle")
DETECTOR_NAMES = {"pretrained": "shipped LeakNet", "matched_filter": "matched filter", None: "matched filter"}


def docs_url(page: str = "") -> str:
    """The address of the docs page ``page`` (``"benchmarks"`` for ``docs/benchmarks.md``; ``""`` for the
    home page) on the site named by ``mkdocs.yml``'s ``site_url``."""
    found = re.search(r"^site_url:\s*(\S+)\s*$", (ROOT / "mkdocs.yml").read_text(), flags=re.MULTILINE)
    if found is None:
        raise ValueError("mkdocs.yml: site_url is missing")
    return found.group(1).rstrip("/") + "/" + (f"{page}/" if page else "")


class ResultFileError(ValueError):
    """A result file that is not JSON or lacks the fields every result names."""


def load_results(directory: Path = RESULTS) -> list[dict[str, Any]]:
    """Every ``*.json`` result in ``directory`` (not its subfolders), sorted by name, checked."""
    records = []
    for path in sorted(directory.glob("*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ResultFileError(f"{path}: not a readable JSON result file ({exc})") from exc
        missing = [key for key in REQUIRED if not isinstance(record, dict) or key not in record]
        if missing:
            raise ResultFileError(f"{path}: result file lacks {', '.join(missing)}")
        if record["name"] != path.stem:
            raise ResultFileError(f"{path}: name {record['name']!r} differs from the file name {path.stem!r}")
        records.append(record)
    return records


def interval(stat: dict[str, float], digits: int) -> str:
    """``mean [low, high]`` of a bootstrap statistic, rounded to ``digits``."""
    return f"{stat['mean']:.{digits}f} [{stat['low']:.{digits}f}, {stat['high']:.{digits}f}]"


def machine_text(machine: dict[str, Any]) -> str:
    """A short description of a machine block: CPU, cores, date."""
    cpu = machine.get("cpu_model") or machine.get("description") or "unknown CPU"
    cores = machine.get("cores")
    date = str(machine.get("date") or "")[:10]
    return f"{cpu}, {cores} cores, {date}" if cores else f"{cpu}, {date}"


def source_line(record: dict[str, Any]) -> str:
    """Where a table's figures come from: file, command, commit and machine."""
    commit = (record["commit"] or "unknown")[:10]
    return (
        f"`benchmarks/results/{record['name']}.json`: `{record['command']}` at commit `{commit}` "
        f"({machine_text(record['machine'])})"
    )


def policy_rows(evaluation: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """``(label, metrics)`` of the learned policy, the heuristic, the oracle and the best constant speed."""
    policies = evaluation["policies"]
    rows = [(name, policies[name]) for name in POLICY_ROWS if name in policies]
    best = evaluation.get("dominance", {}).get("PPO", {}).get("best_constant")
    if best in policies:
        rows.append((f"best constant ({best.removeprefix('constant ')})", policies[best]))
    return rows


def policy_table(records: list[dict[str, Any]]) -> list[str]:
    """One table of every policy evaluation: return, recall, effective speed and false alarms."""
    lines = [
        "| detector in the loop | policy | return [95% CI] | recall [95% CI] | eff. speed m/s | FA/km |",
        "|---|---|---|---|---|---|",
    ]
    for record in records:
        evaluation = record["evaluation"]
        detector = DETECTOR_NAMES.get(evaluation.get("detector"), str(evaluation.get("detector")))
        for label, metrics in policy_rows(evaluation):
            lines.append(
                f"| {detector} | {label} | {interval(metrics['return'], 2)} | {interval(metrics['recall'], 3)} "
                f"| {metrics['effective_speed_m_s']['mean']:.3f} | {metrics['false_alarms_per_km']['mean']:.1f} |"
            )
    return lines


DETECTOR_SPLITS = {"test": "test (constant speeds)", "policy": "policy speeds", "ood": "off-distribution"}
DETECTOR_METHODS = {"leaknet": "LeakNet", "matched_filter": "matched filter"}


def detector_table(records: list[dict[str, Any]]) -> list[str]:
    """Per detector and split: ROC-AUC and the angle's mean absolute error, over all leaks and over the
    subset of large leaks at high pressure; false alarms per km on leak-free pipe in the environment."""
    lines = [
        "| detector | split | ROC-AUC | phi MAE | subset | ROC-AUC, subset | phi MAE, subset | FA/km |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for record in records:
        metrics = record["metrics"]
        for method, label in DETECTOR_METHODS.items():
            fa = metrics.get("false_alarms_per_km", {}).get(method, {}).get("false_alarms_per_km")
            for split, split_label in DETECTOR_SPLITS.items():
                row = metrics["splits"].get(split, {}).get("methods", {}).get(method)
                if row is None:
                    continue
                sub = row["subset"]
                fa_text = f"{fa:.1f}" if fa is not None and split == "test" else ""
                lines.append(
                    f"| {label} | {split_label} | {row['roc_auc']:.3f} | {row['phi']['all']['mae_deg']:.2f}° "
                    f"| >= {sub['min_diameter_mm']:g} mm at >= {sub['min_pressure_bar']:g} bar "
                    f"| {sub['roc_auc']:.4f} | {sub['phi']['mae_deg']:.2f}° | {fa_text} |"
                )
    return lines


def _genie_cells(cell: dict[str, Any]) -> str:
    """ROC-AUC (genie measured / Gaussian, each detector) and recall (each detector against the
    genie at its false-positive rate) of one bin of an evaluation's genie block."""
    parts = [f"{cell['leaks']}", f"{cell['roc_auc']:.3f} / {cell['gaussian_roc_auc']:.3f}"]
    parts.append(f"{cell['white_roc_auc']:.3f}" if "white_roc_auc" in cell else "")
    for method in DETECTOR_METHODS:
        d = cell["detectors"].get(method)
        parts.append("" if d is None else f"{d['roc_auc']:.3f}")
    for method in DETECTOR_METHODS:
        d = cell["detectors"].get(method)
        parts.append("" if d is None else f"{d['recall']:.2f} / {d['genie_recall']:.2f}")
    return " | ".join(parts)


def genie_table(records: list[dict[str, Any]]) -> list[str]:
    """Per split and diameter bin, and per diameter x passing-speed bin on the test split: the
    genie's ROC-AUC beside the detectors', and each detector's recall at its own threshold
    beside the genie's at the same false-positive rate."""
    labels = list(DETECTOR_METHODS.values())
    head = (
        "| result | split | bin | leaks | ROC-AUC genie / Gaussian | ROC-AUC genie ignoring colour | "
        + " | ".join(f"ROC-AUC {label}" for label in labels)
        + " | "
        + " | ".join(f"recall {label} / genie" for label in labels)
        + " |"
    )
    lines = [head, "|" + "---|" * (6 + 2 * len(labels))]
    for record in records:
        for split, split_label in DETECTOR_SPLITS.items():
            genie = record["metrics"]["splits"].get(split, {}).get("genie")
            if not genie:
                continue
            prefix = f"| {record['name']} | {split_label}"
            lines.append(f"{prefix} | all leaks | {_genie_cells(genie)} |")
            for cell in genie["by_diameter_mm"]:
                if cell["leaks"]:
                    lo, hi = cell["range"]
                    lines.append(f"{prefix} | {lo:g}-{hi:g} mm | {_genie_cells(cell)} |")
            if split != "test":
                continue
            for row in genie["by_diameter_speed"]:
                for cell in row["by_speed_m_s"]:
                    if cell["leaks"]:
                        (dlo, dhi), (vlo, vhi) = row["diameter_mm"], cell["range"]
                        lines.append(f"{prefix} | {dlo:g}-{dhi:g} mm, {vlo:g}-{vhi:g} m/s | {_genie_cells(cell)} |")
    return lines


def genie_block(records: list[dict[str, Any]]) -> list[str]:
    """The detection-bound page's table, from the detector evaluations that hold the genie bound."""
    with_genie = [
        r
        for r in of_kind(records, "detector_evaluation")
        if any(block.get("genie") for block in r["metrics"].get("splits", {}).values())
    ]
    if not with_genie:
        return [
            "No result file holds the genie bound yet. Add an evaluation's `metrics.json` with "
            "`python -m benchmarks.report --add detector_evaluation NAME PATH --command CMD`."
        ]
    lines = [
        "Generated by `python -m benchmarks.report` from the result files. Recall: each detector at "
        "its own threshold / the genie at that detector's false-positive rate.",
        "",
        *genie_table(with_genie),
        "",
    ]
    return lines + [f"- {source_line(record)}" for record in with_genie]


def _records_with(records: list[dict[str, Any]], key: str) -> list[dict[str, Any]]:
    """The detector evaluations whose genie block holds ``key`` in some split."""
    return [
        r
        for r in of_kind(records, "detector_evaluation")
        if any((block.get("genie") or {}).get(key) for block in r["metrics"].get("splits", {}).values())
    ]


def _ratio_text(value: float | None, rmse: float | None = None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return ""
    return f"{value:.2f}x" if rmse is None else f"{rmse:.{digits}f}° ({value:.2f}x)"


def _crlb_cells(cell: dict[str, Any], judged: bool) -> str:
    """Bounds and each detector's RMSE against them in one bin of an estimation block."""
    parts = [
        str(cell["leaks"]),
        f"{cell['phi_bound_rms_deg']:.2f}°" + (" *" if judged else ""),
    ]
    for method in DETECTOR_METHODS:
        d = cell["detectors"].get(method)
        parts.append("" if d is None else _ratio_text(d["phi_ratio"], d["phi_rmse_deg"]))
    parts.append(f"{100 * cell['fz_bound_rms_rel']:.1f} %")
    for method in DETECTOR_METHODS:
        d = cell["detectors"].get(method) or {}
        parts.append(_ratio_text(d.get("fz_ratio")))
    parts.append(f"{100 * cell['diameter_bound_rms_rel']:.1f} %")
    parts.append(_ratio_text((cell["detectors"].get("leaknet") or {}).get("diameter_ratio")))
    return " | ".join(parts)


def genie_crlb_table(records: list[dict[str, Any]]) -> list[str]:
    """Per split (all leaks, diameter bins) and on the test split per diameter x passing-speed
    cell: the Cramér-Rao bounds under the pipe noise beside each detector's RMSE and its ratio
    to them; then each detector's verdict on the cells whose angle bound is in the target range."""
    labels = list(DETECTOR_METHODS.values())
    lines = [
        "| result | split | bin | leaks | phi bound | "
        + " | ".join(f"phi RMSE {label} (/ bound)" for label in labels)
        + " | F_z bound | "
        + " | ".join(f"F_z RMSE / bound, {label}" for label in labels)
        + " | diameter bound | diameter RMSE / bound, LeakNet |",
        "|" + "---|" * (8 + 2 * len(labels)),
    ]
    verdicts = []
    for record in records:
        for split, split_label in DETECTOR_SPLITS.items():
            est = ((record["metrics"]["splits"].get(split) or {}).get("genie") or {}).get("estimation")
            if not est:
                continue
            verdict = est["phi_verdict"]
            judged = {(tuple(c["diameter_mm"]), tuple(c["speed_m_s"])) for c in verdict["cells"]}
            prefix = f"| {record['name']} | {split_label}"
            lines.append(f"{prefix} | all leaks | {_crlb_cells(est, False)} |")
            for cell in est["by_diameter_mm"]:
                if cell["leaks"]:
                    lo, hi = cell["range"]
                    lines.append(f"{prefix} | {lo:g}-{hi:g} mm | {_crlb_cells(cell, False)} |")
            if split == "test":
                for row in est["by_diameter_speed"]:
                    for cell in row["by_speed_m_s"]:
                        if cell["leaks"]:
                            (dlo, dhi), (vlo, vhi) = row["diameter_mm"], cell["range"]
                            mark = (tuple(row["diameter_mm"]), tuple(cell["range"])) in judged
                            lines.append(
                                f"{prefix} | {dlo:g}-{dhi:g} mm, {vlo:g}-{vhi:g} m/s | {_crlb_cells(cell, mark)} |"
                            )
            lo, hi = verdict["bound_range_deg"]
            parts = []
            for method, label in DETECTOR_METHODS.items():
                v = verdict["detectors"].get(method)
                if v is None:
                    continue
                state = "no such cells" if v["met"] is None else ("met" if v["met"] else "not met")
                worst = "" if v["met"] is None else f", worst {v['worst_ratio']:.2f}x"
                parts.append(f"{label} {v['within']} of {v['cells']} ({state}{worst})")
            verdicts.append(
                f"- {record['name']}, {split_label}: cells of at least {verdict['min_leaks']} leaks with a phi "
                f"bound of {lo:g}-{hi:g}° whose RMSE is within {verdict['max_ratio']:g}x of it: " + "; ".join(parts)
            )
    return lines + [""] + verdicts


def genie_crlb_block(records: list[dict[str, Any]]) -> list[str]:
    """The detection-bound page's table of the angle and size against their bounds under the pipe noise."""
    with_bounds = _records_with(records, "estimation")
    if not with_bounds:
        return [
            "No result file holds the bounds under the pipe noise yet (`evaluate-detector` writes them "
            "under `splits.<split>.genie.estimation`). Add one with "
            "`python -m benchmarks.report --add detector_evaluation NAME PATH --command CMD`."
        ]
    lines = [
        "Generated by `python -m benchmarks.report` from the result files. RMSE over the bin's leaks, "
        "in brackets its ratio to the RMS of their bounds; sizes as the RMS of `ln(estimate / truth)` "
        "against the bound on it. `*`: a cell the verdict judges.",
        "",
        *genie_crlb_table(with_bounds),
        "",
    ]
    return lines + [f"- {source_line(record)}" for record in with_bounds]


def genie_recrossed_block(records: list[dict[str, Any]]) -> list[str]:
    """The detection-bound page's table of recrossed leaks against leaks passed once, per split that holds them."""
    with_groups = _records_with(records, "recrossed")
    rows = []
    for record in with_groups:
        for split, split_label in DETECTOR_SPLITS.items():
            genie = (record["metrics"]["splits"].get(split) or {}).get("genie") or {}
            if not (genie.get("recrossed") or {}).get("leaks"):
                continue
            for key, label in (("recrossed", "recrossed"), ("crossed_once", "passed once")):
                cell = genie[key]
                parts = [str(cell["leaks"]), f"{cell['roc_auc']:.3f}"]
                for method in DETECTOR_METHODS:
                    d = cell["detectors"].get(method)
                    parts.append("" if d is None else f"{d['roc_auc']:.3f}")
                for method in DETECTOR_METHODS:
                    d = cell["detectors"].get(method)
                    parts.append("" if d is None else f"{d['recall']:.2f} / {d['genie_recall']:.2f}")
                for method in DETECTOR_METHODS:
                    d = cell["detectors"].get(method) or {}
                    mae = d.get("phi_mae_deg")
                    parts.append("" if mae is None or not math.isfinite(mae) else f"{mae:.1f}°")
                rows.append(f"| {record['name']} | {split_label} | {label} | " + " | ".join(parts) + " |")
    if not rows:
        return [
            "No result file holds recrossed leaks yet (`evaluate-detector` writes them under "
            "`splits.<split>.genie.recrossed`; only splits whose speed profiles reverse hold any)."
        ]
    labels = list(DETECTOR_METHODS.values())
    head = (
        "| result | split | leaks | n | ROC-AUC genie | "
        + " | ".join(f"ROC-AUC {label}" for label in labels)
        + " | "
        + " | ".join(f"recall {label} / genie" for label in labels)
        + " | "
        + " | ".join(f"phi MAE {label}" for label in labels)
        + " |"
    )
    lines = [
        "Generated by `python -m benchmarks.report` from the result files. Each group's leaks against all "
        "leak-free traces of the split; recall at each detector's own threshold / the genie's at its rate.",
        "",
        head,
        "|" + "---|" * (5 + 3 * len(labels)),
        *rows,
        "",
    ]
    return lines + [f"- {source_line(record)}" for record in with_groups]


ENVELOPE_COMMAND = "python benchmarks/physics_envelope.py --sections 30000 --passes 2000"


def share(fraction: float, total: int, unit: str) -> str:
    """A fraction as a percentage; the count too where it rounds to below 0.1 %, and ``0`` for none."""
    count = round(fraction * total)
    if count == 0:
        return "0"
    if fraction < 1e-3:
        return f"{100 * fraction:.3f} % ({count} {unit})"
    return f"{100 * fraction:.1f} %"


def envelope_table(record: dict[str, Any]) -> list[str]:
    """v0 against v1: the static tilt demand of the sampled leaks, and the peak tilt and sensor forces of the passes."""
    versions = ("v0", "v1")
    static, dynamic, constants = record["static"], record["dynamic"], record["constants"]
    preload = constants["v1"]["preload_N"]
    limit = constants["v1"]["sensor_force_limit_N"]

    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(v) for v in versions) + " |"

    def enveloped(v: str, text: str) -> str:
        return text if constants[v]["envelope"] else "(no envelope)"

    def leaks(v: str) -> str:
        s = static[v]
        joint = f" ({100 * s['at_joint']:.1f} % at a joint)" if s["at_joint"] > 0 else ""
        return f"{s['leaks']:,}{joint}"

    def st(v: str, key: str) -> str:
        return share(static[v][key], static[v]["leaks"], "leaks")

    def dy(v: str, key: str) -> str:
        return share(dynamic[v][key], dynamic[v]["passes"], "passes")

    passes = dynamic["v1"]["passes"]
    return [
        "| | v0 | v1 |",
        "| --- | --- | --- |",
        row(f"leaks sampled ({record['sections']:,} sections)", leaks),
        row("static demand > 5 deg", lambda v: st(v, "demand_gt5")),
        row("static demand > 10 deg", lambda v: st(v, "demand_gt10")),
        row("static demand > 20 deg", lambda v: st(v, "demand_gt20")),
        row(
            "largest / median static demand",
            lambda v: f"{static[v]['demand_max_deg']:.2f} / {static[v]['demand_median_deg']:.2f} deg",
        ),
        row(f"demand drives a sensor past its {preload:g} N preload", lambda v: st(v, "sensor_past_preload")),
        row(
            "static tilt with the envelope: largest, > 5 deg",
            lambda v: enveloped(v, f"{static[v]['tilt_max_deg']:.2f} deg, {st(v, 'tilt_gt5')}"),
        ),
        row(
            "sensor past preload at the enveloped static tilt",
            lambda v: enveloped(v, st(v, "sensor_past_preload_env")),
        ),
        row(f"passes ({passes:,}): peak tilt > 5 deg", lambda v: dy(v, "tilt_gt5")),
        row("passes: peak tilt > 10 deg", lambda v: dy(v, "tilt_gt10")),
        row("passes: the drum spins over (peak tilt > 90 deg)", lambda v: dy(v, "spun_over")),
        row(
            "passes: largest / median peak tilt",
            lambda v: f"{dynamic[v]['tilt_max_deg']:.2f} / {dynamic[v]['tilt_median_deg']:.2f} deg",
        ),
        row("passes: a spring lifts (`y < -P`)", lambda v: dy(v, "sensor_lifted")),
        row("passes: a sensor's force beyond +-P", lambda v: dy(v, "sensor_past_preload_abs")),
        row(
            "passes that stop on the leak: median tilt held",
            lambda v: f"{dynamic[v]['stopped_held_median_deg']:.3f} deg",
        ),
        row(
            f"passes: largest Eq. 13 force at a sensor (at most `k r` = {limit:.1f} N)",
            lambda v: f"{dynamic[v]['sensor_force_max']:.2f} N",
        ),
    ]


def envelope_block(records: list[dict[str, Any]]) -> list[str]:
    """The physics page's envelope table (section 7.11), from the ``physics_envelope`` result file."""
    found = of_kind(records, "physics_envelope")
    if not found:
        return [
            f"No result file holds these figures yet: run `{ENVELOPE_COMMAND}`, then `python -m benchmarks.report`."
        ]
    lines = []
    for record in found:
        lines += [
            f"Generated by `python -m benchmarks.report`: {record['sections']:,} sampled sections and "
            f"{record['dynamic']['v1']['passes']:,} passes per version, seed {record['seed']}.",
            "",
            *envelope_table(record),
            "",
            f"- {source_line(record)}",
        ]
    return lines


ROUNDTRIP_COMMAND = "python benchmarks/bench_identify_roundtrip.py --draws 50 --detector-draws 50 --seed 2000"


def _seeds(seeds: list[int]) -> str:
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))


def _signed(value: float | None, digits: int) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:+.{digits}f}"


def roundtrip_lines(record: dict[str, Any]) -> list[str]:
    """One round trip: per parameter how often it was identified and its interval covered the truth,
    the draws identification refused, and the detector loss."""
    lines = [
        f"Generated by `python -m benchmarks.report`: {record['draws']} hidden robots "
        f"(seeds {record['seed']}-{record['seed'] + record['draws'] - 1}), "
        f"{record['run_seconds']:g} s leak-free runs.",
        "",
        "| parameter | identified | covered | coverage [95% CI] |",
        "|---|---|---|---|",
    ]
    for name, c in record["coverage"].items():
        low, high = c["coverage_interval_95"]
        lines.append(
            f"| `{name}` | {c['identified']}/{c['draws']} | {c['covered']} "
            f"| {_number(c['coverage'], 2)} [{_number(low, 2)}, {_number(high, 2)}] |"
        )
    lines.append("")
    refused = record["refused"]
    if refused:
        by_error: dict[str, list[int]] = {}
        for r in refused:
            by_error.setdefault(r["error"], []).append(r["seed"])
        reasons = "; ".join(f"{_seeds(seeds)}: `{error}`" for error, seeds in by_error.items())
        lines.append(
            f"- Identification refused {len(refused)} of the {record['draws']} draws "
            f"(not counted in the coverage): {reasons}."
        )
    else:
        lines.append(f"- Identification refused none of the {record['draws']} draws.")
    d = record["detector"]
    if d is None:
        lines.append("- No draw compared detectors.")
    else:
        (dlo, dhi), speeds = d["diameter_mm"], " and ".join(f"{v:g}" for v in d["speeds_m_s"])
        lo, hi = d["detection_loss_interval_95"]
        km = d["km"]

        def per_km(count: int) -> str:
            return _number(count / km if km > 0 else math.nan, 1)

        loss = f"{_signed(d['detection_loss_mean'], 3)} [95% CI {_signed(lo, 3)}, {_signed(hi, 3)}]"
        lines.append(
            f"- Detector loss over {d['draws']} draws ({d['leaks']} leaks of {dlo:g}-{dhi:g} mm at {speeds} m/s): "
            f"detection rate {d['true']['detection_rate']:.3f} calibrated on the true simulator, "
            f"{d['identified']['detection_rate']:.3f} on the identified one; loss {loss}; "
            f"false alarms per km {per_km(d['true']['false_alarms'])} "
            f"true-calibrated, {per_km(d['identified']['false_alarms'])} identified-calibrated "
            f"(over {km:.2f} km leak-free)."
        )
    return lines + [f"- {source_line(record)}"]


def roundtrip_block(records: list[dict[str, Any]]) -> list[str]:
    """The calibration page's round trip, from the ``identify_roundtrip`` result file."""
    found = [record for record in records if record["name"] == "identify_roundtrip"]
    if not found:
        return [
            f"No result file holds these figures yet: run `{ROUNDTRIP_COMMAND}`, then `python -m benchmarks.report`."
        ]
    return [line for record in found for line in roundtrip_lines(record)]


def of_kind(records: list[dict[str, Any]], kind: str) -> list[dict[str, Any]]:
    return [record for record in records if record.get("kind") == kind]


def readme_block(records: list[dict[str, Any]]) -> list[str]:
    """The README's results: the policy table and its sources."""
    policies = of_kind(records, "policy_evaluation")
    episodes = sorted({r["evaluation"]["episodes"] for r in policies})
    lines = [
        (
            f"Speed policies on {', '.join(map(str, episodes))} held-out sections "
            f"(generated by `python -m benchmarks.report`; protocol on the [benchmark page]({docs_url('benchmarks')})):"
        ),
        "",
        *policy_table(policies),
        "",
    ]
    lines += [f"- {source_line(record)}" for record in policies]
    return lines


def leaderboard_block(records: list[dict[str, Any]]) -> list[str]:
    """The docs' leaderboard: every table, then every result file with its provenance."""
    policies = of_kind(records, "policy_evaluation")
    lines = ["### Speed policies", "", *policy_table(policies), ""]
    for record in policies:
        evaluation = record["evaluation"]
        seeds = evaluation.get("seeds")
        seed_text = f", seeds {seeds[0]}-{seeds[1]}" if isinstance(seeds, list) and len(seeds) == 2 else ""
        lines.append(f"- {record.get('title', record['name'])}: {evaluation['episodes']} sections{seed_text}.")
    detectors = of_kind(records, "detector_evaluation")
    if detectors:
        lines += ["", "### Detectors", "", *detector_table(detectors), ""]
        lines += [f"- {record.get('title', record['name'])}." for record in detectors]
    lines += ["", "### Result files", "", "| file | command | commit | machine |", "|---|---|---|---|"]
    for record in records:
        commit = (record["commit"] or "unknown")[:10]
        lines.append(
            f"| `{record['name']}.json` | `{record['command']}` | `{commit}` | {machine_text(record['machine'])} |"
        )
    return lines


def environments_block(records: list[dict[str, Any]] | None = None) -> list[str]:
    """The README's table of the registered ids, from ``ENV_TABLE`` and each id's settings (no result files)."""
    from leakgym.envs.config import build_config
    from leakgym.envs.layout import observation_size
    from leakgym.envs.registry import ENV_TABLE

    lines = ["| id | status | what it is | observation | use instead |", "|---|---|---|---|---|"]
    for info in ENV_TABLE:
        instead = "" if info.replacement == info.env_id else f"`{info.replacement}`"
        size = observation_size(build_config(version=info.version))
        lines.append(f"| `{info.env_id}` | {info.status} | {info.summary} | `Box({size},)` float32 | {instead} |")
    return lines


# -- the leaderboard of docs/leaderboard.md, from the row files --------------------------
KIND_ORDER = {"baseline": 0, "trained": 1, "third-party": 2}
ROW_METRICS = (
    ("return", 2),
    ("recall", 3),
    ("effective_speed_m_s", 3),
    ("false_alarms_per_km", 1),
    ("phi_mae_deg", 1),
)


def _number(value: float | None, digits: int) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _estimate(e: dict[str, Any], digits: int = 2) -> str:
    """``mean [low, high]`` of an aggregate estimate, or the mean alone where it has no interval."""
    if e["low"] is None:
        return _number(e["mean"], digits)
    return f"{_number(e['mean'], digits)} [{_number(e['low'], digits)}, {_number(e['high'], digits)}]"


def _over_seeds(group: list[dict[str, Any]], key: str, digits: int) -> str:
    """A metric of one agent: its value, or the mean over training seeds with their range."""
    values = [r["metrics"][key] for r in group if r["metrics"][key] is not None]
    if not values:
        return "n/a"
    if len(values) == 1:
        return _number(values[0], digits)
    mean = sum(values) / len(values)
    return f"{_number(mean, digits)} ({_number(min(values), digits)} to {_number(max(values), digits)})"


def protocol_title(protocol: dict[str, Any]) -> str:
    """One line naming a protocol: env id, sections and their seeds, detector."""
    last = protocol["first_seed"] + protocol["sections"] - 1
    return (
        f"`{protocol['env_id']}`, {protocol['sections']} sections (seeds {protocol['first_seed']}-{last}), "
        f"detector `{protocol['detector']}`"
    )


def rows_table(rows: list[dict[str, Any]], reps: int | None = None) -> list[str]:
    """One protocol's table: per agent the metrics over its seeds and, where the heuristic's and
    the oracle's rows are present, rliable's aggregate across seeds (:mod:`leakgym.benchmark.aggregate`)
    with ``reps`` bootstrap resamples (default: the aggregate's)."""
    by_agent: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_agent.setdefault(row["agent"], []).append(row)
    agg = None
    if {"heuristic", "oracle"} <= set(by_agent):
        from leakgym.benchmark.aggregate import BOOTSTRAP_RESAMPLES, aggregate

        agg = aggregate(rows, reps=BOOTSTRAP_RESAMPLES if reps is None else reps)["agents"]
    head = ["agent", "kind", "seeds", "return", "recall", "eff. speed m/s", "FA/km", "phi error deg"]
    if agg is not None:
        head += [
            "IQM return [95% CI]",
            "IQM score [95% CI]",
            "seeds > heuristic",
            "P(> heuristic)",
            "optimality gap",
            "median score [95% CI]",
        ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in sorted(by_agent, key=lambda n: (KIND_ORDER.get(by_agent[n][0]["kind"], len(KIND_ORDER)), n)):
        group = by_agent[name]
        seeds = [r["training_seed"] for r in group]
        kind = group[0]["kind"] + (", privileged" if group[0].get("privileged") else "")
        cells = [f"`{name}`", kind, "-" if seeds == [None] else str(len(seeds))]
        cells += [_over_seeds(group, key, digits) for key, digits in ROW_METRICS]
        if agg is not None:
            e = agg[name]
            above = "-" if seeds == [None] else f"{e['runs_above_low']} of {e['runs']}"
            cells += [
                _estimate(e["return_iqm"]),
                _estimate(e["score_iqm"]),
                above,
                _estimate(e["probability_of_improvement"]),
                _estimate(e["optimality_gap"]),
                _estimate(e["score_median"]),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def load_rows(directory: Path) -> list[dict[str, Any]]:
    """The leaderboard rows in ``directory`` (none if it does not exist), checked."""
    from leakgym.benchmark.protocol import read_rows

    return read_rows([directory]) if directory.is_dir() else []


def rows_block(rows: list[dict[str, Any]], reps: int | None = None) -> list[str]:
    """The leaderboard: one table per protocol (the full protocol first), then every row file
    with its command, commit and machine."""
    if not rows:
        return ["No rows yet: see *How to add a row* below."]
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(json.dumps(row["protocol"], sort_keys=True), []).append(row)
    lines: list[str] = []
    for group in sorted(groups.values(), key=lambda g: -g[0]["protocol"]["sections"]):
        lines += [f"### {protocol_title(group[0]['protocol'])}", "", *rows_table(group, reps), ""]
    lines += ["### Row files", "", "| file | command | commit | machine |", "|---|---|---|---|"]
    for row in sorted(rows, key=lambda r: Path(r["path"]).name):
        commit = (row.get("commit") or "unknown")[:10]
        lines.append(
            f"| `{Path(row['path']).name}` | `{row.get('command', '')}` | `{commit}` "
            f"| {machine_text(row.get('machine') or {})} |"
        )
    return lines


def wilson(successes: int, trials: int) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion."""
    if trials <= 0:
        return float("nan"), float("nan")
    p = successes / trials
    centre = (p + Z95**2 / (2 * trials)) / (1 + Z95**2 / trials)
    half = Z95 * (p * (1 - p) / trials + Z95**2 / (4 * trials**2)) ** 0.5 / (1 + Z95**2 / trials)
    return centre - half, centre + half


def auc_interval(auc: float, positives: int, negatives: int) -> tuple[float, float]:
    """95 % interval of a ROC-AUC from its standard error (Hanley and McNeil, 1982)."""
    q1, q2 = auc / (2 - auc), 2 * auc**2 / (1 + auc)
    var = (auc * (1 - auc) + (positives - 1) * (q1 - auc**2) + (negatives - 1) * (q2 - auc**2)) / (
        positives * negatives
    )
    half = Z95 * max(var, 0.0) ** 0.5
    return max(auc - half, 0.0), min(auc + half, 1.0)


def mae_interval(error: dict[str, float]) -> tuple[float, float]:
    """95 % normal interval of a mean absolute error from its ``n``, ``mae_deg`` and ``rmse_deg``
    (the absolute errors' standard deviation is ``sqrt(rmse^2 - mae^2)``)."""
    n, mae = int(error["n"]), float(error["mae_deg"])
    sd = max(float(error["rmse_deg"]) ** 2 - mae**2, 0.0) ** 0.5 * (n / max(n - 1, 1)) ** 0.5
    half = Z95 * sd / max(n, 1) ** 0.5
    return mae - half, mae + half


def poisson_rate_interval(events: int, exposure: float) -> tuple[float, float]:
    """Exact (Garwood) 95 % interval of a Poisson rate: ``events`` over ``exposure``."""
    from scipy.stats import chi2

    low = chi2.ppf(0.025, 2 * events) / 2 if events > 0 else 0.0
    high = chi2.ppf(0.975, 2 * events + 2) / 2
    return low / exposure, high / exposure


def _ci(mean: float, bounds: tuple[float, float], digits: int, unit: str = "") -> str:
    return f"{mean:.{digits}f}{unit} [{bounds[0]:.{digits}f}, {bounds[1]:.{digits}f}]"


def detector_card_table(metrics: dict[str, Any], method: str = "leaknet") -> list[str]:
    """One detector's figures per split with 95 % intervals computed from the counts the
    evaluation stores: ROC-AUC (Hanley-McNeil), recall at its threshold (Wilson), the angle's
    mean absolute error (normal) and false alarms per km of leak-free pipe (Garwood)."""
    lines = [
        (
            "| split | traces | leaks | ROC-AUC [95% CI] | recall at threshold [95% CI] | phi MAE [95% CI] "
            "| phi MAE, >= 2 mm at >= 2 bar [95% CI] |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for split, label in DETECTOR_SPLITS.items():
        row = metrics["splits"].get(split, {}).get("methods", {}).get(method)
        if row is None:
            continue
        leaks, traces = int(row["leaks"]), int(row["traces"])
        rate = float(row["at_threshold"]["detection_rate"])
        sub = row["subset"]["phi"]
        auc = auc_interval(row["roc_auc"], leaks, traces - leaks)
        lines.append(
            f"| {label} | {traces} | {leaks} | {_ci(row['roc_auc'], auc, 3)} "
            f"| {_ci(rate, wilson(round(rate * leaks), leaks), 3)} "
            f"| {_ci(row['phi']['all']['mae_deg'], mae_interval(row['phi']['all']), 2, '°')} "
            f"| {_ci(sub['mae_deg'], mae_interval(sub), 2, '°')} |"
        )
    fa = metrics.get("false_alarms_per_km", {}).get(method)
    if fa is not None:
        rate = _ci(fa["false_alarms_per_km"], poisson_rate_interval(int(fa["alarms"]), float(fa["km"])), 1)
        lines += [
            "",
            (
                f"False alarms on leak-free pipe in the environment at {fa['speed_m_s']:g} m/s: {rate} per km "
                f"({int(fa['alarms'])} alarms in {float(fa['km']):.2f} km)."
            ),
        ]
    return lines


def _options_text(options: dict[str, Any] | None) -> str:
    return ", ".join(f"`{key}={value}`" for key, value in sorted((options or {}).items())) or "not recorded"


def _code(value: Any, none: str = "not recorded") -> str:
    return none if value in (None, "", []) else f"`{value}`"


def _seeds_text(evaluation: dict[str, Any]) -> str:
    seeds = evaluation.get("seeds")
    return f" (seeds {seeds[0]}-{seeds[1]})" if isinstance(seeds, list) and len(seeds) == 2 else ""


def card_fields(name: str, entry: dict[str, Any]) -> list[str]:
    """The field table of one shipped model's card, from its manifest entry."""
    card = entry.get("card", {})
    train_time = card.get("train_time_s")
    rows = [
        ("file", f"`leakgym/pretrained/{name}`"),
        ("SHA-256", _code(entry.get("sha256"))),
        ("SHA-256 of the file it was shipped from", _code(entry.get("source_sha256"))),
        ("environment", _code(entry.get("env_id"))),
        ("implementation options", _options_text(entry.get("implementation_options"))),
        ("physics source digest", _code(entry.get("physics_digest"), "not recorded by its training run")),
        ("config", _code(card.get("config"))),
        ("trained at commit", _code(card.get("commit"))),
        ("trained with leakgym", _code(entry.get("trained_with"))),
        ("training time", "not recorded" if train_time is None else f"{float(train_time):.0f} s"),
    ]
    if entry.get("kind") == "classifier":
        rows.insert(7, ("training data", _code(card.get("data"))))
        rows.append(("threshold (score units)", f"{float(entry['threshold']):.4f}"))
        validation = entry.get("validation") or {}
        if "val_auc" in validation:
            rows.append(
                (
                    "validation at its best epoch",
                    (
                        f"epoch {validation.get('epoch')}: ROC-AUC {validation['val_auc']:.4f}, "
                        f"phi MAE {validation.get('val_phi_mae_deg', float('nan')):.2f}° (no interval: one split)"
                    ),
                )
            )
    else:
        rows.append(
            ("detector in the loop", f"{_code(entry.get('detector'))}, SHA-256 {_code(entry.get('detector_sha256'))}")
        )
        if entry.get("trained_detector_sha256") not in (None, entry.get("detector_sha256")):
            rows.append(("detector file it was trained with", f"SHA-256 `{entry['trained_detector_sha256']}`"))
        if entry.get("timesteps") is not None:
            rows.append(("training steps", f"{int(entry['timesteps'])}"))
    rows.append(("shipped by", f"leakgym {card.get('shipped_by')}"))
    return ["| field | value |", "|---|---|", *(f"| {key} | {value} |" for key, value in rows)]


CARD_TITLES = {"classifier": "LeakNet classifier", "policy": "Residual PPO speed policy"}


def models_block(records: list[dict[str, Any]], manifest_path: Path | None = None) -> list[str]:
    """The shipped models' cards: each manifest entry's fields, then the figures of the result
    files its card names (a named result that does not exist is an error naming both)."""
    manifest = json.loads((manifest_path or MANIFEST).read_text(encoding="utf-8"))
    by_name = {record["name"]: record for record in records}
    lines: list[str] = []
    for name, entry in manifest["files"].items():
        lines += [
            f"### {CARD_TITLES.get(entry.get('kind'), entry.get('kind'))} (`{name}`)",
            "",
            *card_fields(name, entry),
            "",
        ]
        names = entry.get("card", {}).get("results") or []
        if not names:
            lines += ["No held-out evaluation of this file is recorded yet.", ""]
        for result in names:
            if result not in by_name:
                raise ResultFileError(f"{name}: its card names the result {result!r}, which benchmarks/results/ lacks")
            record = by_name[result]
            if record.get("kind") == "detector_evaluation":
                lines += detector_card_table(record["metrics"])
            elif record.get("kind") == "policy_evaluation":
                evaluation = record["evaluation"]
                lines += [
                    (
                        f"On {evaluation['episodes']} held-out sections{_seeds_text(evaluation)}, "
                        "with bootstrap 95 % intervals:"
                    ),
                    "",
                    *policy_table([record]),
                ]
                paired = evaluation.get("versus_heuristic", {}).get("return_difference")
                if paired:
                    lines += ["", f"Return minus the heuristic's, paired by section: {interval(paired, 2)}."]
            else:
                raise ResultFileError(f"{name}: result {result!r} is of kind {record.get('kind')!r}, not an evaluation")
            lines += ["", f"- {source_line(record)}", ""]
    return lines[:-1] if lines and lines[-1] == "" else lines


def replace_block(text: str, start: str, end: str, block: list[str], where: str) -> str:
    """``text`` with the lines between the ``start`` and ``end`` markers replaced by ``block``."""
    head, found, rest = text.partition(start)
    _, found_end, tail = rest.partition(end)
    if not found or not found_end:
        raise ValueError(f"{where}: markers {start} ... {end} not found")
    return head + start + "\n" + "\n".join(block) + "\n" + end + tail


def rendered(root: Path = ROOT, results: Path | None = None) -> dict[Path, str]:
    """The new text of each target file under ``root``, from the result files."""
    results = results or root / "benchmarks" / "results"
    records = load_results(results)
    inputs = {"rows_block": load_rows(results / ROWS)}
    out: dict[Path, str] = {}
    for relative, start, end, block in TARGETS:
        path = root / relative
        text = out[path] if path in out else path.read_text()
        out[path] = replace_block(text, start, end, globals()[block](inputs.get(block, records)), relative)
    return out


PAYLOAD_KEYS = {"policy_evaluation": "evaluation", "detector_evaluation": "metrics"}


def add_result(kind: str, name: str, source: Path, command: str, title: str | None = None) -> Path:
    """Write the output ``source`` of ``command`` as the result ``name`` of ``kind`` (see the module docstring)."""
    from benchmarks._result import write_result

    if kind not in PAYLOAD_KEYS:
        raise ValueError(f"kind={kind!r} is unknown; valid: {', '.join(PAYLOAD_KEYS)}")
    try:
        data = json.loads(Path(source).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ResultFileError(f"{source}: not a readable JSON file ({exc})") from exc
    payload = {"kind": kind, "title": title or name, PAYLOAD_KEYS[kind]: data}
    return write_result(name, payload, command)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.report", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="write nothing; fail if a rendered file differs")
    parser.add_argument(
        "--add", nargs=3, metavar=("KIND", "NAME", "PATH"), help="add PATH's JSON as the result NAME, then render"
    )
    parser.add_argument("--command", help="with --add: the command that wrote PATH")
    parser.add_argument("--title", help="with --add: a one-line description of the result")
    args = parser.parse_args(argv)
    if args.add:
        if not args.command:
            parser.error("--add needs --command (the command that wrote the file)")
        print(f"wrote {add_result(*args.add[:2], Path(args.add[2]), args.command, args.title)}")
    stale = []
    for path, text in rendered().items():
        if path.read_text() == text:
            continue
        if args.check:
            stale.append(path.relative_to(ROOT).as_posix())
        else:
            atomic_write_bytes(path, text.encode("utf-8"))
            print(f"rendered {path.relative_to(ROOT).as_posix()}")
    if stale:
        print(f"out of date (run python -m benchmarks.report): {', '.join(stale)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
