"""Soft-DTW against tslearn's SoftDTW on the same cost; gradients; gamma -> 0."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from tslearn.metrics import SoftDTW
from tslearn.metrics import soft_dtw as ts_soft_dtw
from tslearn.metrics.softdtw_variants import SquaredEuclidean

from hrijax.soft_dtw import dtw_distance, soft_dtw, soft_dtw_divergence, soft_dtw_from_cost


@pytest.mark.parametrize("gamma", [2.0, 0.5, 0.05])
@pytest.mark.parametrize("n,m", [(10, 7), (1, 4), (8, 8)])
def test_value_matches_tslearn(x64, rng, gamma, n, m):
    x, y = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    assert float(soft_dtw(x, y, gamma)) == pytest.approx(ts_soft_dtw(x, y, gamma=gamma), rel=1e-10)


def test_euclidean_cost_matches_tslearn_softdtw_class(x64, rng):
    x, y = rng.normal(size=(9, 2)), rng.normal(size=(11, 2))
    D = np.linalg.norm(x[:, None] - y[None], axis=-1)
    ref = SoftDTW(D, gamma=0.3).compute()
    assert float(soft_dtw(x, y, 0.3, metric="euclidean")) == pytest.approx(ref, rel=1e-10)
    assert float(soft_dtw_from_cost(D, 0.3)) == pytest.approx(ref, rel=1e-10)


def test_gradient_matches_tslearn(x64, rng):
    x, y = rng.normal(size=(12, 3)), rng.normal(size=(9, 3))
    D = SquaredEuclidean(x, y)
    sd = SoftDTW(D, gamma=0.5)
    sd.compute()
    ref = D.jacobian_product(sd.grad())
    ours = jax.grad(soft_dtw)(x, y, 0.5)
    np.testing.assert_allclose(np.asarray(ours), ref, atol=1e-10)
    # gradient w.r.t. the cost matrix is tslearn's expected alignment E
    E = jax.grad(soft_dtw_from_cost)(np.asarray(D.compute()), 0.5)
    np.testing.assert_allclose(np.asarray(E), sd.grad(), atol=1e-10)


@pytest.mark.parametrize("metric", ["sqeuclidean", "euclidean"])
def test_gradients_finite_differences(x64, rng, metric):
    x, y = rng.normal(size=(7, 2)), rng.normal(size=(6, 2))
    check_grads(
        lambda a, b: soft_dtw(a, b, 0.4, metric=metric),
        (x, y),
        order=1,
        modes=["rev"],
        atol=1e-6,
        rtol=1e-6,
    )
    check_grads(
        lambda a: soft_dtw(a, y, 0.4, band=1, metric=metric),
        (x,),
        order=1,
        modes=["rev"],
        atol=1e-6,
        rtol=1e-6,
    )


def test_gradient_finite_where_samples_coincide(rng):
    x = rng.normal(size=(10, 2)).astype(np.float32)
    for metric in ("sqeuclidean", "euclidean"):
        g = jax.grad(lambda a, m=metric: soft_dtw_divergence(a, x, 0.1, metric=m))(x)
        assert np.isfinite(np.asarray(g)).all()
    g = jax.grad(lambda a: soft_dtw(a, x, 1e-3, metric="euclidean"))(x)
    assert np.isfinite(np.asarray(g)).all()


def test_tends_to_dtw_as_gamma_goes_to_zero(x64, rng):
    x, y = rng.normal(size=(15, 2)), rng.normal(size=(12, 2))
    hard = float(dtw_distance(x, y))
    gaps = [hard - float(soft_dtw(x, y, g, metric="euclidean")) for g in (1.0, 0.1, 0.01, 1e-4)]
    assert all(g >= -1e-12 for g in gaps)  # soft-min <= min
    assert gaps == sorted(gaps, reverse=True)
    assert gaps[-1] < 1e-3


def test_divergence_properties(x64, rng):
    x, y = rng.normal(size=(10, 2)), rng.normal(size=(13, 2))
    assert float(soft_dtw_divergence(x, x, 0.5)) == pytest.approx(0.0, abs=1e-10)
    assert float(soft_dtw_divergence(x, y, 0.5)) > 0
    assert float(soft_dtw_divergence(x, y, 0.5)) == pytest.approx(
        float(soft_dtw_divergence(y, x, 0.5)), rel=1e-10
    )


def test_jit_vmap_grad(rng):
    xs = rng.normal(size=(4, 9, 2)).astype(np.float32)
    ys = rng.normal(size=(4, 7, 2)).astype(np.float32)
    f = jax.jit(jax.vmap(jax.value_and_grad(lambda a, b: soft_dtw(a, b, 0.2))))
    v, g = f(xs, ys)
    assert v.shape == (4,) and g.shape == xs.shape
    np.testing.assert_allclose(v[1], soft_dtw(xs[1], ys[1], 0.2), rtol=1e-5)


def test_bad_inputs():
    ok = np.zeros((4, 2))
    for gamma in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="gamma must be > 0"):
            soft_dtw(ok, ok, gamma)
    with pytest.raises(ValueError, match="x contains NaN"):
        soft_dtw(np.full((4, 2), np.nan), ok, 0.1)
    with pytest.raises(ValueError, match="D must be a cost matrix"):
        soft_dtw_from_cost(np.zeros(3), 0.1)


def test_batched_matches_single_pairs(x64, rng):
    from hrijax.soft_dtw.soft import batched_soft_dtw

    xs, ys = rng.normal(size=(5, 9, 2)), rng.normal(size=(5, 7, 2))
    n_eff, m_eff = np.array([9, 5, 9, 1, 8]), np.array([7, 7, 3, 2, 6])
    for metric in ("sqeuclidean", "euclidean"):
        f = lambda a, b, m=metric: batched_soft_dtw(a, b, 0.3, n_eff, m_eff, 2, m).sum()  # noqa: E731
        gx, gy = jax.grad(f, argnums=(0, 1))(xs, ys)
        vals = batched_soft_dtw(xs, ys, 0.3, n_eff, m_eff, 2, metric)
        for b in range(5):
            one = lambda a, c, b=b, m=metric: soft_dtw(  # noqa: E731
                a, c, 0.3, band=2, lengths=(n_eff[b], m_eff[b]), metric=m
            )
            assert float(vals[b]) == pytest.approx(float(one(xs[b], ys[b])), rel=1e-10)
            ex, ey = jax.grad(one, argnums=(0, 1))(xs[b], ys[b])
            np.testing.assert_allclose(gx[b], ex, atol=1e-10)
            np.testing.assert_allclose(gy[b], ey, atol=1e-10)


def test_gamma_gradient_matches_finite_differences(x64, rng):
    """d soft-DTW / d gamma = (value - <E, D>) / gamma, checked by central differences
    for one pair (with a band and lengths) and for the batched path."""
    from hrijax.soft_dtw.soft import batched_soft_dtw

    x, y = rng.normal(size=(9, 2)), rng.normal(size=(7, 2))
    for kw in ({}, {"band": 3}, {"lengths": (7, 5)}):
        f = lambda g, kw=kw: soft_dtw(x, y, g, **kw)  # noqa: E731
        for gamma in (0.05, 0.5, 2.0):
            h = 1e-6 * gamma
            fd = (f(gamma + h) - f(gamma - h)) / (2 * h)
            np.testing.assert_allclose(jax.grad(f)(gamma), fd, rtol=1e-6, atol=1e-9)
    xs, ys = jnp.asarray(rng.normal(size=(3, 8, 2))), jnp.asarray(rng.normal(size=(3, 6, 2)))
    n, m = jnp.full(3, 8), jnp.full(3, 6)
    total = lambda g: jnp.sum(batched_soft_dtw(xs, ys, g, n, m, 8) * jnp.arange(1.0, 4.0))  # noqa: E731
    fd = (total(0.3 + 1e-7) - total(0.3 - 1e-7)) / 2e-7
    np.testing.assert_allclose(jax.grad(total)(0.3), fd, rtol=1e-6)
