"""The kernel's shortcuts return the same bits as the plain computations they replace."""

from __future__ import annotations

import numba
import numpy as np

from leakgym.physics import contact
from leakgym.physics.borrow import borrowed
from leakgym.physics.exact import divide, power, quotients4
from leakgym.physics.feature_scan import candidate_range, feature_summary


@numba.njit
def _vector_and_scalar(x, divisors):
    out = np.empty((x.shape[0], 2, 4))
    a, b, c, d = divisors[0], divisors[1], divisors[2], divisors[3]
    for i in range(x.shape[0]):
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2], out[i, 0, 3] = quotients4(x[i], a, b, c, d)
        out[i, 1, 0], out[i, 1, 1], out[i, 1, 2], out[i, 1, 3] = x[i] / a, x[i] / b, x[i] / c, x[i] / d
    return out


def test_quotients4_gives_the_bits_of_four_scalar_divisions():
    rng = np.random.default_rng(3)
    # Magnitudes from subnormal to huge, both signs, and the special values.
    x = rng.standard_normal(20_000) * 10.0 ** rng.uniform(-310, 300, 20_000)
    x = np.concatenate([x, [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 1.0]])
    for divisors in (
        [6.0, 20.0, 42.0, 72.0],
        [12.0, 30.0, 56.0, 90.0],
        rng.uniform(-3, 3, 4),
        [7.0, -1e-300, 3e300, 1.5],
    ):
        out = _vector_and_scalar(x, np.asarray(divisors, dtype=np.float64))
        np.testing.assert_array_equal(out[:, 0].view(np.uint64), out[:, 1].view(np.uint64))


def test_power_skips_pow_only_for_exponent_one():
    @numba.njit
    def both(x, e):
        return power(x, e), x**e

    for x in (0.3, 2.5, 1e-9):
        for e in (1.0, 0.25, 1.7):
            got, want = both(x, e)
            assert got == want


@numba.njit
def _pairs(a, b):
    out = np.empty((a.shape[0], 2, 3))
    for i in range(a.shape[0]):
        out[i, 0, 0], out[i, 0, 1] = divide((a[i], b[i]), (b[i], a[i]))
        out[i, 1, 0], out[i, 1, 1] = a[i] / b[i], b[i] / a[i]
        (out[i, 0, 2],) = divide((a[i],), (3.0,))
        out[i, 1, 2] = a[i] / 3.0
    return out


def test_divide_gives_the_bits_of_scalar_divisions_lane_by_lane():
    rng = np.random.default_rng(4)
    a, b = (rng.standard_normal(20_000) * 10.0 ** rng.uniform(-200, 200, 20_000) for _ in range(2))
    out = _pairs(a, b)
    np.testing.assert_array_equal(out[:, 0].view(np.uint64), out[:, 1].view(np.uint64))


def test_candidate_range_from_a_hint_matches_the_bisection():
    """Stepping from any hint finds the bisection's first row, so the range is the same."""
    rng = np.random.default_rng(6)
    for count in (0, 1, 5, 40):
        features = np.zeros((count + 3, contact.FEATURE_COLUMNS))
        features[:count, contact.COL_KIND] = contact.FEATURE_JOINT
        features[:count, contact.COL_POSITION] = np.sort(rng.uniform(0.0, 10.0, count))
        features[:count, contact.COL_REACH] = rng.uniform(0.01, 0.3, count)
        summary = feature_summary(features)
        assert summary[2]  # sorted
        for position in rng.uniform(-1.0, 11.0, 200):
            margin = rng.uniform(0.0, 0.01)
            want = candidate_range(features, position, margin, *summary)
            for hint in (0, count, int(rng.integers(0, count + 1)), want[2]):
                assert candidate_range(features, position, margin, *summary, hint) == want


@numba.njit
def _through_borrowed(a, rows):
    view = borrowed(a)
    out = np.empty(rows.shape[0])
    for k in range(rows.shape[0]):
        row = view[rows[k]]  # a view of the borrowed array: no count to take either
        out[k] = row[1]
        row[0] = -out[k]  # writes reach the original memory
    return out, view.shape[0], view.shape[1], view.strides[0]


def test_borrowed_is_the_same_memory_without_changing_values():
    a = np.arange(12.0).reshape(4, 3)
    want_read = a[[0, 2, 3], 1].copy()
    got, rows, cols, stride = _through_borrowed(a, np.array([0, 2, 3]))
    np.testing.assert_array_equal(got, want_read)
    np.testing.assert_array_equal(a[[0, 2, 3], 0], -want_read)
    assert (rows, cols, stride) == (4, 3, a.strides[0])
    # A strided (non-contiguous) array keeps its strides.
    b = np.arange(24.0).reshape(4, 6)[:, ::2]
    got, rows, cols, stride = _through_borrowed(b, np.array([1]))
    assert got[0] == b[1, 1] and b[1, 0] == -got[0] and stride == b.strides[0]
