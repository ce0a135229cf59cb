"""Benchmark: does identification give back hidden robots, within its intervals, and what does it cost a detector?

Draws ``--draws`` robots from the scenario distribution around PipeInspection-v4's drum and
noise (``leakgym.identify.synthetic.draw_hidden``), simulates each one's taps and leak-free
runs, writes them as CSV and MATLAB ``.mat`` files, reads them back, identifies the drum and
the noise (``leakgym.identify.roundtrip.round_trip``), and reports per parameter the share
of draws whose truth lies in the reported 95 % interval (and how often it was identified),
and the detector loss: the detection rate of small leaks (0.7-1.5 mm, at 0.3 and 0.8 m/s) by a matched filter
calibrated on the identified simulator against one calibrated on the true simulator, on
the same traces of the true robot, with their false alarms and leak-free score
exceedances. Writes ``benchmarks/results/identify_roundtrip.json``.

    python benchmarks/bench_identify_roundtrip.py [--draws 50] [--detector-draws 50] [--seed 2000]
    python benchmarks/bench_identify_roundtrip.py --quick   # two draws, short runs, one detector comparison

Draw ``i`` uses seed ``--seed + i``; the result file records the range. Seeds 0-49 measured an
earlier estimator and 1000-1999 checked the current one while it was written (nothing in it is
tuned to them), so reported figures come from seeds 2000 and up.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np
from _result import write_result  # this folder is on sys.path when run as a script

from leakgym.config.checks import ConfigError
from leakgym.identify.roundtrip import round_trip


def wilson(k: int, n: int, z: float = 1.959963984540054) -> list[float]:
    """95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return [math.nan, math.nan]
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [centre - half, centre + half]


def summarise(trips: list[dict]) -> dict:
    """Coverage per parameter and the detector loss over the draws that measured it."""
    names = list(trips[0]["parameters"])
    coverage = {}
    for name in names:
        flags = [t["parameters"][name]["covered"] for t in trips]
        identified = [f for f in flags if f is not None]
        k = sum(identified)
        coverage[name] = {
            "draws": len(flags),
            "identified": len(identified),
            "covered": k,
            "coverage": k / len(identified) if identified else math.nan,
            "coverage_interval_95": wilson(k, len(identified)),
        }
    det = [t["detector"] for t in trips if t["detector"] is not None]
    detector = None
    if det:
        loss = np.array([d["detection_loss"] for d in det])
        leaks = sum(d["leaks"] for d in det)
        pooled = {
            name: {
                "detection_rate": sum(d[name]["detection_rate"] * d["leaks"] for d in det) / leaks,
                "false_alarms": sum(d[name]["false_alarms"] for d in det),
                "exceedance_mean": float(np.mean([d[name]["exceedance"] for d in det])),
            }
            for name in ("true", "identified")
        }
        ratio = np.array([d["exceedance_ratio"] for d in det], dtype=float)
        detector = {
            "draws": len(det),
            "leaks": leaks,
            "km": sum(d["km"] for d in det),
            "speeds_m_s": det[0]["speeds_m_s"],
            "diameter_mm": det[0]["diameter_mm"],
            **pooled,
            "detection_loss_mean": float(loss.mean()),
            "detection_loss_interval_95": [
                float(loss.mean() - 1.96 * loss.std(ddof=1) / math.sqrt(loss.size)) if loss.size > 1 else math.nan,
                float(loss.mean() + 1.96 * loss.std(ddof=1) / math.sqrt(loss.size)) if loss.size > 1 else math.nan,
            ],
            "exceedance_ratio_median": float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else math.nan,
        }
    return {"coverage": coverage, "detector": detector}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=50, help="hidden robots (default 50)")
    parser.add_argument("--detector-draws", type=int, default=50, help="of those, how many compare detectors")
    parser.add_argument(
        "--seed", type=int, default=2000, help="seed of the first draw (draw i uses seed + i; default 2000)"
    )
    parser.add_argument("--run-seconds", type=float, default=8.0, help="length of each leak-free run, s")
    parser.add_argument("--robots-per-speed", type=int, default=8, help="detector traces per speed and draw")
    parser.add_argument("--quick", action="store_true", help="a smoke run: two draws, 3 s runs, one detector check")
    parser.add_argument(
        "--out", default=None, help="result folder (default benchmarks/results; with --quick the current folder)"
    )
    args = parser.parse_args()
    if args.quick:
        args.draws, args.detector_draws, args.run_seconds, args.robots_per_speed = 2, 1, 3.0, 2
    trips, refused = [], []
    with tempfile.TemporaryDirectory() as work:
        for i in range(args.draws):
            try:
                trip = round_trip(
                    args.seed + i,
                    Path(work) / f"draw_{i}",
                    run_duration_s=args.run_seconds,
                    detector=i < args.detector_draws,
                    detector_options={"robots_per_speed": args.robots_per_speed},
                )
            except ConfigError as exc:  # identification refused this robot's recordings: a measured outcome
                refused.append({"seed": args.seed + i, "error": str(exc)})
                print(f"draw {i}: identification refused: {exc}", flush=True)
                continue
            trips.append(trip.to_dict())
            missed = [n for n, c in trip.covered.items() if c is False]
            loss = "" if trip.detector is None else f", detection loss {trip.detector['detection_loss']:+.3f}"
            print(f"draw {i} ({trip.source_format}): missed {missed or 'none'}{loss}", flush=True)
    summary = summarise(trips)
    print("| parameter | identified | covered | coverage (95 % interval) |")
    print("|---|---:|---:|---|")
    for name, c in summary["coverage"].items():
        low, high = c["coverage_interval_95"]
        print(
            f"| {name} | {c['identified']}/{c['draws']} | {c['covered']} | {c['coverage']:.2f} ({low:.2f}-{high:.2f}) |"
        )
    d = summary["detector"]
    if d:
        print(
            f"detection rate: true-calibrated {d['true']['detection_rate']:.3f}, identified-calibrated "
            f"{d['identified']['detection_rate']:.3f}; loss {d['detection_loss_mean']:+.3f} "
            f"({d['detection_loss_interval_95'][0]:+.3f} to {d['detection_loss_interval_95'][1]:+.3f}) over "
            f"{d['leaks']} leaks; false alarms {d['true']['false_alarms']} vs {d['identified']['false_alarms']} "
            f"in {d['km']:.2f} km"
        )
    if refused:
        print(f"identification refused {len(refused)} of {args.draws} draws (not counted in the coverage)")
    payload = {
        "draws": args.draws,
        "refused": refused,
        "detector_draws": min(args.detector_draws, args.draws),
        "seed": args.seed,
        "seed_range": [args.seed, args.seed + args.draws - 1],
        "run_seconds": args.run_seconds,
        "quick": args.quick,
        **summary,
        "trips": trips,
    }
    # A smoke run's file goes to the current folder, never among the result files.
    directory = Path(args.out) if args.out else (Path.cwd() if args.quick else None)
    path = write_result("identify_roundtrip", payload, directory=directory)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
