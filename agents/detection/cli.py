"""Command-line entry points: ``train.py dataset``, ``train.py classifier``, ``train.py evaluate-detector``.

Each takes ``argv`` (without the command name) and returns an exit code. Configuration errors
print one line naming the field and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
import time

from leakgym.progname import program_name
from leakgym.config.checks import ConfigError


def _fail(parser: argparse.ArgumentParser, exc: Exception) -> int:
    print(f"{parser.prog}: error: {exc}", file=sys.stderr)
    return 2


def dataset_main(argv: list[str]) -> int:
    """Generate a trace dataset (see ``leakgym.datasets``)."""
    parser = argparse.ArgumentParser(
        prog=program_name("dataset"),
        description="Generate a window dataset for learned leak detection from the batched simulator: a "
        "directory of memory-mappable .npy arrays plus manifest.json (seed, config, version, fields "
        "and units, SHA-256 checksums). Written in chunks into a hidden temporary directory and "
        "renamed into place when complete; the same seed and config give byte-identical files.",
        epilog="example: python train.py dataset --config configs/dataset/small.yaml --out data/small",
    )
    parser.add_argument(
        "--config", required=True, help="dataset YAML (configs/dataset/default.yaml, small.yaml, tiny.yaml)"
    )
    parser.add_argument("--out", required=True, help="dataset directory to create")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set splits.train.traces=1000 (repeatable)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out once the new one is complete"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--verify", action="store_true", help="re-read every file and check its checksum after")
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="parallel simulation tasks (default 1; 0 = every core); the files are byte-identical to a one-process run",
    )
    parser.add_argument(
        "--backend",
        choices=("auto", "ray", "local"),
        default="auto",
        help="with --workers: auto (Ray if installed, else a local process pool), ray or local",
    )
    parser.add_argument("--address", default=None, help="Ray cluster address (auto or ray://host:port)")
    args = parser.parse_args(argv)
    from leakgym.datasets.config import dataset_config
    from leakgym.datasets.generate import generate_dataset
    from leakgym.datasets.storage import verify_dataset

    from leakgym.config.overrides import parse_overrides

    try:
        config = dataset_config(args.config, **parse_overrides(args.set))
        map_batches = None
        if args.workers != 1 or args.address:
            from ..distributed import Backend, batch_mapper

            map_batches = batch_mapper(Backend(kind=args.backend, address=args.address, workers=args.workers))
        try:
            manifest = generate_dataset(
                config,
                args.out,
                seed=args.seed,
                progress=not args.no_progress,
                overwrite=args.overwrite,
                map_batches=map_batches,
            )
        finally:
            if map_batches is not None:
                map_batches.close()
        if args.verify:
            verify_dataset(args.out)
    except (ConfigError, FileExistsError, ValueError) as exc:
        return _fail(parser, exc)
    traces = sum(s["traces"] for s in manifest["splits"].values())
    calls = manifest["layout"]["calls"]
    elapsed = manifest["_elapsed_s"]
    print(
        f"wrote {args.out}: {traces} traces ({traces * calls} detector windows) in {elapsed:.1f} s = "
        f"{traces / elapsed:.0f} traces/s, {traces * calls / elapsed:.0f} windows/s"
    )
    for name, split in manifest["splits"].items():
        counts = ", ".join(f"{k} {v}" for k, v in split["kind_counts"].items())
        print(f"  {name}: {split['traces']} traces ({counts})")
    return 0


def classifier_main(argv: list[str]) -> int:
    """Train the torch leak classifier/regressor."""
    parser = argparse.ArgumentParser(
        prog=program_name("classifier"),
        description="Train the 1-D convolutional leak classifier/regressor (detection logit, phi as (cos, sin), "
        "log |F_z| and log diameter, lag) on a dataset from 'train.py dataset'. Writes OUT/best.pt "
        "(lowest validation loss, with the false-alarm threshold), OUT/last.pt (for --resume), "
        "history.json and summary.json; TensorBoard logs under OUT/tensorboard if tensorboard is "
        "installed.",
        epilog="example: python train.py classifier --config configs/classifier/small.yaml --data data/small "
        "--out runs/small",
    )
    parser.add_argument("--config", required=True, help="classifier YAML (configs/classifier/*.yaml)")
    parser.add_argument("--data", required=True, help="dataset directory")
    parser.add_argument("--out", required=True, help="run directory for checkpoints and logs")
    parser.add_argument("--resume", default=None, metavar="CKPT", help="continue from this last.pt")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set training.epochs=5 (repeatable)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars or per-epoch lines")
    args = parser.parse_args(argv)
    from leakgym.datasets.storage import DatasetError
    from leakgym.io.errors import CheckpointError

    from .config import classifier_config
    from leakgym.config.overrides import parse_overrides
    from .train import train_classifier

    try:
        config = classifier_config(args.config, parse_overrides(args.set))
        summary = train_classifier(config, args.data, args.out, resume=args.resume, progress=not args.no_progress)
    except (ConfigError, CheckpointError, DatasetError) as exc:
        return _fail(parser, exc)
    best = summary["best"] or {}
    print(
        f"trained {summary['epochs']} epochs in {summary['train_time_s']:.0f} s; best epoch "
        f"{summary['best_epoch']}: val loss {summary['best_val_loss']:.4f}, "
        f"AUC {best.get('val_auc', float('nan')):.4f}, "
        f"phi MAE {best.get('val_phi_mae_deg', float('nan')):.2f} deg -> {summary['checkpoint']}"
    )
    return 0


def evaluate_main(argv: list[str]) -> int:
    """Evaluate a checkpoint against the baselines and the Cramer-Rao bound."""
    parser = argparse.ArgumentParser(
        prog=program_name("evaluate-detector"),
        description="Evaluate a classifier checkpoint side by side with the matched-filter/GLRT detector and the "
        "model-based input reconstruction on the dataset's test, out-of-distribution and idealised "
        "splits: ROC-AUC, detection rate at fixed false-alarm rates, false alarms per km (in the "
        "environment), phi MAE/RMSE by size, pressure and speed bins, size error, inference rate, "
        "phi RMSE against the Cramer-Rao bound, and the genie-aided detection bound (the clairvoyant "
        "likelihood-ratio test on the noise-free replay of each trace) beside each detector's ROC-AUC and recall. "
        "Writes OUT/metrics.json and PNG plots.",
        epilog="example: python train.py evaluate-detector --checkpoint runs/small/best.pt --data data/small "
        "--out runs/small/eval",
    )
    parser.add_argument(
        "--checkpoint",
        required=True,
        help="classifier checkpoint (best.pt), or 'pretrained' (the LeakNet shipped in the package)",
    )
    parser.add_argument("--data", required=True, help="dataset directory")
    parser.add_argument("--out", required=True, help="directory for metrics.json and the plots")
    parser.add_argument(
        "--splits",
        default="test,ood,policy",
        help="comma-separated splits for the detection metrics (default test,ood,policy; missing ones are skipped)",
    )
    parser.add_argument("--ideal-split", default="ideal", help="split for phi against the bound (default ideal)")
    parser.add_argument("--max-traces", type=int, default=0, help="use at most this many traces per split (0: all)")
    parser.add_argument(
        "--crb-traces",
        type=int,
        default=1500,
        help="ideal traces whose bound is computed (default 1500: about 20 in the 2-5 deg bin)",
    )
    parser.add_argument(
        "--km-distance",
        type=float,
        default=2000.0,
        help="metres of leak-free pipe driven in the environment per detector for false alarms/km "
        "(default 2000; 0 skips)",
    )
    parser.add_argument("--km-speed", type=float, default=0.5, help="constant speed for that drive, m/s")
    parser.add_argument("--km-envs", type=int, default=32, help="robots driven together for it (default 32)")
    parser.add_argument(
        "--standstill-speed",
        type=float,
        default=None,
        help="LeakNet's standstill guard, m/s: a window whose |v| falls below it at any sample scores 0 "
        "(default: the checkpoint's, 0.02 for the shipped model; 0 scores every window, as training "
        "draws them)",
    )
    parser.add_argument(
        "--baselines",
        default="matched_filter,input_reconstruction",
        help="comma-separated baselines (matched_filter, input_reconstruction; '' for none)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the environment drive and the genie's noise traces"
    )
    parser.add_argument(
        "--no-genie", action="store_true", help="skip the genie-aided detection bound (the noise-free replays)"
    )
    parser.add_argument(
        "--genie-traces",
        type=int,
        default=16000,
        help="traces per split that get the genie bound (default 16000; 0: every evaluated trace)",
    )
    parser.add_argument(
        "--genie-noise-traces",
        type=int,
        default=256,
        help="noise-only traces per passing-speed bin for the genie's noise model (default 256)",
    )
    parser.add_argument(
        "--genie-speed-bins", type=int, default=8, help="passing-speed bins of the genie's noise model (default 8)"
    )
    parser.add_argument(
        "--genie-order", type=int, default=16, help="order of the genie's autoregressive whitening filter (default 16)"
    )
    parser.add_argument(
        "--no-genie-crlb",
        action="store_true",
        help="skip the Cramer-Rao bounds on phi, F_z and diameter under the genie's noise model "
        "(six noise-free replays per trace)",
    )
    parser.add_argument("--no-plots", action="store_true", help="metrics.json only")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    from leakgym.datasets.storage import DatasetError
    from leakgym.io.errors import CheckpointError

    from .evaluate import EvaluationOptions, evaluate_detector
    from .genie import GenieOptions

    try:
        options = EvaluationOptions(
            splits=tuple(s for s in args.splits.split(",") if s),
            ideal_split=args.ideal_split,
            max_traces=args.max_traces,
            crb_traces=args.crb_traces,
            km_distance=args.km_distance,
            km_speed=args.km_speed,
            km_envs=args.km_envs,
            standstill_speed=args.standstill_speed,
            baselines=tuple(s for s in args.baselines.split(",") if s),
            seed=args.seed,
            plots=not args.no_plots,
            progress=not args.no_progress,
            genie=None
            if args.no_genie
            else GenieOptions(
                traces=args.genie_traces,
                noise_traces=args.genie_noise_traces,
                speed_bins=args.genie_speed_bins,
                order=args.genie_order,
                seed=args.seed,
                crlb=not args.no_genie_crlb,
            ),
        )
        checkpoint = args.checkpoint
        if checkpoint == "pretrained":
            from leakgym.shipped import pretrained_path

            checkpoint = pretrained_path("classifier")
        started = time.perf_counter()
        metrics = evaluate_detector(checkpoint, args.data, args.out, options)
    except (ConfigError, CheckpointError, DatasetError, FileNotFoundError) as exc:
        return _fail(parser, exc)
    print(metrics_table(metrics))
    print(f"wrote {args.out}/metrics.json and plots in {time.perf_counter() - started:.0f} s")
    return 0


def metrics_table(metrics: dict) -> str:
    """A short text table of the headline figures of an evaluation."""
    lines = [
        f"{'split':8s} {'method':22s} {'ROC-AUC':>8s} {'AUC>=2mm,2bar':>14s} {'phi MAE':>8s} "
        f"{'phi MAE>=2mm':>13s} {'windows/s':>10s}"
    ]
    for split, block in metrics.get("splits", {}).items():
        for method, m in block.get("methods", {}).items():
            lines.append(
                f"{split:8s} {method:22s} {m['roc_auc']:8.4f} {m['subset']['roc_auc']:14.4f} "
                f"{m['phi']['all']['mae_deg']:8.2f} {m['subset']['phi']['mae_deg']:13.2f} "
                f"{metrics['inference'].get(method, {}).get('windows_per_s', float('nan')):10.0f}"
            )
    for split, block in metrics.get("splits", {}).items():
        genie = block.get("genie")
        if genie:
            at = "; ".join(
                f"at {name}'s rate {d['recall']:.3f} vs genie {d['genie_recall']:.3f}"
                for name, d in genie["detectors"].items()
            )
            lines.append(
                f"{split:8s} {'genie bound':22s} {genie['roc_auc']:8.4f} (Gaussian {genie['gaussian_roc_auc']:.4f}); "
                f"recall {at}"
            )
            lines.extend(_bound_lines(split, genie))
    ideal = metrics.get("ideal")
    if ideal:
        for method, m in ideal.get("methods", {}).items():
            mid = m.get("mid_snr")
            if mid:
                lines.append(
                    f"ideal    {method:22s} mid-SNR bin {mid['snr_db'][0]:.0f}-{mid['snr_db'][1]:.0f} dB: "
                    f"phi RMSE {mid['rmse_deg']:.2f} deg, bound {mid['bound_rmse_deg']:.2f} deg, "
                    f"efficiency {mid['efficiency']:.2f}"
                )
    return "\n".join(lines)


def _bound_lines(split: str, genie: dict) -> list[str]:
    """Recrossed leaks and the angle and size against their bounds under the pipe noise, of one split."""
    lines = []
    recrossed = genie.get("recrossed")
    if recrossed and recrossed["leaks"]:
        at = "; ".join(
            f"{name} {d['roc_auc']:.3f}, recall {d['recall']:.2f}, phi MAE {d.get('phi_mae_deg', float('nan')):.1f} deg"
            for name, d in recrossed["detectors"].items()
        )
        lines.append(
            f"{split:8s} {'recrossed leaks':22s} n {recrossed['leaks']}: ROC-AUC genie {recrossed['roc_auc']:.3f}; {at}"
        )
    elif recrossed is not None:
        lines.append(f"{split:8s} {'recrossed leaks':22s} none in these traces")
    est = genie.get("estimation")
    if est:
        verdict = est["phi_verdict"]
        lo, hi = verdict["bound_range_deg"]
        lines.append(
            f"{split:8s} {'pipe-noise CRLB':22s} all leaks: phi bound RMS {est['phi_bound_rms_deg']:.2f} deg, "
            f"F_z {100 * est['fz_bound_rms_rel']:.1f} %, diameter {100 * est['diameter_bound_rms_rel']:.1f} %"
        )
        for name, d in est["detectors"].items():
            v = verdict["detectors"][name]
            met = "no cells" if v["met"] is None else ("met" if v["met"] else "not met")
            size = f", F_z log-RMSE / bound {d['fz_ratio']:.2f}x" if "fz_ratio" in d else ""
            size += f", diameter {d['diameter_ratio']:.2f}x" if "diameter_ratio" in d else ""
            cells = f"{v['within']}/{v['cells']} ({met}, worst {v['worst_ratio']:.2f}x)"
            lines.append(
                f"{split:8s} {name:22s} phi RMSE / bound {d['phi_ratio']:.2f}x{size}; cells with bound {lo:g}-{hi:g} "
                f"deg within {verdict['max_ratio']:g}x: {cells}"
            )
    return lines
