"""The compiled kernel's outputs, bit for bit, against digests pinned from the kernel of main
at 9497e01 (N = 3: pinned 2026-12-21 from the same kernel), so that a speed-up meant to be
bit-identical is checked by the suite (the longer ``benchmarks/trajectory_hash.py`` remains
the full check).

Dense joints and leaks keep features in range most of the time, commands of both signs and
some stops, an active mask, N = 300 and N = 7 (the threaded kernel) and N = 3 (the serial one). A
change that is meant to alter the physics re-pins them: ``python tests/test_kernel_pinned.py``
prints the digests of the leakgym on the path.

Which CPUs they cover: the digests are pinned for x86_64 Linux with glibc 2.36 and numba
0.68.1 on three CPUs only, as LLVM names them: ``rocketlake`` and ``znver4`` (AVX-512) and
``znver2`` (AMD Zen 2); the v4 cases on ``znver2`` alone. On any other CPU (or libc, or
numba) :func:`test_kernel_outputs_are_the_reference_bits` skips, saying so. What is checked on
every CPU is :func:`test_kernel_outputs_repeat_bit_for_bit_on_every_cpu`: the same run gives
the same digest twice, serial and threaded kernels alike.
"""

from __future__ import annotations

import platform

import pytest

from leakgym.digests import LARGE_LEAKS, simulator_hash


def outputs_digest(version: str, n: int, steps: int, **scenario) -> str:
    """The first 16 hex digits of :func:`leakgym.digests.simulator_hash` (benchmarks/trajectory_hash.py's
    simulator hash) on a short run."""
    return simulator_hash(version, steps, n=n, seed=3, **scenario)[:16]


# (version, N, flags): the first 16 hex digits of the reference kernel's digest.
PINNED = {
    ("v0", 300, ()): "099abb9a2cb20314",
    ("v1", 300, ()): "e40bbbbee07a0416",
    ("v1", 300, ("large",)): "9006041c4ecfb037",
    ("v0", 7, ()): "764154d8e73fe466",
    ("v1", 7, ()): "95dd99c10337f2eb",
    ("v0", 3, ()): "e5b23197aace886f",
    ("v1", 3, ()): "c5a9f51daf5d630f",
    # v3 (ziggurat normals), pinned 2026-12-21 from its first kernel.
    ("v3", 300, ()): "3ba03b5c5e23469e",
    ("v3", 7, ()): "6f791d2615aa55b9",
    ("v3", 3, ()): "bdbda5c116199255",
}


# Where they were pinned: libm's results (chosen per CPU by glibc), NumPy's SIMD loops (its
# AVX-512 transcendental kernels round some values differently from the AVX2 and scalar
# ones) and LLVM's code for the host CPU may differ in the last bit elsewhere, which is not
# a change of the kernel. So each platform class has its own digests, every one of them
# computed from the same kernel.
_AVX512 = tuple(
    {"cpu": cpu, "machine": "x86_64", "libc": "glibc 2.36", "numba": "0.68.1"} for cpu in ("rocketlake", "znver4")
)  # verified on both (znver4 on 2026-12-21)
# AMD Zen 2 (no AVX-512), pinned 2026-12-22 from main at d842053, the kernel of the digests above.
_ZEN2 = ({"cpu": "znver2", "machine": "x86_64", "libc": "glibc 2.36", "numba": "0.68.1"},)
PINNED_ZEN2 = {
    ("v0", 300, ()): "a9869b3a88c65a73",
    ("v1", 300, ()): "083df85dde9dc591",
    ("v1", 300, ("large",)): "fac5347c1994cca7",
    ("v0", 7, ()): "764154d8e73fe466",
    ("v1", 7, ()): "6d9e521411c1bc3a",
    ("v0", 3, ()): "e5b23197aace886f",
    ("v1", 3, ()): "7f6732d20be3782f",
    ("v3", 300, ()): "77d7861a29c053de",
    ("v3", 7, ()): "ca26c4f49d919144",
    ("v3", 3, ()): "16e7f33a795f0f1e",
    # v4 (the robots-innermost kernel, physics/lanes.py), pinned 2026-12-22 from its first kernel.
    # No AVX-512 machine was at hand that day: those platforms skip these cases until pinned.
    ("v4", 300, ()): "ac5681581f62c470",
    ("v4", 300, ("large",)): "5adc78098f9eb016",
    ("v4", 7, ()): "3ef7d457fa58602d",
    ("v4", 3, ()): "c09ae1c6040cae8c",
}
PINNED_ON = tuple((platform_, PINNED) for platform_ in _AVX512) + tuple((p, PINNED_ZEN2) for p in _ZEN2)
assert set(PINNED) <= set(PINNED_ZEN2)
CASES = list(PINNED_ZEN2)


def this_platform() -> dict[str, str]:
    import llvmlite.binding
    import numba

    return {
        "cpu": llvmlite.binding.get_host_cpu_name(),
        "machine": platform.machine(),
        "libc": " ".join(platform.libc_ver()),
        "numba": numba.__version__,
    }


@pytest.mark.parametrize("case", CASES)
def test_kernel_outputs_are_the_reference_bits(case):
    here = this_platform()
    digests = next((d for p, d in PINNED_ON if p == here), None)
    if digests is None or case not in digests:
        pytest.skip(
            f"{case} pinned on {[p for p, d in PINNED_ON if case in d]}, this is {here}: "
            "`python tests/test_kernel_pinned.py` prints this platform's"
        )
    version, n, flags = case
    extra = LARGE_LEAKS if "large" in flags else {}
    assert outputs_digest(version, n, 40, **extra) == digests[case]


@pytest.mark.parametrize(("version", "n"), [("v1", 3), ("v1", 7), ("v4", 7)])
def test_kernel_outputs_repeat_bit_for_bit_on_every_cpu(version, n):
    first = simulator_hash(version, 20, n=n, seed=5)
    assert simulator_hash(version, 20, n=n, seed=5) == first
    assert simulator_hash(version, 20, n=n, seed=6) != first  # the digest does see the draws


if __name__ == "__main__":  # print the digests of the leakgym on the path (to pin them)
    for version, n, flags in CASES:
        extra = LARGE_LEAKS if "large" in flags else {}
        print(f'    ("{version}", {n}, {flags!r}): "{outputs_digest(version, n, 40, **extra)}",')
