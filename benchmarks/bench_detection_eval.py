"""Benchmark of the learned detector against its targets: inference rate and the evaluation figures.

Run after ``train.py classifier`` and ``train.py evaluate-detector`` (the docs' CLI reference):

    python benchmarks/bench_detection_eval.py --run runs/default --ideal-run runs/ideal

It measures the batched CPU inference rate of ``RUN/best.pt`` afresh (for each of ``--threads``
torch thread counts, batches of ``--batch`` windows; the best is reported), reads
``RUN/summary.json`` (training time) and
``RUN/eval/metrics.json`` (from ``train.py evaluate-detector``), and, if given, the
idealised run's ``eval/metrics.json`` (efficiency against the Cramér-Rao bound), and prints
one table of measured value, target and verdict. The targets are held here, not in timed
tests: wall times depend on the machine and its load, which is printed. It also writes the
detection table (LeakNet against the matched filter, phi MAE by diameter bin from
the data's smallest leak, by speed and by pressure bin, and the white-noise RMSE against the
Cramér-Rao bound per bin of the bound) as markdown to ``RUN/eval/detection_table.md``
(``leakgym_agents.detection.report``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def inference_rate(checkpoint: Path, threads: int, batch: int, windows: int) -> tuple[float, float]:
    """Windows per second and CPU seconds per 1e5 windows of the TorchDetector, batched."""
    import torch

    from leakgym.learned.detector import TorchDetector

    torch.set_num_threads(threads)
    detector = TorchDetector.from_checkpoint(checkpoint, batch_size=batch)
    rng = np.random.default_rng(0)
    w = detector.window_samples
    forces = (0.05 * rng.standard_normal((windows, w, 2))).astype(np.float32)
    speed = np.repeat(rng.uniform(0.1, 1.1, (windows, 1)), w, axis=1).astype(np.float32)
    pressure = rng.uniform(1e5, 6e5, windows).astype(np.float32)
    detector.score_windows(forces[:batch], speed[:batch], pressure[:batch])  # warm-up
    best, cpu = 0.0, 0.0
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        detector.score_windows(forces, speed, pressure)
        rate = windows / (time.perf_counter() - t0)
        if rate > best:
            best, cpu = rate, (time.process_time() - c0) / windows * 1e5
    return best, cpu


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "NOT met")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--run", required=True, help="run directory of the default config (best.pt, summary.json, eval/)"
    )
    parser.add_argument("--ideal-run", default=None, help="run directory of the idealised config (eval/metrics.json)")
    parser.add_argument("--small-run", default=None, help="run directory of the quickstart config")
    parser.add_argument("--threads", default="1,2", help="torch thread counts to measure (the best is reported)")
    parser.add_argument("--batch", type=int, default=2048)
    parser.add_argument("--windows", type=int, default=200_000)
    args = parser.parse_args(argv)
    run = Path(args.run)
    measured = {
        int(t): inference_rate(run / "best.pt", int(t), args.batch, args.windows) for t in args.threads.split(",")
    }
    threads = max(measured, key=lambda t: measured[t][0])
    rate, cpu = measured[threads]
    rows = [
        (
            f"CPU inference, windows/s (batched, {threads} thread(s))",
            f"{rate:,.0f} ({cpu:.2f} cpu-s per 1e5)",
            ">= 50,000",
            verdict(rate >= 50_000),
        )
    ]
    summary = json.loads((run / "summary.json").read_text())
    minutes = summary["train_time_s"] / 60.0
    rows.append(
        (
            "training time, default config",
            f"{minutes:.1f} min ({summary['epochs']} epochs)",
            "<= 20 min",
            verdict(minutes <= 20.0),
        )
    )
    metrics = json.loads((run / "eval" / "metrics.json").read_text())
    test = metrics["splits"]["test"]["methods"]
    model, mf = test["leaknet"], test.get("matched_filter")
    rows.append(
        (
            "test ROC-AUC: model / matched filter",
            f"{model['roc_auc']:.4f} / {mf['roc_auc']:.4f}" if mf else f"{model['roc_auc']:.4f} / -",
            "model > MF",
            verdict(None if mf is None else model["roc_auc"] > mf["roc_auc"]),
        )
    )
    m_phi, f_phi = model["phi"]["all"]["mae_deg"], mf["phi"]["all"]["mae_deg"] if mf else None
    rows.append(
        (
            "test phi MAE deg: model / matched filter",
            f"{m_phi:.2f} / {f_phi:.2f}" if mf else f"{m_phi:.2f} / -",
            "model < MF",
            verdict(None if mf is None else m_phi < f_phi),
        )
    )
    sub = model["subset"]
    rows.append(
        ("ROC-AUC, leaks >= 2 mm at >= 2 bar", f"{sub['roc_auc']:.4f}", ">= 0.99", verdict(sub["roc_auc"] >= 0.99))
    )
    rows.append(
        (
            "phi MAE deg, leaks >= 2 mm at >= 2 bar",
            f"{sub['phi']['mae_deg']:.2f}",
            "<= 5",
            verdict(sub["phi"]["mae_deg"] <= 5.0),
        )
    )
    if mf:
        for m_bin, f_bin in zip(model["phi"]["by_diameter_mm"], mf["phi"]["by_diameter_mm"]):
            lo, hi = m_bin["range"]
            if lo >= 1.5 and m_bin["n"]:
                rows.append(
                    (
                        f"test phi MAE deg, {lo:g}-{hi:g} mm: model / MF",
                        f"{m_bin['mae_deg']:.2f} / {f_bin['mae_deg']:.2f}",
                        "model <= MF",
                        verdict(m_bin["mae_deg"] <= f_bin["mae_deg"]),
                    )
                )
        for key, unit in (("by_speed_m_s", "m/s"), ("by_pressure_bar", "bar")):
            for m_bin, f_bin in zip(model["phi"][key], mf["phi"][key]):
                lo, hi = m_bin["range"]
                if m_bin["n"]:
                    rows.append(
                        (
                            f"test phi MAE deg, {lo:g}-{hi:g} {unit}: model / MF",
                            f"{m_bin['mae_deg']:.2f} / {f_bin['mae_deg']:.2f}",
                            "model <= MF",
                            verdict(m_bin["mae_deg"] <= f_bin["mae_deg"]),
                        )
                    )
    interval = model.get("phi_interval_90")
    if interval:
        for b in interval["by_diameter_mm"]:
            lo, hi = b["range"]
            if lo >= 2.0 and b["n"]:
                rows.append(
                    (
                        f"90% phi interval coverage, {lo:g}-{hi:g} mm",
                        f"{b['coverage']:.3f} (n {b['n']})",
                        "0.85-0.95",
                        verdict(0.85 <= b["coverage"] <= 0.95),
                    )
                )
    for split in ("ood", "policy"):
        block = metrics["splits"].get(split, {}).get("methods", {})
        if "leaknet" not in block:
            continue
        s_model, s_mf = block["leaknet"]["subset"], block.get("matched_filter", {}).get("subset")
        rows.append(
            (
                f"{split} split ROC-AUC, >= 2 mm at >= 2 bar: model / MF",
                f"{s_model['roc_auc']:.4f} / {s_mf['roc_auc']:.4f}" if s_mf else f"{s_model['roc_auc']:.4f} / -",
                "model >= MF",
                verdict(None if s_mf is None else s_model["roc_auc"] >= s_mf["roc_auc"]),
            )
        )
        rows.append(
            (
                f"{split} split phi MAE deg, >= 2 mm at >= 2 bar: model / MF",
                f"{s_model['phi']['mae_deg']:.2f} / {s_mf['phi']['mae_deg']:.2f}"
                if s_mf
                else f"{s_model['phi']['mae_deg']:.2f} / -",
                "model <= MF",
                verdict(None if s_mf is None else s_model["phi"]["mae_deg"] <= s_mf["phi"]["mae_deg"]),
            )
        )
        rows.append(
            (
                f"{split} split ROC-AUC (all leaks): model / MF",
                f"{block['leaknet']['roc_auc']:.4f} / {block['matched_filter']['roc_auc']:.4f}"
                if "matched_filter" in block
                else f"{block['leaknet']['roc_auc']:.4f} / -",
                "(reported)",
                "",
            )
        )
    if "input_reconstruction" in test:
        ir = test["input_reconstruction"]
        rows.append(
            (
                "test ROC-AUC / phi MAE, input reconstruction",
                f"{ir['roc_auc']:.4f} / {ir['phi']['all']['mae_deg']:.2f}",
                "(baseline)",
                "",
            )
        )
    fa = metrics.get("false_alarms_per_km", {})
    if fa:
        rows.append(
            (
                "false alarms per km (env, leak-free)",
                " / ".join(f"{k} {v['false_alarms_per_km']:.2f}" for k, v in fa.items()),
                "(reported)",
                "",
            )
        )
    ideal_bins = metrics.get("ideal", {}).get("methods", {})
    for name in ("leaknet", "matched_filter"):
        for b in ideal_bins.get(name, {}).get("by_bound_deg", []):
            lo, hi = b["bound_deg"]
            if lo >= 0.5 and hi <= 5.0 and b["n"]:
                rows.append(
                    (
                        f"white noise: {name} phi RMSE / bound, bound {lo:g}-{hi:g} deg",
                        f"{b['rmse_deg'] / b['bound_rmse_deg']:.2f}x (n {b['n']})",
                        "<= 1.41x",
                        verdict(b["rmse_deg"] <= 1.41 * b["bound_rmse_deg"]),
                    )
                )
    from leakgym_agents.detection.report import detection_table

    table = run / "eval" / "detection_table.md"
    table.write_text(detection_table(metrics, inference_rate=rate, train_minutes=minutes))
    if args.ideal_run:
        ideal = json.loads((Path(args.ideal_run) / "eval" / "metrics.json").read_text())["ideal"]["methods"]["leaknet"]
        mid = ideal["mid_snr"]
        ratio = mid["rmse_deg"] / mid["bound_rmse_deg"]
        rows.append(
            (
                f"idealised phi RMSE / bound at mid SNR ({mid['snr_db'][0]:.0f}-{mid['snr_db'][1]:.0f} dB)",
                f"{mid['rmse_deg']:.3f} / {mid['bound_rmse_deg']:.3f} = {ratio:.2f}x",
                "<= 1.3x",
                verdict(ratio <= 1.3),
            )
        )
    if args.small_run:
        small = Path(args.small_run)
        s_summary = json.loads((small / "summary.json").read_text())
        s_test = json.loads((small / "eval" / "metrics.json").read_text())["splits"]["test"]["methods"]
        beats = (
            s_test["leaknet"]["roc_auc"] > s_test["matched_filter"]["roc_auc"]
            and s_test["leaknet"]["phi"]["all"]["mae_deg"] < s_test["matched_filter"]["phi"]["all"]["mae_deg"]
            if "matched_filter" in s_test
            else None
        )
        rows.append(
            (
                "quickstart config: training time, beats MF (AUC and phi MAE)",
                f"{s_summary['train_time_s'] / 60:.1f} min, AUC {s_test['leaknet']['roc_auc']:.4f}, "
                f"phi MAE {s_test['leaknet']['phi']['all']['mae_deg']:.2f}",
                "~2 min, beats MF",
                verdict(beats),
            )
        )
    load = os.getloadavg()
    print(
        f"learned leak detection against its targets ({os.cpu_count()} CPUs, load average "
        f"{load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f}; inference by torch threads: "
        + ", ".join(f"{t}: {r:,.0f}/s" for t, (r, _) in measured.items())
        + ")"
    )
    width = max(len(r[0]) for r in rows)
    for name, value, target, ok in rows:
        print(f"{name:{width}s}  {value:>34s}  {target:>12s}  {ok}")
    print(f"detection table (markdown): {table}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
