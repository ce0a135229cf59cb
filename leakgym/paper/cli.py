"""Command line of the paper's reproductions: ``python -m leakgym.paper table1 | fig5 | observability``."""

from __future__ import annotations

import argparse

from .experiments import observability_report, reproduce_fig5
from .identification import reproduce_table1
from .plots import plot_fig5, plot_table1


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m leakgym.paper", description="Reproduce the paper's Table I, Fig. 5 and observability analysis."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_fig = sub.add_parser("fig5", help="impulses at phi_i = i pi/4: write Fig. 5 as PNG")
    p_fig.add_argument("--out", required=True, help="output PNG path")
    p_fig.add_argument("--tilt-deg", type=float, default=1.0, help="peak drum tilt of each impulse, degrees")
    p_tab = sub.add_parser("table1", help="identify wn, zeta from simulated impulses and compare with Table I")
    p_tab.add_argument("--plot", default=None, help="also write the fits as a PNG here")
    p_tab.add_argument("--tilt-deg", type=float, default=1.0, help="peak drum tilt of each impulse, degrees")
    p_obs = sub.add_parser("observability", help="controllability, observability and the Observability Rule")
    p_obs.add_argument("--n-beta", type=int, default=360, help="grid steps of beta over a full turn (even)")
    return parser


def main(argv=None) -> int:
    """Command-line entry point; ``argv`` defaults to ``sys.argv[1:]``. Returns 0 on success."""
    args = _build_parser().parse_args(argv)
    if args.command == "fig5":
        result = reproduce_fig5(tilt_deg=args.tilt_deg)
        print(result.format())
        print(f"wrote {plot_fig5(result, args.out)}")
    elif args.command == "table1":
        result = reproduce_table1(tilt_deg=args.tilt_deg)
        print(result.format())
        if args.plot:
            print(f"wrote {plot_table1(result, args.plot)}")
    else:
        print(observability_report(n_beta=args.n_beta))
    return 0
