"""Time to build configs (the env at v0 and v1, a dataset config with its splits), for comparing trees.

Config construction runs every declared field check (``leakgym.config.validate``); this
measures it, for comparing a change of the config system with the commit before it:

    python benchmarks/bench_config.py                      # this checkout
    rm -rf /tmp/base && mkdir /tmp/base && git archive <rev> | tar -x -C /tmp/base
    cp benchmarks/bench_config.py /tmp/base/benchmarks/ && (cd /tmp/base && python benchmarks/bench_config.py)

The script puts its own tree first on ``sys.path`` and prints which ``leakgym`` it timed.
Prints the median of 7 repeats, in ms per build, and the load average.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT))

from leakgym.datasets.config import dataset_config  # noqa: E402
from leakgym.envs.config import build_config  # noqa: E402


def median_ms(fn, number: int) -> float:
    times = []
    for _ in range(7):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - start) / number * 1e3)
    return statistics.median(times)


def main() -> None:
    configs = ROOT / "configs"
    cases = {
        "build_config() v0": (lambda: build_config(), 200),
        "build_config(version='v1')": (lambda: build_config(version="v1"), 200),
        "dataset_config(dataset/small.yaml)": (lambda: dataset_config(configs / "dataset" / "small.yaml"), 20),
    }
    for name, (fn, number) in cases.items():
        fn()
        print(f"{name:<40} {median_ms(fn, number):8.3f} ms")
    import leakgym

    print(f"leakgym from {Path(leakgym.__file__).parent}; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
