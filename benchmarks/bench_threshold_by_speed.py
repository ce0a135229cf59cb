"""Benchmark: would an alarm threshold that keeps false alarms per km constant find more leaks fast?

A robot that drives faster makes fewer detector calls per km (one per control step), so at
one threshold its false alarms per km could fall with speed, and a threshold lowered at
speed, to the same false alarms per km, would find more leaks there. That is the question
behind the one missed cell of the detector's robustness target (the heuristic under accelerations at
the drive's limit passes most leaks fast, where every detector finds fewer).

This runs whole unperturbed constant-speed episodes (``bench_detector_speed_robustness.measure``)
at each ``--commands`` speed with the detector's threshold times each ``--scales`` factor,
and prints recall and false alarms per km. For each speed it then interpolates, log-linearly
in false alarms per km between neighbouring scales, the scale that gives the false alarms per
km of the reference speed (``--reference-command``) at scale 1, and the recall there: what an
equal-false-alarms-per-km threshold would find at that speed.

    python benchmarks/bench_threshold_by_speed.py --sections 300 --json out.json

Figures depend only on the seeds (the rollout is deterministic); the wall time and load
average are printed.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

if __package__:  # imported, or python -m benchmarks.bench_threshold_by_speed
    from .bench_detector_speed_robustness import measure
else:  # python benchmarks/bench_threshold_by_speed.py: this folder is on sys.path
    from bench_detector_speed_robustness import measure


def equal_rate_point(rows: list[dict], target: float) -> tuple[float, float] | None:
    """``(scale, recall)`` where false alarms per km reach ``target``, interpolated between the
    two neighbouring scales log-linearly in the rate (and linearly in recall); None when no
    pair of scales brackets it (or a rate in the pair is 0)."""
    rows = sorted(rows, key=lambda r: -r["scale"])  # high threshold (few alarms) first
    for a, b in zip(rows, rows[1:]):
        ra, rb = a["false_alarms_per_km"], b["false_alarms_per_km"]
        if ra > 0 and rb > 0 and min(ra, rb) <= target <= max(ra, rb):
            w = 0.0 if ra == rb else (math.log(target) - math.log(ra)) / (math.log(rb) - math.log(ra))
            return a["scale"] + w * (b["scale"] - a["scale"]), a["recall"] + w * (b["recall"] - a["recall"])
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="pretrained", help="LeakNet checkpoint (default: the shipped one)")
    parser.add_argument("--sections", type=int, default=300, help="episodes per cell (seeds from --seed)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--env-version", default="v1")
    parser.add_argument("--commands", default="0.2,0.5,0.8", help="normalised constant commands")
    parser.add_argument("--scales", default="1.15,1.0,0.85,0.7,0.55", help="threshold factors")
    parser.add_argument("--reference-command", type=float, default=0.5)
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    import torch

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config
    from leakgym.shipped import pretrained_path

    torch.set_num_threads(1)
    config = build_config(version=args.env_version)
    checkpoint = os.fspath(pretrained_path("classifier")) if args.checkpoint == "pretrained" else args.checkpoint
    base = make_detector(checkpoint, config.simulator, batch_invariant=config.episode.batch_invariant).threshold
    commands = [float(x) for x in args.commands.split(",") if x]
    scales = [float(x) for x in args.scales.split(",") if x]
    if args.reference_command not in commands or 1.0 not in scales:
        parser.error("--commands must hold --reference-command and --scales must hold 1.0")
    seeds = np.arange(args.seed, args.seed + args.sections)
    vmax = config.simulator.robot.max_speed
    out: dict = {
        "load_average": os.getloadavg(),
        "sections": args.sections,
        "seed": args.seed,
        "env_version": args.env_version,
        "checkpoint": checkpoint,
        "threshold": base,
        "rows": [],
    }
    started = time.perf_counter()
    print(
        f"{args.sections} sections from seed {args.seed}, {args.env_version}, threshold {base:.4g}; load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    print(f"{'speed m/s':>9s} {'scale':>6s} {'recall':>7s} {'FA':>5s} {'FA/km':>7s}")
    for command in commands:
        for scale in scales:
            spec = {"checkpoint": checkpoint, "threshold": base * scale}
            detector = make_detector(spec, config.simulator, batch_invariant=config.episode.batch_invariant)
            m = measure(config, detector, "constant", "none", seeds, command=command)
            m.pop("_passes")
            out["rows"].append(dict(command=command, speed_m_s=command * vmax, scale=scale, **m))
            print(
                f"{command * vmax:9.2f} {scale:6.2f} {m['recall']:7.3f} {m['false_alarms']:5d} "
                f"{m['false_alarms_per_km']:7.2f}",
                flush=True,
            )
    reference = next(r for r in out["rows"] if r["command"] == args.reference_command and r["scale"] == 1.0)
    target = reference["false_alarms_per_km"]
    print(f"at {target:.2f} false alarms per km (speed {args.reference_command * vmax:.2f} m/s, scale 1):")
    out["equal_rate"] = {"false_alarms_per_km": target, "points": []}
    for command in commands:
        rows = [r for r in out["rows"] if r["command"] == command]
        at_one = next(r for r in rows if r["scale"] == 1.0)
        point = equal_rate_point(rows, target)
        entry = {
            "speed_m_s": command * vmax,
            "recall_at_scale_1": at_one["recall"],
            "scale": None if point is None else point[0],
            "recall": None if point is None else point[1],
        }
        out["equal_rate"]["points"].append(entry)
        told = "outside the scales" if point is None else f"scale {point[0]:.3f}, recall {point[1]:.3f}"
        print(f"  {command * vmax:.2f} m/s: recall {at_one['recall']:.3f} at scale 1; {told}")
    out["wall_s"] = time.perf_counter() - started
    out["load_average_end"] = os.getloadavg()
    print(f"wall {out['wall_s']:.0f} s; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.json:
        from leakgym.io.jsonfiles import atomic_write_json

        atomic_write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
