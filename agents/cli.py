"""Command-line entry point: ``python train.py <command>`` and the ``leakgym`` console script.

Each command lives with the code it drives and is imported only when used, so ``--help``
is instant and a command's heavy dependencies load only for that command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from leakgym.progname import program_name

# name -> (module:function taking argv, one-line summary)
COMMANDS = {
    "quickstart": ("leakgym_agents.pipeline:main", "the whole pipeline on a small config (the default command)"),
    "inspect": ("leakgym.inspection:main", "one constant-speed inspection with the baseline detector"),
    "dataset": ("leakgym_agents.detection.cli:dataset_main", "generate a window dataset from the simulator"),
    "classifier": ("leakgym_agents.detection.cli:classifier_main", "train the torch leak classifier/regressor"),
    "evaluate-detector": (
        "leakgym_agents.detection.cli:evaluate_main",
        "evaluate a classifier checkpoint against the baselines and the bound",
    ),
    "policy": ("leakgym_agents.speed.cli:policy_main", "train a stable-baselines3 speed policy"),
    "evaluate": ("leakgym_agents.speed.cli:evaluate_main", "evaluate a speed policy against the baselines"),
    "benchmark": (
        "leakgym_agents.benchmark_cli:main",
        "leaderboard rows of agents on the fixed held-out sections, and their aggregate across seeds",
    ),
    "sweep": ("leakgym_agents.sweep:main", "many policy trials (seeds, grid, Optuna) on Ray or locally, aggregated"),
    "identify": (
        "leakgym.identify.cli:main",
        "calibrate the simulator to a robot's recordings (drum and noise fits, an env config overlay)",
    ),
    "paper": ("leakgym.paper:main", "reproductions of the paper (Table I, Fig. 5, observability)"),
}


def _resolve(target: str):
    module, function = target.split(":")
    return getattr(importlib.import_module(module), function)


def build_parser() -> argparse.ArgumentParser:
    prog = program_name()
    parser = argparse.ArgumentParser(
        prog=prog,
        description="leakgym: train and evaluate leak detectors and speed policies for the in-pipe "
        "robotic leak detector. With no command, runs the quickstart pipeline.",
        epilog=f"Run '{prog} COMMAND --help' for a command's options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, summary) in COMMANDS.items():
        sub.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
        argv = ["quickstart", *argv]
    if argv[0] in ("-h", "--help"):
        build_parser().print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        build_parser().error(f"unknown command {name!r}; choose from {', '.join(COMMANDS)}")
    try:
        result = _resolve(COMMANDS[name][0])(rest)
    except OSError as exc:  # a full disk, a busy output, a missing file: the message says which
        print(f"{program_name(name)}: error: {exc}", file=sys.stderr)
        return 1
    return int(result or 0)


if __name__ == "__main__":
    raise SystemExit(main())
