"""Does numba use Intel SVML for leakgym's kernel, and what would it change?

    NUMBA_CACHE_DIR=$(mktemp -d) python svml_probe.py [--force] [--dump out.npz]

Prints numba's SVML state, then compiles the kernel afresh (use an empty ``NUMBA_CACHE_DIR``:
numba's cache key holds the CPU, not the vector library, so a cache written by another
environment would be loaded as it is) and counts, in the machine code of the serial kernel,
the calls into SVML and the packed (vector) double-precision arithmetic. ``--force`` loads
``libsvml.so`` from the environment's ``lib/`` and sets LLVM's ``-vector-library=SVML``
itself, what numba does when its llvmlite is built with the SVML patch (pip's wheels are
not). ``--dump`` writes every force sample of the simulator hashes' runs, to compare two
environments number by number.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from pathlib import Path

import llvmlite.binding as llvm
import numba
import numpy as np

parser = argparse.ArgumentParser()
parser.add_argument("--force", action="store_true")
parser.add_argument("--dump")
parser.add_argument("--steps", type=int, default=300)
args = parser.parse_args()

print(
    f"numba {numba.__version__}, llvmlite {llvm.llvm_version_info}, USING_SVML={numba.config.USING_SVML}, "
    f"llvmlite SVML patch={llvm.config.has_svml if hasattr(llvm, 'config') else '?'}"
)
if args.force:
    lib = Path(sys.prefix) / "lib" / "libsvml.so"
    llvm.load_library_permanently(str(lib.with_name("libintlc.so.5")))  # libsvml's dependency
    llvm.load_library_permanently(str(lib))
    llvm.set_option("SVML", "-vector-library=SVML")
    print(f"forced: loaded {lib}, -vector-library=SVML")

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
from trajectory_hash import LARGE_LEAKS, simulator_hash  # noqa: E402

from leakgym.envs.config import build_config  # noqa: E402
from leakgym.physics import kernel  # noqa: E402
from leakgym.simulator import BatchSimulator  # noqa: E402

for version in ("v0", "v1"):
    print(f"{version} simulator {simulator_hash(version, args.steps)}")
print(f"v1 simulator, large leaks {simulator_hash('v1', args.steps, **LARGE_LEAKS)}")

for fn in (kernel.advance_batch_parallel, kernel._advance_one, kernel._call_normals):
    asm = "\n".join(fn.inspect_asm().values())
    ir = "\n".join(fn.inspect_llvm().values())
    vector_math = sorted(set(re.findall(r"@llvm\.\w+\.v\d+f64|@__svml_\w+", ir)))
    svml = sorted(set(re.findall(r"__svml_\w+", asm)))
    packed = len(re.findall(r"\bv\w+pd\s+.*%[yz]mm", asm))
    calls = sorted(set(re.findall(r"\b(sin|cos|log|exp|pow|tanh|sincos)(?:@PLT)?\b", asm)))
    print(
        f"{fn.__name__}: vector math calls in the IR {vector_math or 'none'}, SVML symbols {svml or 'none'}, "
        f"packed ymm/zmm double ops {packed}, libm symbols referenced {calls}"
    )


# Control: a loop LLVM does vectorise, so that "none" above means the kernel's loops, not the setup.
@numba.njit(fastmath=False)
def _control(x, out):
    for i in range(x.shape[0]):
        out[i] = math.sin(x[i]) + math.log(x[i])


x = np.linspace(0.1, 3.0, 4096)
ref = np.sin(x) + np.log(x)
out = np.empty_like(x)
_control(x, out)
asm = "\n".join(_control.inspect_asm().values())
control_ir = sorted(set(re.findall(r"@llvm\.\w+\.v\d+f64|@__svml_\w+", "\n".join(_control.inspect_llvm().values()))))
err = np.abs(out - ref) / np.abs(ref)
control_svml = sorted(set(re.findall(r"__svml_\w+", asm))) or "none"
print(
    f"control loop: vector math calls in the IR {control_ir}, SVML symbols in the machine code {control_svml}, "
    f"bit-equal to numpy (glibc) {np.mean(out == ref):.3f} of values, max rel diff {err.max():.2e}"
)

if args.dump:
    # Every force sample of the v0/v1 simulator-hash runs (same loads, commands and masks).
    out = {}
    for version, extra in (("v0", {}), ("v1", {}), ("v1_large", LARGE_LEAKS)):
        params = build_config(
            version=version[:2],
            scenario={"section_length": 4.0, "joint_spacing": 0.25, "leak_count_range": [2, 4], **extra},
        ).simulator
        n = 300
        sim = BatchSimulator(params, n)
        rng = np.random.default_rng(1)
        for i in range(n):
            sim.load(i, params.sample_scenario(rng), position=rng.uniform(0.0, 3.0), speed=rng.uniform(-0.5, 1.0))
        forces = []
        for _ in range(args.steps):
            commands = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(-1.0, 1.0, n))
            forces.append(sim.step(commands, active=rng.random(n) < 0.95).forces.copy())
        out[version] = np.stack(forces)
        out[version + "_drum"] = sim.drum_state.copy()
    np.savez(args.dump, **out)
    print(f"wrote {args.dump}")
