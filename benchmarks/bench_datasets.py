"""Benchmark of dataset generation: rate, and peak memory against dataset size.

Run ``python benchmarks/bench_datasets.py`` (``--quick`` for a shorter run). Each size is
generated in a fresh subprocess that reports its own peak resident memory, so the sizes do
not share a high-water mark. Writing is chunked (one simulator batch at a time), so peak
memory should stay flat as the dataset grows; generation time should grow linearly. Prints
one table; the machine's load is shown beside it, since the figures are wall times on a
possibly shared machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r"""
import json, resource, sys, time
from leakgym.datasets import dataset_config, generate_dataset
from leakgym.envs.config import load_yaml
traces, out, batch = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
data = load_yaml(sys.argv[4])
data["splits"] = {"train": traces}
data["batch_size"] = batch
config = dataset_config(data)
start_cpu = time.process_time()
manifest = generate_dataset(config, out, seed=0, progress=False)
print(json.dumps({"elapsed_s": manifest["_elapsed_s"], "cpu_s": time.process_time() - start_cpu,
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                  "calls": manifest["layout"]["calls"]}))
"""


def measure(traces: int, batch: int, config: Path, workdir: Path) -> dict:
    out = workdir / f"d{traces}"
    result = subprocess.run(
        [sys.executable, "-c", CHILD, str(traces), str(out), str(batch), str(config)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    figures["disk_mib"] = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 2**20
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes 4k, 16k (default 10k, 40k, 160k)")
    parser.add_argument("--config", default=str(ROOT / "configs" / "dataset" / "default.yaml"))
    parser.add_argument("--batch-size", type=int, default=4096)
    args = parser.parse_args(argv)
    sizes = (4_000, 16_000) if args.quick else (10_000, 40_000, 160_000)
    load = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_datasets.") as tmp:
        for traces in sizes:
            f = measure(traces, args.batch_size, Path(args.config), Path(tmp))
            rows.append((traces, f))
            for p in Path(tmp).iterdir():  # keep the disk use of the benchmark bounded
                shutil.rmtree(p)
    print(
        f"dataset generation ({args.config}, batch {args.batch_size}, {os.cpu_count()} CPUs, "
        f"load average {load:.1f} at start)"
    )
    print(
        f"{'traces':>8s} {'windows':>9s} {'wall s':>8s} {'cpu s':>8s} {'traces/s':>9s} {'windows/s':>10s} "
        f"{'peak RSS MiB':>13s} {'disk MiB':>9s}"
    )
    for traces, f in rows:
        windows = traces * f["calls"]
        print(
            f"{traces:8d} {windows:9d} {f['elapsed_s']:8.1f} {f['cpu_s']:8.1f} {traces / f['elapsed_s']:9.0f} "
            f"{windows / f['elapsed_s']:10.0f} {f['peak_rss_mib']:13.0f} {f['disk_mib']:9.0f}"
        )
    traces, f = rows[-1]
    rate = traces / f["elapsed_s"]
    print(
        f"projected: 1e6 traces ({1e6 * f['calls']:.0f} detector windows) in {1e6 / rate / 60:.1f} min; "
        f"1e6 windows in {1e6 / (rate * f['calls']) / 60:.1f} min"
    )
    growth = rows[-1][1]["peak_rss_mib"] / rows[0][1]["peak_rss_mib"]
    print(f"peak memory grows {growth:.2f}x for {rows[-1][0] / rows[0][0]:.0f}x the traces (flat = chunked)")
    return 0


if __name__ == "__main__":
    started = time.perf_counter()
    code = main()
    print(f"benchmark took {time.perf_counter() - started:.0f} s")
    raise SystemExit(code)
