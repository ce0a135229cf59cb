"""Benchmark: a LeakNet call by each inference path of ``TorchDetector``, side by side.

Run ``python benchmarks/bench_leaknet_latency.py`` (``--sizes``, ``--threads``). For each
batch size it scores the same windows with the shipped LeakNet through ``TorchDetector``'s
compiled pass (``forward="compiled"``, the default on a CPU), its traced graph
(``forward="eager"``, ``traced=True``) and the eager model (``traced=False``), in alternating
rounds in one process, and prints the best round of each (ms per call, windows/s), whether
the traced and eager outputs have the same bits, and the compiled outputs' largest deviation
from the eager ones (absolute, and relative to ``max(1, |eager|)``). ``--batch-invariant``
measures the environments' v2-v4 mode (padded batches and aligned layers for torch; the
compiled pass is batch-invariant as it is). The matched-filter inputs are part of each call.

``--forward-options`` also times the scoring model's inference alone (forward pass, decoding,
scores: the traced graph's work) by each CPU inference path at each size: eager, the traced
graph, the trace frozen and optimised for inference (``torch.jit.freeze`` +
``torch.jit.optimize_for_inference``), ``torch.compile``'s inductor (where a C compiler
exists; compiled once per batch size, its compile time printed) and the compiled pass of
:mod:`leakgym.learned.compiled`, with each path's largest deviation from the eager outputs.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _windows(n: int, rng: np.random.Generator):
    forces = 2.0 + 0.05 * rng.standard_normal((n, 128, 2))
    speed = rng.uniform(0.2, 1.2, (n, 1)) + 0.01 * rng.standard_normal((n, 128))
    return forces, speed, rng.uniform(2e5, 6e5, n)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64, 256, 1024])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the environments' default is 1)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=0.3, help="time per round and mode")
    parser.add_argument("--batch-invariant", action="store_true")
    parser.add_argument("--forward-options", action="store_true", help="also time the inference paths of the model")
    args = parser.parse_args(argv)
    import torch

    from leakgym.envs.config import build_config
    from leakgym.learned.detector import TorchDetector
    from leakgym.shipped import pretrained_path

    torch.set_num_threads(args.threads)
    modes = {"compiled": ("compiled", True), "traced": ("eager", True), "eager": ("eager", False)}
    detectors = {
        mode: TorchDetector.from_checkpoint(
            pretrained_path("classifier"),
            params=build_config(version="v1").simulator,
            batch_invariant=args.batch_invariant,
            forward=forward,
            traced=traced,
        )
        for mode, (forward, traced) in modes.items()
    }
    if detectors["traced"].inference_graph() is None:
        print("the traced graph could not be built or checked on this machine: its row is eager")
    rng = np.random.default_rng(0)
    print(
        f"# LeakNet per call by inference path; torch {torch.__version__}, {args.threads} thread(s), "
        f"batch_invariant={args.batch_invariant}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    print(
        "| windows | compiled ms | traced ms | eager ms | traced / compiled | compiled windows/s "
        "| traced = eager bits | compiled - eager: abs, rel |"
    )
    print("|---:|---:|---:|---:|---:|---:|---|---|")
    for n in args.sizes:
        inputs = _windows(n, rng)
        outs = {mode: d.predict(*inputs) for mode, d in detectors.items()}
        same = all(np.array_equal(outs["traced"][k], outs["eager"][k], equal_nan=True) for k in outs["eager"])
        deviation = [0.0, 0.0]
        for key, reference in outs["eager"].items():
            if reference.size:
                error = np.abs(outs["compiled"][key] - reference)
                deviation[0] = max(deviation[0], float(error.max()))
                deviation[1] = max(deviation[1], float((error / np.maximum(1.0, np.abs(reference))).max()))
        best = dict.fromkeys(detectors, float("inf"))
        for _ in range(args.rounds):
            for mode, detector in detectors.items():
                calls, start = 0, time.perf_counter()
                while time.perf_counter() - start < args.seconds:
                    detector.predict(*inputs)
                    calls += 1
                best[mode] = min(best[mode], (time.perf_counter() - start) / calls)
        print(
            f"| {n} | {best['compiled'] * 1e3:.3f} | {best['traced'] * 1e3:.3f} | {best['eager'] * 1e3:.3f} | "
            f"{best['traced'] / best['compiled']:.2f}x | {n / best['compiled']:,.0f} | {'yes' if same else 'NO'} | "
            f"{deviation[0]:.1e}, {deviation[1]:.1e} |",
            flush=True,
        )
    if args.forward_options:
        eager = detectors["eager"]
        forward_options(eager._scoring_model, args.sizes, args.rounds, args.seconds, plain=eager.model)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


def forward_options(model, sizes, rounds: int, seconds: float, plain=None) -> None:
    """Best ms per call of each inference path of ``model`` (eval mode) at each size, in
    alternating rounds, and its largest absolute deviation from the eager outputs. ``plain``:
    the LeakNet that ``model`` is the scoring twin of (the compiled pass reads its layers)."""
    import warnings

    import torch

    from leakgym.learned.compiled import CompiledLeakNet
    from leakgym.learned.model import OUTPUT_KEYS
    from leakgym.learned.traced import _example, _Inference, trace_inference

    wrapper = _Inference(model).eval()
    generator = torch.Generator().manual_seed(1)
    paths = {"eager": wrapper}
    graph = trace_inference(model)
    if graph is not None:
        paths["traced"] = graph
    with warnings.catch_warnings(), torch.inference_mode():
        warnings.simplefilter("ignore")
        try:
            traced = torch.jit.trace(wrapper, _example(model, 4, generator), check_trace=False, strict=False)
            paths["frozen"] = torch.jit.optimize_for_inference(torch.jit.freeze(traced.eval()))
        except Exception as error:  # noqa: BLE001 - report and go on without the path
            print(f"frozen trace unavailable: {error!r}"[:200])
        try:
            paths["inductor"] = torch.compile(wrapper, backend="inductor", dynamic=False)
        except Exception as error:  # noqa: BLE001
            print(f"inductor unavailable: {error!r}"[:200])
    net = CompiledLeakNet(model if plain is None else plain)

    def compiled(*inputs):  # the same outputs as tensors (float64)
        out = net(*(t.numpy() for t in inputs))
        return tuple(torch.from_numpy(out[key]) for key in OUTPUT_KEYS)

    paths["compiled"] = compiled
    print("\n# the model's inference alone, ms per call (max |output - eager| in brackets)")
    print("| windows | " + " | ".join(paths) + " |")
    print("|---:|" + "---:|" * len(paths))
    for n in sizes:
        inputs = _example(model, n, generator)
        cells = {}
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")
            reference = wrapper(*inputs)
            for name, path in list(paths.items()):
                start = time.perf_counter()
                try:
                    out = path(*inputs)  # inductor compiles this size here
                except Exception as error:  # noqa: BLE001
                    print(f"{name} failed at {n} windows: {error!r}"[:200])
                    continue
                if name == "inductor":
                    print(f"inductor compile at {n} windows: {time.perf_counter() - start:.1f} s")
                deviation = max(
                    float((a.double() - b.double()).abs().max()) if a.numel() else 0.0
                    for a, b in zip(out, reference)
                    if a.is_floating_point()
                )
                cells[name] = [float("inf"), deviation]
            for _ in range(rounds):
                for name in cells:
                    calls, start = 0, time.perf_counter()
                    while time.perf_counter() - start < seconds:
                        paths[name](*inputs)
                        calls += 1
                    cells[name][0] = min(cells[name][0], (time.perf_counter() - start) / calls)
        row = " | ".join(f"{cells[p][0] * 1e3:.3f} ({cells[p][1]:.1e})" if p in cells else "failed" for p in paths)
        print(f"| {n} | {row} |", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
