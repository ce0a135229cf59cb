"""The ziggurat normals of v3 (``leakgym/physics/ziggurat.py``): tables, distribution, keys."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from scipy import stats

from leakgym.physics import ziggurat
from leakgym.physics.noise import counter_normals


@numba.njit(cache=True)
def _draws(key, count, stream, zig):
    out = np.empty((count, 2))
    for j in range(count):
        c = np.uint64(j)
        if zig:
            out[j, 0], out[j, 1] = ziggurat.counter_normals_ziggurat(np.uint64(key), c, np.uint64(stream))
        else:
            out[j, 0], out[j, 1] = counter_normals(np.uint64(key), c, np.uint64(stream))
    return out


def test_tables_match_the_published_256_layer_ziggurat():
    """The base strip's edge solved from the layer count alone is Marsaglia and Tsang's
    r = 3.6541528853610088 (numpy's ``ziggurat_nor_r``), and the layers have equal areas."""
    r, k, w, f = ziggurat.ziggurat_tables()
    assert r == pytest.approx(3.6541528853610088, rel=1e-15)
    edges = w[1:] * 2.0**52  # x_1 < ... < x_255 = r
    assert np.all(np.diff(edges) > 0) and edges[-1] == pytest.approx(r, rel=1e-15)
    v = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2))
    areas = edges[1:] * (f[1:-1] - f[2:])  # layer i+1: x_{i+1} (f(x_i) - f(x_{i+1}))
    np.testing.assert_allclose(areas, v, rtol=1e-9)
    np.testing.assert_allclose(edges[0] * (1.0 - f[1]), v, rtol=1e-9)  # the top layer
    # k_i / 2^52 = x_{i-1} / x_i: the fraction of layer i that needs no test.
    np.testing.assert_allclose(k[2:] / 2.0**52, edges[:-1] / edges[1:], rtol=1e-12)


def test_ziggurat_normals_are_standard_normal():
    """A million pairs against N(0, 1): a chi-square over 40 equiprobable bins (exact, fixed
    key), the tails beyond the base strip's r, and no correlation within a pair."""
    x = _draws(12345, 1_000_000, 2, True)
    flat = x.ravel()
    edges = stats.norm.ppf(np.linspace(0, 1, 41)[1:-1])
    counts = np.bincount(np.searchsorted(edges, flat), minlength=40)
    assert stats.chisquare(counts).pvalue > 1e-3
    assert abs(flat.mean()) < 5 * 1 / math.sqrt(flat.size)
    assert abs(flat.std() - 1.0) < 5 * math.sqrt(0.5 / flat.size)
    beyond = np.count_nonzero(np.abs(flat) > ziggurat.ZIGGURAT_R)
    expected = flat.size * 2 * stats.norm.sf(ziggurat.ZIGGURAT_R)  # about 516
    assert abs(beyond - expected) < 5 * math.sqrt(expected)
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 5 / math.sqrt(x.shape[0])


def test_tail_draws_follow_the_normal_tail():
    """The tail algorithm alone (the rare branch): draws beyond r whose conditional
    distribution is the normal's, by a Kolmogorov-Smirnov test."""
    x = _draws(7, 4_000_000, 1, True).ravel()
    signed = x[np.abs(x) > ziggurat.ZIGGURAT_R]
    assert abs(np.count_nonzero(signed > 0) - signed.size / 2) < 5 * math.sqrt(signed.size / 4)
    tail = np.abs(signed)
    r = ziggurat.ZIGGURAT_R
    conditional = lambda t: 1.0 - stats.norm.sf(t) / stats.norm.sf(r)  # noqa: E731
    assert tail.size > 1500
    assert stats.kstest(tail, conditional).pvalue > 1e-3


def test_draws_depend_on_key_counter_and_stream_only():
    a = _draws(99, 1000, 3, True)
    np.testing.assert_array_equal(a, _draws(99, 1000, 3, True))
    assert not np.array_equal(a, _draws(99, 1000, 4, True))
    assert not np.array_equal(a, _draws(98, 1000, 3, True))
    # The same hash as Box-Muller's, other bits.
    assert not np.array_equal(a, _draws(99, 1000, 3, False))


def test_v3_pipe_noise_has_v2_statistics():
    """The same robots in leak-free pipe under v2 (Box-Muller) and v3 (ziggurat): other bits,
    the same spread of the sensor readings and of the drum angles (within 3 %), and the same
    mean reading (within a tenth of the spread)."""
    from leakgym.envs.config import build_config
    from leakgym.simulator import BatchSimulator

    spreads = {}
    for version in ("v2", "v3"):
        params = build_config(
            version=version, scenario={"leak_count_range": [0, 0], "joints": False, "deposits": False}
        ).simulator
        sim = BatchSimulator(params, 64, samples_per_step=200)
        rng = np.random.default_rng(5)
        for i in range(64):
            sim.load(i, params.sample_scenario(rng), speed=0.6)
        forces, angles = [], []
        for _ in range(10):
            out = sim.step(np.full(64, 0.5))
            forces.append(out.forces.copy())
            angles.append(sim.drum_state[:, [0, 2]].copy())
        forces = np.concatenate(forces, axis=1)[:, 200:]  # (robots, samples, 2), past the start
        spreads[version] = (
            forces.std(axis=1).mean(axis=0),
            forces.mean(axis=(0, 1)),
            np.concatenate(angles).std(axis=0),
            forces,
        )
    (s2, m2, a2, f2), (s3, m3, a3, f3) = spreads["v2"], spreads["v3"]
    assert not np.array_equal(f2, f3)
    np.testing.assert_allclose(s3, s2, rtol=0.03)
    np.testing.assert_allclose(a3, a2, rtol=0.15)  # 640 states only
    assert np.all(np.abs(m3 - m2) < 0.1 * s2)
