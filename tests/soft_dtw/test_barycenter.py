"""DBA against tslearn's implementation; the soft-DTW barycenter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tslearn.barycenters import dtw_barycenter_averaging, softdtw_barycenter

from hrijax import _native
from hrijax.soft_dtw import dba, soft_dtw, soft_dtw_barycenter

from .test_pipeline import warped_demos


def test_dba_matches_tslearn_from_same_init(x64, rng):
    _, demos = warped_demos(rng, n=4, T=25)
    init = demos[0]
    ours = dba(demos, init=init, n_iter=5)
    ref = dtw_barycenter_averaging(demos, init_barycenter=init, max_iter=5, tol=0.0)
    np.testing.assert_allclose(np.asarray(ours.barycenter), ref, atol=1e-10)


def test_dba_objective_never_increases(x64, rng):
    _, demos = warped_demos(rng, n=5, T=40)
    losses = np.asarray(dba(demos, n_iter=8).losses)
    assert np.all(np.diff(losses) <= 1e-12)


def test_dba_weights_pull_towards_heavy_series(x64, rng):
    xs = rng.normal(size=(3, 15, 1))
    heavy = dba(xs, weights=[100.0, 1.0, 1.0], init=xs[0], n_iter=5).barycenter
    even = dba(xs, init=xs[0], n_iter=5).barycenter
    assert float(np.abs(heavy - xs[0]).mean()) < float(np.abs(even - xs[0]).mean())


def test_soft_dtw_barycenter_objective_vs_tslearn(x64, rng):
    _, demos = warped_demos(rng, n=4, T=30)
    gamma = 0.1
    ours = soft_dtw_barycenter(demos, gamma, init=demos[0], n_iter=30)
    ref = softdtw_barycenter(demos, gamma=gamma, init=demos[0], max_iter=30)

    def objective(z):
        return np.mean([float(soft_dtw(z, x, gamma)) for x in demos])

    losses = np.asarray(ours.losses)
    assert losses[-1] < losses[0]
    # reaches tslearn's (scipy L-BFGS-B) objective within 1 %
    assert objective(ours.barycenter) <= objective(ref) + 0.01 * abs(objective(ref))


@pytest.mark.parametrize("d", [1, 2])
def test_soft_dtw_barycenter_float32_vs_tslearn(rng, d):
    """float32 runs the C kernel where it is built (``hrijax._native``; the XLA
    loops elsewhere): it reaches tslearn's float64 objective within 1 %, as float64
    does above, and the XLA loops' own float32 barycenter within 1e-3 of the data's
    scale (L-BFGS from the same start; rounding moves the iterates a little)."""
    _, demos = warped_demos(rng, n=4, T=30, d=d)
    gamma = 0.1
    ref = softdtw_barycenter(demos, gamma=gamma, init=demos[0], max_iter=30)
    x32 = jnp.asarray(demos, jnp.float32)
    ours = soft_dtw_barycenter(x32, gamma, init=x32[0], n_iter=30)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_native, "available", lambda *a, **k: False)
        jax.clear_caches()
        xla = soft_dtw_barycenter(x32, gamma, init=x32[0], n_iter=30)
    jax.clear_caches()

    def objective(z):
        return np.mean([float(soft_dtw(z, x, gamma)) for x in demos])

    assert ours.barycenter.dtype == jnp.float32
    assert objective(ours.barycenter) <= objective(ref) + 0.01 * abs(objective(ref))
    scale = float(np.abs(demos).max())
    np.testing.assert_allclose(ours.barycenter, xla.barycenter, atol=1e-3 * scale)


def test_soft_dtw_barycenter_jit_vmap(rng):
    sets = rng.normal(size=(3, 4, 12, 1)).astype(np.float32)
    f = jax.jit(jax.vmap(lambda s: soft_dtw_barycenter(s, 0.5, n_iter=5).barycenter))
    assert f(sets).shape == (3, 12, 1)


def test_bad_inputs():
    xs = np.zeros((3, 5, 1))
    with pytest.raises(ValueError, match="weights must have shape"):
        dba(xs, weights=[1.0, 2.0])
    with pytest.raises(ValueError, match="weights must be >= 0"):
        dba(xs, weights=[1.0, -2.0, 1.0])
    with pytest.raises(ValueError, match="gamma must be > 0"):
        soft_dtw_barycenter(xs, 0.0)
    with pytest.raises(ValueError, match="init must have d"):
        dba(xs, init=np.zeros((5, 2)))
    with pytest.raises(ValueError, match="n_iter must be >= 1"):
        dba(xs, n_iter=0)


def test_soft_barycenter_ignores_missing_samples(x64, rng):
    _, demos = warped_demos(rng, n=4, T=30)
    holey = demos.copy()
    holey[1, 5:12] = np.nan
    init = demos.mean(0)
    # missing samples cost nothing: the objective equals the one with their cost zeroed
    res = soft_dtw_barycenter(holey, 0.1, init=init, n_iter=5, allow_missing=True)
    from tslearn.metrics import SoftDTW

    def reference(z):
        total = 0.0
        for demo in holey:
            w = (~np.isnan(demo).any(1)).astype(float)
            D = ((z[:, None] - np.nan_to_num(demo)[None]) ** 2).sum(-1) * w[None]
            total += SoftDTW(D, gamma=0.1).compute() / len(holey)
        return total

    np.testing.assert_allclose(res.losses[0], reference(init), rtol=1e-10)  # at the init
    assert np.isfinite(np.asarray(res.barycenter)).all()
    assert np.all(np.diff(np.asarray(res.losses)) <= 1e-9)
    assert reference(np.asarray(res.barycenter)) < reference(init)
    with pytest.raises(ValueError, match="init is required"):
        soft_dtw_barycenter(holey, 0.1, allow_missing=True)
    with pytest.raises(ValueError, match="xs contains NaN"):
        soft_dtw_barycenter(holey, 0.1, init=init)


def test_batched_soft_dtw_zero_weight_equals_dropping_the_cost(x64, rng):
    import jax.numpy as jnp

    from hrijax.soft_dtw.soft import batched_soft_dtw

    x, y = rng.normal(size=(1, 8, 2)), rng.normal(size=(1, 9, 2))
    w = np.ones((1, 9))
    w[0, 3:5] = 0.0
    n, m = jnp.array([8]), jnp.array([9])
    got = batched_soft_dtw(x, y, 0.2, n, m, 20, y_weight=jnp.asarray(w))
    D = ((x[0][:, None] - y[0][None]) ** 2).sum(-1) * w[0][None]
    from tslearn.metrics import SoftDTW

    assert float(got[0]) == pytest.approx(SoftDTW(D, gamma=0.2).compute(), rel=1e-10)
