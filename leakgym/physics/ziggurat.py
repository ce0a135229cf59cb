"""Counter-based standard normals by the ziggurat method: the fast generator of v3's noise.

:func:`leakgym.physics.noise.counter_normals` turns one hash of ``(key, counter, stream)``
into two normals by Box-Muller, which costs a logarithm, a square root and a sine-cosine
pair: in v0-v2 that is about half of a full-model substep. The ziggurat method (Marsaglia
and Tsang, "The ziggurat method for generating random variables", J. Stat. Softw. 5(8),
2000; the 256-layer, 52-bit variant that ``numpy.random.Generator.standard_normal`` uses)
needs one 64-bit word, a table look-up, a product and a comparison for 98.8 % of the draws,
and an exponential or two logarithms for the rest.

The words are the SplitMix64 sequence seeded by the same hash as Box-Muller's, so a draw
still depends only on ``(key, counter, stream)``: a sub-env of a vector env and a single env
seeded alike see the same bits. The first normal of a pair reads words 0, 2, 4, ... of the
sequence and the second words 1, 3, 5, ..., so a rejection in one never shifts the other.

The tables are computed at import from the layer count alone (:func:`ziggurat_tables`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from .noise import _GOLDEN, _INV_2_53, _S11, counter_base, splitmix64

LAYERS = 256
_MANTISSA = float(2**52)


def _density(x: float) -> float:
    return math.exp(-0.5 * x * x)


def _layer_area(r: float) -> float:
    """Area of each layer for a base strip starting at ``r``: the strip ``[0, r] x [0, f(r)]``
    plus the tail beyond ``r``."""
    return r * _density(r) + math.sqrt(0.5 * math.pi) * math.erfc(r / math.sqrt(2.0))


def _top_excess(r: float, layers: int = LAYERS) -> float:
    """Build the layers down from ``r``; the top one's area minus the others' (zero at the
    right ``r``, negative where ``r`` is too small)."""
    v, x = _layer_area(r), r
    for _ in range(layers - 2):
        y = v / x + _density(x)
        if y >= 1.0:
            return -1.0  # ran out of height before the last layer: r too small
        x = math.sqrt(-2.0 * math.log(y))
    return x * (1.0 - _density(x)) - v


def ziggurat_tables(layers: int = LAYERS):
    """Right edge ``r`` of the base strip and the tables ``(k, w, f)`` of the 52-bit ziggurat.

    ``r`` is the root of :func:`_top_excess` (bisection to the last bit), the layer area is
    ``v = r f(r) + int_r^inf f``, and the edges follow ``x_i = f^{-1}(v / x_{i+1} + f(x_{i+1}))``
    with ``f(x) = exp(-x^2 / 2)``. A 52-bit integer ``u`` drawn in layer ``i`` gives
    ``x = u w_i``, accepted at once when ``u < k_i`` (``x`` inside the layer below's edge).
    """
    lo, hi = 2.0, 5.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if _top_excess(mid, layers) < 0.0 else (lo, mid)
    r = hi
    v = _layer_area(r)
    k, w, f = np.zeros(layers), np.zeros(layers), np.zeros(layers)
    q = v / _density(r)
    k[0], w[0], f[0] = math.floor(r / q * _MANTISSA), q / _MANTISSA, 1.0
    w[layers - 1], f[layers - 1] = r / _MANTISSA, _density(r)
    x_above = r
    for i in range(layers - 2, 0, -1):
        x = math.sqrt(-2.0 * math.log(v / x_above + _density(x_above)))
        k[i + 1] = math.floor(x / x_above * _MANTISSA)
        f[i], w[i] = _density(x), x / _MANTISSA
        x_above = x
    k[1] = 0.0  # the top layer is all wedge
    return r, k, w, f


ZIGGURAT_R, _K, _W, _F = ziggurat_tables()
_INV_R = 1.0 / ZIGGURAT_R
_LOW8, _MASK52 = np.uint64(0xFF), np.uint64(0x000FFFFFFFFFFFFF)
_S1, _S8 = np.uint64(1), np.uint64(8)
_TWO_GOLDEN = np.uint64((2 * int(_GOLDEN)) % 2**64)


@register_jitable
def _next(state):
    """SplitMix64 step: ``(output, new state)`` (uint64), the sequence ``splitmix64(base + m golden)``."""
    return splitmix64(state), state + _TWO_GOLDEN


@register_jitable
def _uniform(word):
    """A 53-bit uniform in [0, 1) from a word."""
    return np.float64(word >> _S11) * _INV_2_53


@register_jitable
def _layer_draw(word):
    """``(x, accepted at once, layer, u)`` of one word: layer, sign and 52-bit position."""
    layer = np.intp(word & _LOW8)
    rest = word >> _S8
    u = rest >> _S1 & _MASK52
    # The sign as a product, not a branch: it is a coin flip, which a branch would mispredict.
    x = np.float64(u) * _W[layer] * (1.0 - 2.0 * np.float64(rest & _S1))
    return x, np.float64(u) < _K[layer], layer, u


@numba.njit(cache=True)
def _rejected(state, x, layer, u):
    """The rare part (1.2 % of draws): the wedge or tail test of a first word that missed,
    then whole draws from the following words until one is accepted."""
    while True:
        if layer == 0:  # the tail beyond r (Marsaglia's method)
            while True:
                a, state = _next(state)
                b, state = _next(state)
                xx = -_INV_R * math.log1p(-_uniform(a))
                yy = -math.log1p(-_uniform(b))
                if yy + yy > xx * xx:
                    return -(ZIGGURAT_R + xx) if (u >> _S8) & _S1 else ZIGGURAT_R + xx
        a, state = _next(state)
        if (_F[layer - 1] - _F[layer]) * _uniform(a) + _F[layer] < math.exp(-0.5 * x * x):
            return x
        word, state = _next(state)
        x, accepted, layer, u = _layer_draw(word)
        if accepted:
            return x


@register_jitable
def ziggurat_normal(state):
    """One standard normal from the word sequence ``state, state + 2 golden, ...``."""
    word = splitmix64(state)
    x, accepted, layer, u = _layer_draw(word)
    if accepted:
        return x
    return _rejected(state + _TWO_GOLDEN, x, layer, u)


@register_jitable
def counter_normals_ziggurat(key, counter, stream):
    """Two independent standard normals for ``(key, counter, stream)`` (uint64), by the
    ziggurat method; the same hash as :func:`~leakgym.physics.noise.counter_normals`."""
    base = counter_base(key, counter, stream)
    return ziggurat_normal(base), ziggurat_normal(base + _GOLDEN)
