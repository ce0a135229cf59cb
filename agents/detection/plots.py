"""The evaluation's figures: ROC curves, phi error against SNR with the Cramér-Rao bound, the
confusion breakdown by negative kind, recall against passing speed with the genie bound, and
example traces (``evaluate-detector`` writes them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from leakgym.datasets.config import KIND_NAMES
from leakgym.figures import new_figure, save_png

from leakgym.angles import angle_error
from .report import MODEL


def _figure(width: float, height: float):
    return new_figure(width, height, dpi=110, layout="constrained")


COLOURS = {MODEL: "tab:blue", "matched_filter": "tab:orange", "input_reconstruction": "tab:green"}


def write_plots(out_dir: Path, plots: Mapping[str, Any], metrics: Mapping[str, Any], detector) -> list[str]:
    """ROC curves, phi error against SNR with the bound, the confusion breakdown by negative
    kind, and Fig. 5-style example traces. Returns the file names."""
    written = []
    roc = plots.get("roc", {})
    if roc:
        fig = _figure(5.0 * len(roc), 4.2)
        axes = fig.subplots(1, len(roc), squeeze=False)[0]
        for ax, (split_name, curves) in zip(axes, roc.items()):
            for name, (fpr, tpr) in curves.items():
                auc = metrics["splits"][split_name]["methods"][name]["roc_auc"]
                ax.plot(np.maximum(fpr, 1e-4), tpr, color=COLOURS.get(name), label=f"{name} (AUC {auc:.3f})")
            ax.set_xscale("log")
            ax.set_xlim(1e-4, 1.0)
            ax.set_xlabel("false-positive rate per trace")
            ax.set_ylabel("detection rate")
            ax.set_title(f"ROC, {split_name} split")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(loc="lower right", fontsize=8)
        written.append(save_png(fig, out_dir / "roc.png").name)
    ideal = plots.get("ideal")
    if ideal:
        fig = _figure(6.0, 4.5)
        ax = fig.subplots()
        for name, m in metrics["ideal"]["methods"].items():
            table = [b for b in m["bins"] if b["n"] >= 10]
            centres = [0.5 * sum(b["snr_db"]) for b in table]
            ax.plot(centres, [b["rmse_deg"] for b in table], "o-", color=COLOURS.get(name), label=f"{name} RMSE")
            if name == MODEL:
                ax.plot(centres, [b["bound_rmse_deg"] for b in table], "k--", label="Cramér-Rao bound")
            snr, err, _ = ideal[name]
            ax.scatter(snr, np.maximum(err, 1e-2), s=3, alpha=0.15, color=COLOURS.get(name))
        ax.set_yscale("log")
        ax.set_xlabel("window SNR, dB (noise-free energy / sigma^2)")
        ax.set_ylabel("phi error, deg")
        ax.set_title("phi error against SNR, white sensor noise only")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        written.append(save_png(fig, out_dir / "phi_error_vs_snr.png").name)
    first_name = next((k for k, b in metrics["splits"].items() if "methods" in b), None)
    if first_name:
        first = metrics["splits"][first_name]
        names = list(first["methods"])
        kinds = list(KIND_NAMES[1:])
        fig = _figure(7.5, 4.2)
        ax = fig.subplots()
        width = 0.8 / len(names)
        for i, name in enumerate(names):
            at = first["methods"][name]["at_threshold"]
            values = [at["detection_rate"]] + [at[f"false_positive_rate_{k}"] for k in kinds]
            ax.bar(
                np.arange(len(values)) + (i - (len(names) - 1) / 2) * width,
                values,
                width,
                color=COLOURS.get(name),
                label=name,
            )
        ax.set_xticks(np.arange(len(kinds) + 1), ["leak\n(detected)"] + [f"{k}\n(false alarm)" for k in kinds])
        ax.set_ylabel("fraction of traces above the method's threshold")
        ax.set_title(f"Confusion by kind, {first_name} split")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
        written.append(save_png(fig, out_dir / "confusion_by_kind.png").name)
    genie = {name: b["genie"] for name, b in metrics["splits"].items() if b.get("genie")}
    if genie:
        written.append(_genie_recall(out_dir, genie))
    if plots.get("examples") is not None and plots.get("events"):
        written.append(_example_traces(out_dir, plots, detector))
    return written


def _example_traces(out_dir: Path, plots: Mapping[str, Any], detector) -> str:
    """Fig. 5-style panels: the two sensor traces of leaks at four angles, with estimates."""
    split, rows = plots["examples"]
    ev = plots["events"]
    leak = np.asarray(split["leak"][rows])
    d = np.asarray(split["diameter"][rows], dtype=np.float64)
    phi = np.asarray(split["phi"][rows], dtype=np.float64)
    candidates = np.flatnonzero(leak & (d >= 3e-3))
    if candidates.size == 0:
        candidates = np.flatnonzero(leak)
    fig = _figure(10.0, 6.5)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    fs = float(plots["sample_rate_hz"])
    for ax, target in zip(axes, np.radians([0.0, 90.0, 180.0, 270.0])):
        if candidates.size == 0:
            break
        i = candidates[np.argmin(angle_error(phi[candidates], target))]
        row = rows[i]
        forces = np.asarray(split["forces"][row], dtype=np.float64)
        t = np.arange(forces.shape[0]) / fs * 1e3
        ax.plot(t, forces[:, 0], label="y1 (sensor A)", color="tab:red")
        ax.plot(t, forces[:, 1], label="y2 (sensor B)", color="tab:purple")
        true_event = int(split["event_sample"][row])
        ax.axvline(true_event / fs * 1e3, color="k", lw=1, label="leak under membrane")
        text = [
            f"true: phi {np.degrees(phi[i]):.0f} deg, d {d[i] * 1e3:.1f} mm, "
            f"|Fz| {float(split['fz_peak'][row]):.2f} N, v {float(split['speed'][row][0]):.2f} m/s"
        ]
        for name, e in ev.items():
            ax.axvline(e["event_sample"][i] / fs * 1e3, color=COLOURS.get(name), lw=1, ls="--")
            text.append(f"{name}: phi {np.degrees(e['phi'][i]):.0f} deg, |Fz| {e['size'][i]:.2f} N")
        ax.set_title("\n".join(text), fontsize=7)
        ax.set_ylabel("force, N")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    for ax in axes[2:]:
        ax.set_xlabel("time in trace, ms (dashed: estimated event, per method colour)")
    return save_png(fig, out_dir / "example_traces.png").name


def _genie_recall(out_dir: Path, genie: Mapping[str, Any]) -> str:
    """Recall against passing speed per diameter bin: each detector at its own threshold
    (solid) and the genie at that detector's false-positive rate (dashed), one row per split."""
    columns = max(len(g["by_diameter_speed"]) for g in genie.values())
    fig = _figure(2.6 * columns, 2.4 * len(genie) + 0.4)
    axes = fig.subplots(len(genie), columns, squeeze=False, sharey=True)
    for row, (split_name, g) in zip(axes, genie.items()):
        for ax, cell in zip(row, g["by_diameter_speed"]):
            bins = [b for b in cell["by_speed_m_s"] if b["leaks"]]
            centres = [0.5 * sum(b["range"]) for b in bins]
            for name in g["operating_points"]:
                colour = COLOURS.get(name)
                ax.plot(centres, [b["detectors"][name]["recall"] for b in bins], "o-", color=colour, label=name)
                ax.plot(
                    centres,
                    [b["detectors"][name]["genie_recall"] for b in bins],
                    "s--",
                    color=colour,
                    label=f"genie at {name}'s rate",
                )
            lo, hi = cell["diameter_mm"]
            ax.set_title(f"{split_name}: {lo:g}-{hi:g} mm", fontsize=8)
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, alpha=0.3)
            ax.set_xlabel("passing speed, m/s", fontsize=8)
        for ax in row[len(g["by_diameter_speed"]) :]:
            ax.set_visible(False)
        row[0].set_ylabel("recall (detection rate)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4), fontsize=7)
    return save_png(fig, out_dir / "genie_recall_vs_speed.png").name
