"""``train.py benchmark``: leaderboard rows of the baselines and trained policies, and their aggregate.

Every agent plays the protocol's sections (:mod:`leakgym.benchmark.protocol`: the
recommended env id, 200 held-out sections, the shipped LeakNet in the loop) and gets one
JSON row per (agent, training seed) in ``benchmarks/results/leaderboard/``: the
baselines, trained run folders (``--policy RUN [RUN ...]``), or every finished trial of a
``train.py sweep`` folder (``--sweep SWEEP_DIR``, one row per training seed; with
``--select validation`` each trial's checkpoint is chosen on the sweep's validation sections
first, :mod:`.selection`);
``--aggregate`` reads rows and prints rliable's aggregate across seeds
(:mod:`leakgym.benchmark.aggregate`). ``python -m benchmarks.report`` renders
``docs/leaderboard.md`` from the rows.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from leakgym.benchmark.protocol import FIRST_SEED, RECOMMENDED_ENV_ID, BenchmarkProtocol
from leakgym.progname import program_name

DEFAULT_ROWS = Path("benchmarks/results/leaderboard")
QUICK_ROWS = Path("runs/leaderboard_quick")
QUICK_SECTIONS = 8
BASELINES = ("constant", "heuristic", "oracle")


def benchmark_parser() -> argparse.ArgumentParser:
    prog = program_name("benchmark")
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Evaluate agents on the benchmark protocol (fixed held-out sections of "
        f"{RECOMMENDED_ENV_ID}, the standard metrics) and write one leaderboard row per (agent, training "
        "seed); or aggregate rows across training seeds with rliable (IQM, optimality gap, probability "
        "of improvement over the heuristic, bootstrap intervals). Any agent can enter from Python: "
        "see leakgym.benchmark.",
        epilog=f"Examples: {prog} --baselines  |  {prog} --policy runs/ppo --training-seed 0  |  "
        f"{prog} --policy pretrained --name ppo-residual-leaknet  |  "
        f"{prog} --sweep runs/sweep/ppo_seeds10_leaknet --name ppo-residual-leaknet  |  "
        f"{prog} --sweep runs/sweep/ppo_seeds10_leaknet --select validation  |  "
        f"{prog} --aggregate {DEFAULT_ROWS}  |  {prog} --baselines --quick (a few sections, for CI)",
    )
    what = parser.add_argument_group("what to evaluate (one of)")
    what.add_argument(
        "--baselines",
        nargs="*",
        choices=BASELINES,
        default=None,
        metavar="KIND",
        help="the constant-speed front, the heuristic and the privileged oracle (or only the KINDs "
        f"named: {', '.join(BASELINES)})",
    )
    what.add_argument(
        "--policy",
        nargs="+",
        default=None,
        metavar="RUN",
        help="trained SB3 run folders or model zips (a shell glob: one row each), or 'pretrained'",
    )
    what.add_argument(
        "--sweep",
        default=None,
        metavar="SWEEP_DIR",
        help="a train.py sweep output folder: one row per training seed, from each finished trial's policy",
    )
    what.add_argument(
        "--aggregate",
        nargs="+",
        default=None,
        metavar="ROWS",
        help="row files or folders of rows to aggregate across training seeds (no evaluation)",
    )
    policy = parser.add_argument_group("trained policy")
    policy.add_argument("--best", action="store_true", help="use a run folder's best_model.zip")
    policy.add_argument(
        "--select",
        choices=("validation",),
        default=None,
        help="with --sweep: per trial, play every checkpoint (final, best_model.zip, rl_model_<N>_steps.zip) "
        "on the sweep's validation sections (its evaluation seed and episodes) and enter the one of highest "
        "mean return; validation returns are cached in each trial folder (or under --out/validation/)",
    )
    policy.add_argument(
        "--validation-episodes",
        type=int,
        default=100,
        metavar="N",
        help="with --select validation: the first N of the sweep's evaluation sections (default 100)",
    )
    policy.add_argument(
        "--name", default=None, help="the row's agent name (default: from the checkpoint, e.g. ppo-residual)"
    )
    policy.add_argument(
        "--training-seed",
        type=int,
        default=None,
        help="the training seed, with one --policy (default: the checkpoint's config seed; a sweep's trial seed)",
    )
    proto = parser.add_argument_group("protocol (rows of different protocols are not compared)")
    proto.add_argument("--env-id", default=RECOMMENDED_ENV_ID, help=f"registered env id (default {RECOMMENDED_ENV_ID})")
    proto.add_argument("--sections", type=int, default=200, help="held-out sections (default 200)")
    proto.add_argument("--first-seed", type=int, default=FIRST_SEED, help=f"first section seed (default {FIRST_SEED})")
    proto.add_argument(
        "--detector",
        default="pretrained",
        help="detector in the loop: pretrained (LeakNet, default), matched_filter, or a .pt",
    )
    proto.add_argument(
        "--quick", action="store_true", help=f"only {QUICK_SECTIONS} sections, rows to {QUICK_ROWS} (a smoke test)"
    )
    out = parser.add_argument_group("output")
    out.add_argument("--out", default=None, help=f"folder of the rows (default {DEFAULT_ROWS})")
    out.add_argument("--json", default=None, help="with --aggregate: also write the aggregate to this JSON file")
    out.add_argument("--low", default="heuristic", help="with --aggregate: the agent scored 0 (default heuristic)")
    out.add_argument("--high", default="oracle", help="with --aggregate: the agent scored 1 (default oracle)")
    out.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def _protocol(args) -> BenchmarkProtocol:
    sections = QUICK_SECTIONS if args.quick else args.sections
    return BenchmarkProtocol(env_id=args.env_id, first_seed=args.first_seed, sections=sections, detector=args.detector)


def _summary(row) -> str:
    m = row["metrics"]

    def f(key, digits):
        return "n/a" if m[key] is None else f"{m[key]:.{digits}f}"

    return (
        f"return {f('return', 2)}, recall {f('recall', 3)}, {f('effective_speed_m_s', 3)} m/s, "
        f"{f('false_alarms_per_km', 1)} FA/km, phi error {f('phi_mae_deg', 1)} deg"
    )


def _agents(args, protocol: BenchmarkProtocol, out: Path):
    """(name, agent, training seed, kind, privileged, description, details) for each row to make."""
    if args.baselines is None:
        runs = _runs(args)  # bad input fails before anything loads
        from leakgym_agents.speed.trained_policy import resolve_policy_path

        if args.select is None:
            runs = [(resolve_policy_path(run, args.best), seed, None) for run, seed, _ in runs]
        else:
            from leakgym_agents.selection import validation_protocol

            runs = [
                (run, seed, validation_protocol(protocol, trial.evaluation, args.validation_episodes, f"trial {run}"))
                for run, seed, trial in runs
            ]
    config = protocol.config()
    if args.baselines is not None:
        from leakgym_agents.speed.baselines import HeuristicPolicy, OraclePolicy, constant_speed_grid

        kinds = args.baselines or BASELINES
        if "constant" in kinds:
            for p in constant_speed_grid(config):
                yield (
                    f"constant-{p.speed:.2f}",
                    p,
                    None,
                    "baseline",
                    False,
                    f"constant speed {p.speed:.2f} m/s (command {p.command:g})",
                    {},
                )
        if "heuristic" in kinds:
            yield (
                "heuristic",
                HeuristicPolicy(config),
                None,
                "baseline",
                False,
                "hand policy: slow at joints, re-check",
                {},
            )
        if "oracle" in kinds:
            yield "oracle", OraclePolicy(config), None, "baseline", True, "knows the leaks: slow only over them", {}
        return
    from leakgym.envs.build import env_detector

    detector = env_detector(protocol.detector, config)
    made: dict[tuple[str, int], Path] = {}
    for path, seed, validation in runs:
        selection = None
        if validation is not None:
            from leakgym_agents.selection import select_checkpoint

            run = Path(path)
            path, selection = select_checkpoint(
                run.parent,
                run,
                validation,
                config,
                detector,
                out,
                progress=not args.no_progress,
                label=f"seed {seed} ({run.parent.name})",
                log=lambda line: print(line, flush=True),
            )
        entry = _trained_agent(args, protocol, config, detector, path, seed)
        if selection is not None:
            name, agent, seed, kind, privileged, description, details = entry
            if args.name is None:
                name += "-selected"
            description += f", checkpoint chosen on validation ({selection['chosen']})"
            entry = (name, agent, seed, kind, privileged, description, {**details, "selection": selection})
        key = (entry[0], entry[2])
        if key in made:
            raise ValueError(
                f"{os.fspath(path)} and {os.fspath(made[key])} are both agent {key[0]!r} seed {key[1]}: "
                "one row file each, so give them different --name or seeds"
            )
        made[key] = path
        yield entry


def _runs(args) -> list[tuple[str, int | None, object]]:
    """(run folder or zip, training seed or None for the checkpoint's, the sweep's trial or
    None) of each trained row."""
    if args.select is not None and args.sweep is None:
        raise ValueError("--select validation is for --sweep: validation sections are the sweep's")
    if args.select is not None and args.best:
        raise ValueError("--select validation chooses among all checkpoints: leave out --best")
    if args.sweep is not None:
        from leakgym_agents.sweep_trials import sweep_runs

        if args.training_seed is not None:
            raise ValueError("--training-seed is not for --sweep: each trial's seed is its row's")
        return [(os.fspath(r.run_dir), r.seed, r) for r in sweep_runs(args.sweep)]
    if args.training_seed is not None and len(args.policy) > 1:
        raise ValueError(
            f"--training-seed names one run's seed, but {len(args.policy)} policies were given: "
            "each then takes its checkpoint's seed"
        )
    return [(p, args.training_seed, None) for p in args.policy]


def _trained_agent(args, protocol: BenchmarkProtocol, config, detector, path: Path, seed: int | None):
    from leakgym_agents.speed.trained_policy import trained_policy

    policy, meta = trained_policy(path, config, detector)
    residual = bool(meta.get("residual", False))
    name = args.name or (str(meta.get("algo", "policy")).lower().replace("_", "-") + ("-residual" if residual else ""))
    recorded = (meta.get("train_config") or {}).get("seed")
    if seed is None:
        seed = recorded
    elif args.sweep is not None and recorded is not None and int(recorded) != seed:
        raise ValueError(f"{os.fspath(path)} was trained with seed {recorded} but its trial says {seed}")
    if seed is None:
        raise ValueError(f"{os.fspath(path)} names no training seed: pass --training-seed")
    trained_with = meta.get("detector")
    if trained_with is not None and trained_with != protocol.detector:
        print(
            f"note: {os.fspath(path)} was trained with detector {trained_with!r}; "
            f"the protocol runs {protocol.detector!r}",
            file=sys.stderr,
        )
    details = {
        "checkpoint": os.fspath(path),
        "algo": meta.get("algo"),
        "residual": residual,
        "trained_env_id": meta.get("env_id"),
        "trained_detector": trained_with,
        "timesteps": meta.get("num_timesteps"),
    }
    description = f"{meta.get('algo', 'policy')} {'residual over the heuristic' if residual else 'from scratch'}"
    return name, policy, int(seed), "trained", False, description, details


def _aggregate(args) -> int:
    from leakgym.benchmark.aggregate import aggregate, format_aggregate
    from leakgym.benchmark.protocol import read_rows
    from leakgym.io.jsonfiles import atomic_write_json, json_safe
    from leakgym.machine import git_commit, machine_block

    rows = read_rows(args.aggregate)
    result = aggregate(rows, low=args.low, high=args.high)
    print(format_aggregate(result))
    if args.json:
        record = {
            **result,
            "rows": [r["path"] for r in rows],
            "command": shlex.join(["python", "train.py", "benchmark", *sys.argv[2:]]),
            "commit": git_commit(),
            "machine": machine_block(),
        }
        atomic_write_json(args.json, json_safe(record))
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str]) -> int:
    """``train.py benchmark``; 0, or 2 on bad input."""
    parser = benchmark_parser()
    args = parser.parse_args(argv)
    chosen = [args.baselines is not None, args.policy is not None, args.sweep is not None, args.aggregate is not None]
    if sum(chosen) != 1:
        parser.error("choose exactly one of --baselines, --policy, --sweep and --aggregate")
    try:
        if args.aggregate is not None:
            return _aggregate(args)
        from leakgym.benchmark.protocol import evaluate_agent, leaderboard_row, write_row

        protocol = _protocol(args)
        out = Path(args.out) if args.out else (QUICK_ROWS if args.quick else DEFAULT_ROWS)
        command = shlex.join(["python", "train.py", "benchmark", *argv])
        print(
            f"protocol: {protocol.env_id}, {protocol.sections} sections (seeds {protocol.first_seed}.."
            f"{protocol.first_seed + protocol.sections - 1}), detector {protocol.detector}"
        )
        for name, agent, seed, kind, privileged, description, details in _agents(args, protocol, out):
            results = evaluate_agent(agent, protocol, progress=not args.no_progress, desc=name)
            row = leaderboard_row(
                name,
                results,
                protocol,
                training_seed=seed,
                kind=kind,
                privileged=privileged,
                description=description,
                details=details,
            )
            path = write_row(row, out, command=command)
            print(f"{name}{'' if seed is None else f' (seed {seed})'}: {_summary(row)} -> {path}")
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"{program_name('benchmark')}: error: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = ["benchmark_parser", "main"]
