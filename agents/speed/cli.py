"""Command-line front ends of speed-policy training (``train.py policy``) and evaluation (``train.py evaluate``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from leakgym.progname import program_name
from leakgym.config.checks import ConfigError

from leakgym.io.errors import CheckpointError


def _next_run_dir(root: Path, algo: str, name: str) -> Path:
    """rl-zoo3's ``<root>/<algo>/<env name>_<k>`` with the next free ``k``."""
    base = root / algo
    k = 1
    while (base / f"{name}_{k}").exists():
        k += 1
    return base / f"{name}_{k}"


def policy_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("policy"),
        description="Train a stable-baselines3 speed policy (PPO by default, SAC by config) on the "
        "config's environment (leakgym/PipeInspection-v4 in the shipped configs) through the "
        "batched SB3 adapter. Writes an rl-zoo3-style "
        "run directory: final model, best_model.zip, evaluations.npz, periodic checkpoints, "
        "the resolved config and command, and VecNormalize statistics.",
        epilog="Examples:\n"
        "  python train.py policy --config configs/policy/ppo.yaml\n"
        "  python train.py policy --config configs/policy/sac.yaml --set n_timesteps=200000\n"
        "  python train.py policy --set env_kwargs.detector=runs/classifier/best.pt\n"
        "  python train.py policy --resume runs/policy/ppo/RUN/rl_model_400000_steps.zip\n"
        "Ctrl-C saves a checkpoint that --resume continues from.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--config",
        default=None,
        help="rl-zoo3-style YAML keyed by the env id (default: configs/policy/ppo.yaml, or "
        "the checkpoint's config with --resume)",
    )
    parser.add_argument(
        "--out",
        default=None,
        help="run directory (default: runs/policy/<algo>/<env name>_<k>, e.g. "
        "runs/policy/ppo/leakgym-PipeInspection-v4_1; "
        "with --resume, the checkpoint's directory)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (dotted paths, YAML values); repeatable",
    )
    parser.add_argument("--seed", type=int, default=None, help="override the config's seed")
    parser.add_argument(
        "--resume",
        default=None,
        metavar="CHECKPOINT.zip",
        help="continue training from a checkpoint up to n_timesteps in total",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def policy_main(argv: list[str]) -> int:
    """``train.py policy``: train a speed policy; exit code 0, 2 on bad input, 130 on Ctrl-C."""
    from .config import load_train_config
    from .training import train_policy

    args = policy_parser().parse_args(argv)
    try:
        if args.out is not None:
            out = Path(args.out)
        elif args.resume is not None:
            out = Path(args.resume).resolve().parent
        else:
            cfg = load_train_config(args.config, args.overrides)
            out = _next_run_dir(Path("runs") / "policy", cfg.algo, cfg.env_name)
        print(f"run directory: {out}", flush=True)
        started = time.perf_counter()
        final = train_policy(
            args.config,
            out,
            overrides=args.overrides,
            seed=args.seed,
            progress=not args.no_progress,
            resume=args.resume,
            argv=argv,
        )
    except KeyboardInterrupt as stop:
        checkpoint = str(stop) if str(stop) else None
        print("\ninterrupted: training stopped cleanly.", file=sys.stderr)
        if checkpoint:
            print(
                f"checkpoint saved: {checkpoint}\nresume with: python train.py policy --resume {checkpoint}",
                file=sys.stderr,
            )
        return 130
    except (ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"trained in {time.perf_counter() - started:.1f} s; final model: {final}")
    print(f"evaluate with: python train.py evaluate --policy {out}")
    return 0


def evaluate_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("evaluate"),
        description="Run a trained speed policy and every baseline (constant speeds, the heuristic) on the "
        "same held-out sections. Writes evaluation.json (return, recall, false alarms per km, "
        "phi MAE, effective speed, time per leak, each with a 95% bootstrap interval, and the "
        "Pareto-dominance verdict), pareto.png and example_episode.png, and prints a table.",
        epilog="Examples: python train.py evaluate --policy pretrained --episodes 200 --seed 20000 (the "
        "leaderboard's held-out figures); python train.py evaluate --policy runs/policy --best",
    )
    parser.add_argument(
        "--policy",
        required=True,
        help="run directory, model zip, or 'pretrained' (the default policy shipped in the package)",
    )
    parser.add_argument("--episodes", type=int, default=100, help="episodes per policy (default 100)")
    parser.add_argument(
        "--seed", type=int, default=1000, help="first held-out section seed (default 1000; training uses seeds >= 1e6)"
    )
    parser.add_argument("--out", default=None, help="output directory (default: <run>/eval_<seed>_<episodes>)")
    parser.add_argument(
        "--detector",
        default=None,
        help="detector in the loop: matched_filter or a classifier .pt (default: the policy's training detector)",
    )
    parser.add_argument("--best", action="store_true", help="use best_model.zip of a run directory")
    parser.add_argument("--render", action="store_true", help="also save the example episode as a GIF")
    parser.add_argument(
        "--render-every",
        type=int,
        default=10,
        metavar="STEPS",
        help="control steps (20 ms) between GIF frames (default 10)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def evaluate_main(argv: list[str]) -> int:
    """``train.py evaluate``: evaluate a policy against the baselines; 0, or 2 on bad input."""
    from .tables import dominance_lines, format_table
    from .evaluation import evaluate_policies
    from .trained_policy import resolve_policy_path

    args = evaluate_parser().parse_args(argv)
    try:
        path = resolve_policy_path(args.policy, args.best)
        default = Path("runs") / "pretrained" if args.policy == "pretrained" else path.parent
        out = Path(args.out) if args.out else default / f"eval_{args.seed}_{args.episodes}"
        started = time.perf_counter()
        report = evaluate_policies(
            path,
            args.episodes,
            args.seed,
            out,
            detector=args.detector,
            render=args.render,
            progress=not args.no_progress,
            render_every=args.render_every,
        )
    except (ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        f"{args.episodes} held-out sections (seeds {args.seed}..{args.seed + args.episodes - 1}), "
        f"detector {report['detector']}, {time.perf_counter() - started:.1f} s"
    )
    print(f"policy {report['policy']} sha256 {report['policy_sha256']}")
    if report["detector_file"] is not None:
        print(f"detector {report['detector_file']} sha256 {report['detector_sha256']}")
    print(format_table(report["policies"]))
    print()
    for line in dominance_lines(report):
        print(line)
    print(f"\nreport: {out / 'evaluation.json'}")
    for name in report["figures"].values():
        print(f"figure: {out / name}")
    return 0
