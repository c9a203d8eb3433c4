"""Kalman filter against filterpy and a hand computation; confidence (4.9) recursion."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import kalman as K


def filterpy_run(model, z, x0, P0):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(3, 1)
    kf.F, kf.H, kf.Q, kf.R = (np.asarray(a) for a in model)
    kf.x, kf.P = np.asarray(x0)[:, None], np.asarray(P0)
    means, covs, preds, pvars = [], [], [], []
    for zz in z:
        if np.isnan(zz):
            kf.update(None)
        else:
            kf.update(zz)
        means.append(kf.x[:, 0].copy())
        covs.append(kf.P.copy())
        kf.predict()
        preds.append(kf.x[0, 0])
        pvars.append(kf.P[0, 0])
    return np.array(means), np.array(covs), np.array(preds), np.array(pvars)


def test_matches_filterpy(x64, rng):
    from filterpy.common import Q_discrete_white_noise

    model = K.constant_acceleration_model(1.0, 0.5, 70.0)
    np.testing.assert_array_equal(model.Q, Q_discrete_white_noise(3, 1.0, 0.5))
    z = np.cumsum(rng.normal(size=60)) * 5
    z[[10, 11, 30]] = np.nan  # dropped frames skip the update
    res = K.kf_filter(model, z)
    s0 = K.kf_init(model, z[0])
    m, P, pred, pv = filterpy_run(model, z, s0.mean, s0.cov)
    np.testing.assert_allclose(res.means, m, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.covs, P, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.predictions[:, 0], pred, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.pred_variances[:, 0, 0], pv, rtol=1e-10)
    assert np.isnan(res.innovations[10, 0]) and np.isfinite(res.innovations[12, 0])
    np.testing.assert_allclose(res.covs, np.swapaxes(res.covs, 1, 2), atol=0)


def test_two_steps_by_hand(x64):
    # dt 1, q 0: predict x = F x, P = F P F^T; update with H = [1 0 0], R = 1
    model = K.constant_acceleration_model(1.0, 0.0, 1.0)
    init = K.KFState(jnp.zeros(3), jnp.eye(3))
    res = K.kf_filter(model, jnp.array([1.0, 3.0]), init=init)
    # step 0: S = 2, K = [1/2, 0, 0]; x = [1/2, 0, 0]; P = diag(1/2, 1, 1)
    np.testing.assert_allclose(res.means[0], [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.covs[0], np.diag([0.5, 1.0, 1.0]), atol=1e-12)
    F = np.array([[1, 1, 0.5], [0, 1, 1], [0, 0, 1]])
    P1 = F @ np.diag([0.5, 1.0, 1.0]) @ F.T
    np.testing.assert_allclose(res.pred_variances[0, 0, 0], P1[0, 0], atol=1e-12)
    # step 1: x- = F x = [1/2, 0, 0]; K = P1 H^T / (P1[0,0] + 1)
    gain = P1[:, 0] / (P1[0, 0] + 1)
    np.testing.assert_allclose(res.means[1], np.array([0.5, 0, 0]) + gain * 2.5, atol=1e-12)


def test_confidence_recursion_equals_explicit_sum(x64, rng):
    L = rng.uniform(size=25)
    for phi in (0.1, 0.45, 1.0):
        c = np.asarray(K.confidence(L, phi))
        for t in range(len(L)):
            w = phi ** np.arange(t, -1, -1)
            np.testing.assert_allclose(c[t], np.sum(w * L[: t + 1]) / np.sum(w), rtol=1e-12)
    batched = jax.vmap(K.confidence, in_axes=(None, 0))(L, jnp.array([0.2, 0.9]))
    assert batched.shape == (2, 25)


def test_likelihood_and_predictive_confidence(x64):
    np.testing.assert_allclose(K.likelihood(3.0, 1.0, 4.0), np.exp(-0.5), rtol=1e-12)
    from scipy.stats import norm

    p = K.predictive_confidence(2.0, 0.0, 3.0, 1.0)
    np.testing.assert_allclose(p, 2 * norm.sf(1.0), rtol=1e-10)


def test_bad_parameters_rejected():
    with pytest.raises(ValueError, match="phi"):
        K.confidence(np.ones(3), 0.0)
    with pytest.raises(ValueError, match="phi"):
        K.confidence(np.ones(3), 1.5)
    with pytest.raises(ValueError, match="dt"):
        K.constant_acceleration_model(0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="q"):
        K.constant_acceleration_model(1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="r"):
        K.constant_acceleration_model(1.0, 1.0, -0.7)
    with pytest.raises(ValueError, match="zs"):
        K.kf_filter(K.constant_acceleration_model(), np.zeros((4, 2)))


def test_batch_filter_equals_vmapped(x64, rng):
    model = K.constant_acceleration_model(1.0, 0.7, 50.0)
    z = np.cumsum(rng.normal(size=(7, 40)), 1) * 3
    z[2, 5:8] = np.nan
    a = K.kf_filter_batch(model, z)  # missing=True: the default
    b = jax.vmap(lambda zz: K.kf_filter(model, zz))(jnp.asarray(z))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-10)
    c = K.kf_filter_batch(model, np.nan_to_num(z), missing=False)
    d = jax.vmap(lambda zz: K.kf_filter(model, zz))(jnp.asarray(np.nan_to_num(z)))
    for x, y in zip(c, d, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="NaN"):
        K.kf_filter_batch(model, z, missing=False)


def test_result_likelihoods_are_aligned(x64, rng):
    """KFResult.likelihoods[t] is eq. 4.8 of z_t under the prediction made at t - 1, and
    log_likelihoods is the marginal log N(z_t; H x, H P H^T + R) (0 where missing)."""
    from scipy.stats import norm

    model = K.constant_acceleration_model(1.0, 0.5, 70.0)
    z = np.cumsum(rng.normal(size=40)) * 5
    z[[7, 20]] = np.nan
    res = K.kf_filter(model, z)
    by_hand = K.likelihood(z[1:], res.predictions[:-1, 0], res.pred_variances[:-1, 0, 0])
    chex.assert_trees_all_close(res.likelihoods[1:], by_hand, rtol=1e-12)
    assert np.isnan(res.likelihoods[7]) and np.isnan(res.likelihoods[20])
    s0 = K.kf_init(model, z[0])
    chex.assert_trees_all_close(res.likelihoods[0], 1.0)  # the first prediction is z0 itself
    var = np.concatenate([[s0.cov[0, 0]], res.pred_variances[:-1, 0, 0]]) + 70.0
    mean = np.concatenate([[z[0]], res.predictions[:-1, 0]])
    ref = np.where(np.isnan(z), 0.0, norm.logpdf(z, mean, np.sqrt(var)))
    chex.assert_trees_all_close(res.log_likelihoods, ref, rtol=1e-10)
    # the confidence of eq. 4.9 straight from the result
    c = K.confidence(res.likelihoods, 0.45)
    chex.assert_shape(c, (40,))
    # kf_step reports the same, by name
    _, step = K.kf_step(model, s0, z[0])
    chex.assert_trees_all_close(step.log_likelihood, res.log_likelihoods[0])
    chex.assert_trees_all_close(step.prediction, res.predictions[0])


def test_filter_vmaps_over_parameters_like_the_loop(x64, rng):
    z = jnp.asarray(np.cumsum(rng.normal(size=(6, 40)), 1))
    qs = jnp.array([0.1, 1.0, 10.0])

    def run(q, zz):
        return K.kf_filter(K.constant_acceleration_model(1.0, q, 70.0), zz)

    out = jax.jit(jax.vmap(jax.vmap(run, in_axes=(None, 0)), in_axes=(0, None)))(qs, z)
    for i, q in enumerate(qs):
        for b in range(6):
            one = run(q, z[b])
            chex.assert_trees_all_close(
                jax.tree.map(lambda a, i=i, b=b: a[i, b], out), one, rtol=1e-10, atol=1e-10
            )
    # more process noise: the filter trusts the model less and follows the data more
    assert float(jnp.mean(jnp.abs(out.innovations[2]))) < float(
        jnp.mean(jnp.abs(out.innovations[0]))
    )
