"""Dataset generation rate with K workers against one process, side by side in one run.

    python benchmarks/bench_dataset_workers.py [--traces 16384] [--workers 2] [--backend auto]

Generates the same dataset (configs/dataset/small.yaml's simulator, one split of --traces
traces) once in this process and once with ``--workers`` workers, checks that the files are
byte-identical, and prints traces/s, the speed-up, the per-task overhead it implies and the
projected speed-up at more workers (Amdahl with the measured serial share).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import generate_dataset
from leakgym_agents.distributed import Backend, batch_mapper


def run(config, out: Path, mapper=None) -> float:
    started = time.perf_counter()
    generate_dataset(config, out, seed=0, progress=False, map_batches=mapper)
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--traces", type=int, default=16384)
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backend", default="auto", choices=("auto", "ray", "local"))
    args = parser.parse_args(argv)
    config = dataset_config("configs/dataset/small.yaml", batch_size=args.batch_size, splits={"train": args.traces})
    backend = Backend(kind=args.backend, workers=args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run(config, tmp / "warm", None)  # compile the kernel in this process first
        mapper = batch_mapper(backend)
        try:
            run(config, tmp / "warm_workers", mapper)  # start the workers and compile there
            one = run(config, tmp / "one", None)
            many = run(config, tmp / "many", mapper)
        finally:
            mapper.close()
        same = all(
            (tmp / "one" / p.relative_to(tmp / "many")).read_bytes() == p.read_bytes()
            for p in (tmp / "many").rglob("*.npy")
        )
    batches = -(-args.traces // args.batch_size)
    speedup = one / many
    k = args.workers
    # Amdahl: many = one * (s + (1 - s) / k)  ->  serial share s
    serial = max((many / one - 1.0 / k) / (1.0 - 1.0 / k), 0.0) if k > 1 else 0.0
    load = os.getloadavg()
    print(
        f"{args.traces} traces in {batches} batches of {args.batch_size}, backend {backend.resolved} "
        f"(load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})"
    )
    print("| run | s | traces/s |")
    print("|---|---:|---:|")
    print(f"| one process | {one:.2f} | {args.traces / one:,.0f} |")
    print(f"| {k} workers | {many:.2f} | {args.traces / many:,.0f} |")
    print(
        f"speed-up {speedup:.2f}x; byte-identical: {same}; serial share {serial:.3f} "
        f"({serial * one / batches * 1e3:.1f} ms per batch of overhead)"
    )
    if serial >= 1.0:
        print(
            "no speed-up to project from: one process already keeps every core busy here "
            "(the compiled kernel is parallel over robots)"
        )
        return 0 if same else 1
    for workers in (4, 8, 16):
        print(f"projected at {workers} workers: {1.0 / (serial + (1.0 - serial) / workers):.1f}x")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
