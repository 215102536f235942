"""The host logsumexp (rabrl_jax.engine.logsum) against scipy.special.logsumexp: the same
numbers, bit for bit, on random arrays with ties, -inf, inf and nan, every axis, both dtypes."""

import numpy as np
import pytest
from scipy.special import logsumexp as scipy_logsumexp

from rabrl_jax.engine.logsum import logsumexp


def _arrays(dtype):
    rng = np.random.default_rng(0)
    out = [np.array(2.5, dtype), np.array([], dtype), np.zeros((3, 0), dtype)]
    for shape in [(1,), (7,), (4, 5), (3, 4, 6), (2, 1, 9)]:
        a = (rng.normal(size=shape) * 30).astype(dtype)
        out.append(a)
        b = a.copy().ravel()
        b[::3] = -np.inf  # -inf entries, rows that are all -inf
        out.append(b.reshape(shape))
        c = np.round(a / 10).astype(dtype)  # ties at the maximum
        out.append(c)
        d = a.copy().ravel()
        d[1 % d.size] = np.inf
        d[-1] = np.nan
        out.append(d.reshape(shape))
    out.append(np.full((3, 4), -np.inf, dtype))
    out.append(np.array([1e30, 1e30, -1e30], dtype))
    return out


def _axes(a):
    """Every axis, all of them and a pair (scipy takes only one axis of an empty array)."""
    several = [None] + ([(0, 1)] if a.ndim > 1 else [])
    return list(range(-a.ndim, a.ndim)) + (several if a.size or a.ndim == 1 else [])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("keepdims", [False, True])
def test_same_numbers_as_scipy(dtype, keepdims):
    for a in _arrays(dtype):
        for axis in _axes(np.atleast_1d(a)):
            want = scipy_logsumexp(a, axis=axis, keepdims=keepdims)
            got = logsumexp(a, axis=axis, keepdims=keepdims)
            assert np.asarray(got).dtype == np.asarray(want).dtype
            assert np.shape(got) == np.shape(want), (a.shape, axis)
            np.testing.assert_array_equal(got, want, strict=True)


def test_integers_and_lists():
    for a in ([1, 2, 3], [[0, 5], [2, 2]], 4):
        np.testing.assert_array_equal(logsumexp(a), scipy_logsumexp(a), strict=True)
        np.testing.assert_array_equal(logsumexp(a, axis=-1), scipy_logsumexp(a, axis=-1))


def test_by_hand():
    assert logsumexp([0.0, 0.0]) == np.log(2.0)
    assert logsumexp([-np.inf, -np.inf]) == -np.inf
    assert logsumexp([np.inf, 1.0]) == np.inf
    assert np.isnan(logsumexp([np.nan, 1.0]))
