"""The barycenter's soft-DTW kernel (costs computed in the DP, blocks of anti-diagonals
on the rows they touch) against the cost-matrix kernel, itself tested against tslearn."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax.soft_dtw import _engine, _windowed
from hrijax.soft_dtw.soft import batched_soft_dtw


@pytest.mark.parametrize(
    ("n_blocks", "n", "m", "band", "metric"),
    [
        (1, 9, 7, 2, "sqeuclidean"),
        (8, 9, 7, 2, "sqeuclidean"),
        (8, 9, 7, None, "euclidean"),
        (3, 6, 11, 1, "sqeuclidean"),
        (8, 1, 5, None, "sqeuclidean"),
        (8, 5, 1, None, "euclidean"),
        (8, 24, 24, None, "sqeuclidean"),
    ],
)
def test_matches_cost_matrix_kernel(x64, rng, monkeypatch, n_blocks, n, m, band, metric):
    monkeypatch.setattr(_windowed, "_N_BLOCKS", n_blocks)
    B, d = 4, 3
    zs, ys = jnp.asarray(rng.normal(size=(B, n, d))), jnp.asarray(rng.normal(size=(B, m, d)))
    w = jnp.asarray((rng.uniform(size=(B, m)) > 0.3).astype(float))
    full_n, full_m = jnp.full(B, n), jnp.full(B, m)
    b = n + m if band is None else band
    coef = jnp.arange(1.0, B + 1.0)  # distinct cotangents per pair

    def reference(z, g):
        return jnp.sum(coef * batched_soft_dtw(z, ys, g, full_n, full_m, b, metric, y_weight=w))

    def ours(z, g):
        return jnp.sum(coef * _windowed.soft_dtw_to_data(z, ys, g, b, metric, y_weight=w))

    v0, (dz0, dg0) = jax.value_and_grad(reference, argnums=(0, 1))(zs, 0.3)
    v1, (dz1, dg1) = jax.value_and_grad(ours, argnums=(0, 1))(zs, 0.3)
    np.testing.assert_allclose(v1, v0, rtol=1e-12)
    np.testing.assert_allclose(dz1, dz0, atol=1e-11)
    np.testing.assert_allclose(dg1, dg0, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("native", [False, True])
def test_float32_and_blocks_cover_every_diagonal(rng, native):
    """In float32 at a barycenter-like size the value agrees with the float64 one to
    float rounding, and so does the gradient: within 2e-5 of its largest entry (the
    backward takes the forward's softmin shares, so no exponent is a difference of two
    accumulated costs; the cost-matrix kernel in float32 is off by up to 3e-3 here);
    every anti-diagonal lies in exactly one block. The XLA kernel and the C one (where
    it is built; else the XLA one twice)."""
    for n, m in ((250, 250), (40, 90), (90, 40)):
        ks = [k for k0, k1, _, _ in _engine.blocks(n, m, 8) for k in range(k0, k1)]
        assert ks == list(range(n + m - 1))
    z64 = np.cumsum(rng.normal(size=(3, 120, 1)), 1)
    y64 = np.cumsum(rng.normal(size=(3, 120, 1)), 1)
    full = jnp.full(3, 120)
    with jax.enable_x64(True):
        zs, ys = jnp.asarray(z64), jnp.asarray(y64)
        ref, dref = jax.value_and_grad(
            lambda z: batched_soft_dtw(z, ys, 0.5, full, full, 240).sum()
        )(zs)
        ref, dref = np.asarray(ref), np.asarray(dref)
    zs, ys = jnp.asarray(z64, jnp.float32), jnp.asarray(y64, jnp.float32)
    got, dgot = jax.value_and_grad(
        lambda z: _windowed.soft_dtw_to_data(z, ys, jnp.float32(0.5), 240, native=native).sum()
    )(zs)
    assert dgot.dtype == jnp.float32
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    np.testing.assert_allclose(dgot, dref, atol=2e-5 * float(np.abs(dref).max()))


def test_unknown_metric():
    z = jnp.zeros((1, 3, 1))
    with pytest.raises(ValueError, match="metric must be"):
        _windowed.soft_dtw_to_data(z, z, 0.1, 6, "cosine")


@pytest.mark.parametrize(
    ("n_blocks", "n", "m", "band", "metric"),
    [
        (1, 9, 7, 2, "euclidean"),
        (8, 9, 7, 2, "euclidean"),
        (8, 30, 30, None, "euclidean"),
        (3, 6, 11, 1, "sqeuclidean"),
        (8, 1, 5, None, "euclidean"),
        (8, 5, 1, None, "sqeuclidean"),
    ],
)
def test_hard_paths_match_the_cost_matrix_kernel(x64, rng, n_blocks, n, m, band, metric):
    """Hard DTW from in-loop costs and int8 moves, in ``n_blocks`` runs: the values and
    the paths of ``dtw`` (accumulated costs + backtrack), ties included (integer-valued
    series)."""
    from hrijax.soft_dtw.dtw import _dtw_core

    B = 6
    b = n + m if band is None else band
    for zs, ys in (
        (rng.normal(size=(B, n, 2)), rng.normal(size=(B, m, 2))),
        (rng.integers(0, 3, size=(B, n, 1)) * 1.0, rng.integers(0, 3, size=(B, m, 1)) * 1.0),
    ):
        zs, ys = jnp.asarray(zs), jnp.asarray(ys)
        ref = jax.vmap(_dtw_core, (0, 0, None, None, None, None))(
            zs, ys, jnp.asarray(b), jnp.asarray(n), jnp.asarray(m), metric
        )
        values, paths, lengths = _windowed.dtw_paths_to_data(zs, ys, b, metric, n_blocks=n_blocks)
        np.testing.assert_allclose(values, ref.distance, rtol=1e-12)
        values_only = _windowed.dtw_to_data(zs, ys, b, metric, n_blocks)
        np.testing.assert_allclose(values_only, ref.distance, rtol=1e-12)
        np.testing.assert_array_equal(paths, ref.path)
        np.testing.assert_array_equal(lengths, ref.path_length)


def test_dtw_distance_without_lengths_is_the_padded_kernel(x64, rng):
    """``dtw_distance`` takes the in-loop path without ``lengths``; the same value
    as with full ``lengths`` (the cost-matrix kernel), with and without a band."""
    from hrijax.soft_dtw import dtw_distance

    x, y = rng.normal(size=(17, 3)), rng.normal(size=(12, 3))
    for band in (None, 2):
        for metric in ("euclidean", "sqeuclidean"):
            fast = dtw_distance(x, y, band=band, metric=metric)
            padded = dtw_distance(x, y, band=band, metric=metric, lengths=(17, 12))
            np.testing.assert_allclose(fast, padded, rtol=1e-12)


@pytest.mark.parametrize(
    ("bands", "run_counts"),  # each (band, run count) compiles programs of its own
    [
        ((0, 2, 20), (1, 9)),
        pytest.param((1, 7), (1, 4, 9), marks=pytest.mark.slow),
        pytest.param((0, 2, 20), (4,), marks=pytest.mark.slow),
    ],
)
@pytest.mark.parametrize(("n", "m"), [(60, 60), (45, 70), (70, 45), (6, 9)])
def test_banded_rows_give_the_full_sweep_bit_for_bit(rng, n, m, bands, run_counts):
    """A band known when tracing (``band_rows``) sweeps only the rows inside it, with one
    row to spare on either side of each run: the same values, the same paths and the
    same moves as the sweep over every row, at every band and run count; the runs are
    narrower (at 250 x 250, band 10, 4 runs: at most 74 rows instead of 250). The XLA
    loops (the C kernel takes no runs and masks the band)."""
    zs = jnp.asarray(np.cumsum(rng.normal(size=(5, n, 2)), 1), jnp.float32)
    ys = jnp.asarray(np.cumsum(rng.normal(size=(5, m, 2)), 1), jnp.float32)
    for band in bands:
        b = jnp.asarray(band)
        for n_blocks in run_counts:
            full = _windowed.dtw_to_data(zs, ys, b, "euclidean", n_blocks, native=False)
            narrow = _windowed.dtw_to_data(
                zs, ys, b, "euclidean", n_blocks, band_rows=band, native=False
            )
            np.testing.assert_array_equal(narrow, full)
        for a, c in zip(
            _windowed.dtw_paths_to_data(zs, ys, b, native=False),
            _windowed.dtw_paths_to_data(zs, ys, b, band_rows=band, native=False),
            strict=True,
        ):
            np.testing.assert_array_equal(c, a)
        runs = _engine.blocks(n, m, 4, band)
        assert [k for k0, k1, _, _ in runs for k in range(k0, k1)] == list(range(n + m - 1))
    widths = [hi - lo for _, _, lo, hi in _engine.blocks(250, 250, 4, 10)]
    assert max(widths) <= 74
    assert _engine.static_band(10, 250, 250) == 10
    assert _engine.static_band(None, 250, 250) is None
    assert _engine.static_band(499, 250, 250) is None  # as wide as the matrix: no band
