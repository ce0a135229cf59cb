"""What checking a dataset's checksums costs, next to what training pays to read it anyway.

Run ``python benchmarks/bench_checksums.py`` (``--traces 40000`` for a quicker run). It
writes a dataset-shaped directory with the default config's ``train`` split shapes
(configs/dataset/default.yaml: 160 000 traces of 248 samples; random data, written with
the generator's own :class:`~leakgym.datasets.storage.NpyAppender`), then times, with the
files in the page cache as they are right after generation:

* the checks every open does (manifest checksum, every array's header and size);
* the SHA-256 of every array of the split (done the first time a split is used);
* what ``train.py classifier`` does with the split anyway: copy it into memory
  (``TraceTensors.from_split``: ``np.array`` of each memory map).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from leakgym.datasets.storage import FORMAT, NpyAppender, check_array_file, load_dataset, write_manifest

TRACE = 248  # samples per trace of configs/dataset/default.yaml (128 + 6 * 20)
FIELDS = {
    "forces": ("float32", (TRACE, 2)),
    "speed": ("float32", (TRACE,)),
    "pressure": ("float32", ()),
    "kind": ("uint8", ()),
    "event_sample": ("int16", ()),
    "leak": ("bool", ()),
}


def build(directory: Path, traces: int, chunk: int = 4096) -> int:
    rng = np.random.default_rng(0)
    (directory / "train").mkdir(parents=True)
    files = {}
    for name, (dtype, shape) in FIELDS.items():
        writer = NpyAppender(directory / "train" / f"{name}.npy", dtype, (traces, *shape))
        for start in range(0, traces, chunk):
            n = min(chunk, traces - start)
            writer.append(
                rng.standard_normal((n, *shape)).astype(dtype)
                if dtype == "float32"
                else np.zeros((n, *shape), dtype=dtype)
            )
        files[name] = {"path": f"train/{name}.npy", "sha256": writer.close(), "dtype": dtype, "shape": [traces, *shape]}
    layout = {"window_samples": 128, "stride": 20, "calls": 7, "trace_samples": TRACE}
    write_manifest(
        directory,
        {
            "format": FORMAT,
            "splits": {"train": {"traces": traces, "files": files, "layout": layout}},
            "layout": {**layout, "sample_rate_hz": 1000.0},
        },
    )
    return sum((directory / f["path"]).stat().st_size for f in files.values())


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--traces", type=int, default=160_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dir", default=None, help="where to write the files (default: a temporary directory)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="leakgym-checksums-", dir=args.dir))
    try:
        size = build(root / "data", args.traces)
        ds = load_dataset(root / "data", verify=False)
        entries = ds.manifest["splits"]["train"]["files"]

        def open_checks():
            load_dataset(root / "data", verify=False)

        def checksums():
            ds_full = load_dataset(root / "data")
            ds_full.split("train")

        def training_copy():
            split = load_dataset(root / "data", verify=False).split("train")
            for name in entries:
                np.array(split[name])

        t_open = best_of(open_checks, args.repeats)
        t_hash = best_of(checksums, args.repeats)
        t_copy = best_of(training_copy, args.repeats)
        [check_array_file(root / "data" / e["path"], e) for e in entries.values()]
        print(
            f"train split of {args.traces} traces: {size / 2**20:.0f} MiB in {len(entries)} arrays "
            f"(load average {os.getloadavg()[0]:.2f})"
        )
        print(f"  open (manifest checksum, headers, sizes): {t_open * 1e3:8.1f} ms")
        print(
            f"  open + SHA-256 of the split:              {t_hash * 1e3:8.1f} ms  ({size / 2**20 / t_hash:.0f} MiB/s)"
        )
        print(f"  training's in-memory copy of the split:   {t_copy * 1e3:8.1f} ms")
        print(f"  checksums cost {t_hash / t_copy:.2f}x the copy training makes anyway")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
