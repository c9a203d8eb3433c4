"""DTW (eq. 2.7) against tslearn, dtaidistance and a numpy reference."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from dtaidistance import dtw_ndim
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from tslearn.metrics import dtw_path_from_metric

from hrijax.soft_dtw import dtw, dtw_distance, pairwise_dtw

from .reference import dtw_numpy, is_valid_path


@pytest.mark.parametrize("n,m,d", [(12, 9, 3), (1, 5, 2), (7, 7, 1), (20, 31, 4)])
def test_value_and_path_match_tslearn(x64, rng, n, m, d):
    x, y = rng.normal(size=(n, d)), rng.normal(size=(m, d))
    res = dtw(x, y)
    ref_path, ref_dist = dtw_path_from_metric(x, y, metric="euclidean")
    assert float(res.distance) == pytest.approx(ref_dist, rel=1e-12)
    assert np.asarray(res.path[: res.path_length]).tolist() == [list(p) for p in ref_path]
    assert np.all(np.asarray(res.path[res.path_length :]) == -1)
    assert float(res.cost[-1, -1]) == pytest.approx(ref_dist, rel=1e-12)


@pytest.mark.parametrize("band", [None, 0, 1, 4])
@pytest.mark.parametrize("n,m", [(15, 15), (15, 11), (9, 14)])
def test_value_matches_dtaidistance_and_numpy(x64, rng, band, n, m):
    x, y = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
    window = None if band is None else band + 1
    ref = dtw_ndim.distance(x, y, window=window, inner_dist="euclidean")
    assert float(dtw_distance(x, y, band=band)) == pytest.approx(ref, rel=1e-12)
    assert float(dtw(x, y, band=band).distance) == pytest.approx(dtw_numpy(x, y, band), rel=1e-12)


def test_banded_path_stays_in_band(rng):
    x, y = rng.normal(size=(30, 1)), rng.normal(size=(30, 1))
    res = dtw(x, y, band=3)
    p = np.asarray(res.path[: res.path_length])
    assert is_valid_path(p, 30, 30)
    assert np.abs(p[:, 0] - p[:, 1]).max() <= 3


def test_lengths_equal_truncated_series(x64, rng):
    x, y = rng.normal(size=(20, 2)), rng.normal(size=(25, 2))
    res = dtw(x, y, lengths=(13, 17))
    ref = dtw(x[:13], y[:17])
    assert float(res.distance) == pytest.approx(float(ref.distance), rel=1e-12)
    np.testing.assert_array_equal(res.path[: res.path_length], ref.path[: ref.path_length])
    # vmapped over padded batches with traced lengths
    xs = jnp.stack([x, x])
    lens = jnp.array([13, 20])
    f = jax.jit(jax.vmap(lambda a, n: dtw_distance(a, y, lengths=(n, 25))))
    out = f(xs, lens)
    assert float(out[0]) == pytest.approx(float(dtw_distance(x[:13], y)), rel=1e-12)
    assert float(out[1]) == pytest.approx(float(dtw_distance(x, y)), rel=1e-12)


@pytest.mark.parametrize("metric", ["euclidean", "sqeuclidean"])
def test_lengths_without_band_are_the_truncated_distance_exactly(rng, metric):
    """float32 (the C kernel where it is built): the full-length kernel on the series
    padded past their traced lengths gives the truncated pair's distance bit for bit,
    ties (integer data) included; one compile per data dimension."""
    f = jax.jit(lambda a, b, n, m: dtw_distance(a, b, lengths=(n, m), metric=metric))
    for trial in range(8):
        d = 1 + trial % 4
        x = 3 * rng.normal(size=(30, d)).astype(np.float32)
        y = 3 * rng.normal(size=(26, d)).astype(np.float32)
        if trial >= 4:
            x, y = np.round(x), np.round(y)
        n, m = int(rng.integers(1, 31)), int(rng.integers(1, 27))
        got = float(f(x, y, n, m))
        assert got == float(dtw_distance(x[:n], y[:m], metric=metric)), (trial, n, m)
    assert f._cache_size() == 4


def test_pairwise_matches_dtaidistance(x64, rng):
    xs = rng.normal(size=(6, 18, 3))
    P = np.asarray(pairwise_dtw(xs))
    ref = dtw_ndim.distance_matrix(xs, inner_dist="euclidean")
    iu = np.triu_indices(6, 1)
    np.testing.assert_allclose(P[iu], ref[iu], rtol=1e-12)
    np.testing.assert_allclose(P, P.T)
    assert np.all(np.diag(P) == 0)


def test_pairwise_with_lengths_and_band_matches_single_pairs(x64, rng):
    """The blocked all-pairs kernel (runs of anti-diagonals on the rows they touch)
    gives every pair's value, wherever its last cell falls."""
    xs = rng.normal(size=(5, 23, 2))
    lengths = np.array([23, 9, 17, 1, 20])
    for band in (None, 3):
        P = np.asarray(pairwise_dtw(xs, lengths=lengths, band=band))
        for i, j in zip(*np.triu_indices(5, 1), strict=True):
            ref = dtw_distance(xs[i], xs[j], lengths=(lengths[i], lengths[j]), band=band)
            assert P[i, j] == pytest.approx(float(ref), rel=1e-12)
        # without lengths: the in-loop cost kernel, two pairs per step (10 pairs)
        full = np.asarray(pairwise_dtw(xs, band=band))
        for i, j in zip(*np.triu_indices(5, 1), strict=True):
            ref = dtw_distance(xs[i], xs[j], lengths=(23, 23), band=band)
            assert full[i, j] == pytest.approx(float(ref), rel=1e-12)


def test_pairwise_does_not_recompile(rng):
    dtw_module = sys.modules["hrijax.soft_dtw.dtw"]

    xs = rng.normal(size=(4, 10, 2)).astype(np.float32)
    pairwise_dtw(xs)
    before = dtw_module._pairwise_core._cache_size()
    for _ in range(3):
        pairwise_dtw(rng.normal(size=(4, 10, 2)).astype(np.float32))
    assert dtw_module._pairwise_core._cache_size() == before


series = arrays(
    np.float64,
    st.tuples(st.integers(1, 12), st.integers(1, 3)),
    elements=st.floats(-10, 10, allow_nan=False, width=64),
)


@settings(max_examples=40, deadline=None)
@given(series)
def test_property_self_distance_is_zero(x):
    with jax.enable_x64(True):
        assert float(dtw_distance(x, x)) == 0.0


@settings(max_examples=20, deadline=None)  # each new pair of lengths compiles its programs
@given(series, st.data())
def test_property_symmetric_and_repeat_invariant(x, data):
    y = data.draw(
        arrays(
            np.float64,
            (data.draw(st.integers(1, 12)), x.shape[1]),
            elements=st.floats(-10, 10, allow_nan=False, width=64),
        )
    )
    with jax.enable_x64(True):
        d = float(dtw_distance(x, y))
        assert d == pytest.approx(float(dtw_distance(y, x)), rel=1e-9, abs=1e-9)
        # repeating a sample of x: symmetric1 matches the copy to the same samples at no
        # cost only if d(x_i, y_j) = 0 on that cell; compare against x with itself.
        k = data.draw(st.integers(0, x.shape[0] - 1))
        xr = np.insert(x, k, x[k], axis=0)
        assert float(dtw_distance(xr, x)) == 0.0
        res = dtw(x, y)
        assert is_valid_path(np.asarray(res.path[: res.path_length]), len(x), len(y))


def test_jit_vmap_dtw(rng):
    xs = rng.normal(size=(5, 10, 2)).astype(np.float32)
    ys = rng.normal(size=(5, 8, 2)).astype(np.float32)
    res = jax.jit(jax.vmap(dtw))(xs, ys)
    assert res.distance.shape == (5,) and res.path.shape == (5, 17, 2)
    np.testing.assert_allclose(res.distance[2], dtw(xs[2], ys[2]).distance, rtol=1e-6)


def test_bad_inputs():
    ok = np.zeros((5, 2))
    with pytest.raises(ValueError, match="x must be a time series"):
        dtw(np.zeros((2, 3, 4)), ok)
    with pytest.raises(ValueError, match="y contains NaN"):
        dtw(ok, np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="same number of dimensions"):
        dtw(ok, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="band"):
        dtw(ok, ok, band=-1)
    with pytest.raises(ValueError, match="lengths"):
        dtw(ok, ok, lengths=(6, 5))
    with pytest.raises(ValueError, match="metric"):
        dtw(ok, ok, metric="manhattan")
    with pytest.raises(ValueError, match="xs must be a batch"):
        pairwise_dtw(np.zeros(5))
    with pytest.raises(ValueError, match="xs contains NaN"):
        pairwise_dtw(np.full((3, 4, 1), np.nan))
