"""TP-GMM against plain GMM (one identity frame) and a numpy EM written here (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import gmm as G


def _log_gauss(x, mu, cov):
    """numpy ``log N(x | mu, cov)`` for ``x (N, d)``."""
    d = x.shape[1]
    diff = x - mu
    sol = np.linalg.solve(cov, diff.T).T
    _, logdet = np.linalg.slogdet(cov)
    return -0.5 * (np.sum(diff * sol, 1) + logdet + d * np.log(2 * np.pi))


def numpy_tp_em(X, weights, means, covs, n_iter, reg=1e-6):
    """Calinon (2016) TP-GMM EM, eqs. 2-4, written directly: ``X (P, N, d)``."""
    P, N, d = X.shape
    K = len(weights)
    lls = []
    for _ in range(n_iter):
        logp = np.log(weights)[:, None] + sum(
            np.stack([_log_gauss(X[p], means[p, k], covs[p, k]) for k in range(K)])
            for p in range(P)
        )  # (K, N)
        mx = logp.max(0)
        norm = mx + np.log(np.exp(logp - mx).sum(0))
        lls.append(norm.mean())
        h = np.exp(logp - norm)
        nk = h.sum(1) + 10 * np.finfo(float).eps
        weights = nk / nk.sum()
        means = np.einsum("kn,pnd->pkd", h, X) / nk[None, :, None]
        covs = np.empty((P, K, d, d))
        for p in range(P):
            for k in range(K):
                diff = X[p] - means[p, k]
                covs[p, k] = (h[k, :, None] * diff).T @ diff / nk[k] + reg * np.eye(d)
    return weights, means, covs, np.array(lls)


def _demos(rng, n_demos=5, T=30):
    """Straight 2-D reaches from random starts to random goals, with time:
    world samples (n_demos * T, 3) and per-demo frames (start, goal)."""
    t = np.linspace(0, 1, T)
    starts = rng.normal([0, 0], 0.5, (n_demos, 2))
    goals = rng.normal([3, 1], 0.5, (n_demos, 2))
    s = 3 * t**2 - 2 * t**3
    paths = starts[:, None] + s[None, :, None] * (goals - starts)[:, None]
    paths += 0.02 * rng.normal(size=paths.shape)
    world = np.concatenate([np.broadcast_to(t, (n_demos, T))[..., None], paths], -1)
    return world.reshape(-1, 3), starts, goals, T


def _local_data(world, starts, goals, T):
    eye = np.broadcast_to(np.eye(2), (len(starts), 2, 2))
    local = []
    for origin in (starts, goals):
        A, b = G.task_frames(jnp.asarray(eye), jnp.asarray(origin))  # per demo
        A = jnp.repeat(A, T, axis=0)[None]
        b = jnp.repeat(b, T, axis=0)[None]
        local.append(G.express_in_frames(jnp.asarray(world), A, b)[0])
    return jnp.stack(local)  # (2, N, 3)


def test_one_identity_frame_equals_fit_gmm_and_gmr(x64, rng):
    world, *_ = _demos(rng)
    key = jax.random.PRNGKey(3)
    tp, tp_info = G.fit_tpgmm(key, world[None], 4, init="time", max_iter=50, tol=0.0)
    g, info = G.fit_gmm(key, world, 4, init="time", max_iter=50, tol=0.0)
    np.testing.assert_allclose(tp.means[0], g.means, atol=1e-12)
    np.testing.assert_allclose(tp.covariances[0], g.covariances, atol=1e-12)
    np.testing.assert_allclose(tp.weights, g.weights, atol=1e-12)
    np.testing.assert_allclose(tp_info.log_likelihood, info.log_likelihood, atol=1e-12)
    A, b = G.task_frames(jnp.eye(2)[None], jnp.zeros((1, 2)))
    t = jnp.linspace(0, 1, 17)
    got = G.tp_gmr(tp, A, b, t, [0], [1, 2])
    want = G.gmr(g, t, [0], [1, 2])
    np.testing.assert_allclose(got.mean, want.mean, atol=1e-10)
    np.testing.assert_allclose(got.covariance, want.covariance, atol=1e-10)


def test_em_matches_numpy_reference_from_same_init(x64, rng):
    world, starts, goals, T = _demos(rng)
    X = _local_data(world, starts, goals, T)
    tp0, _ = G.fit_tpgmm(jax.random.PRNGKey(0), X, 3, init="time", max_iter=1, tol=0.0)
    tp, info = G.fit_tpgmm(jax.random.PRNGKey(0), X, 3, init=tp0, max_iter=12, tol=0.0)
    w, m, c, lls = numpy_tp_em(np.asarray(X), *(np.asarray(a) for a in tp0), 12)
    np.testing.assert_allclose(tp.weights, w, atol=1e-10)
    np.testing.assert_allclose(tp.means, m, atol=1e-10)
    np.testing.assert_allclose(tp.covariances, c, atol=1e-10)
    np.testing.assert_allclose(info.log_likelihood, lls, rtol=1e-10)
    assert float(G.tp_log_likelihood(tp, X)) >= lls[-1] - 1e-12


def test_em_never_decreases_log_likelihood(x64, rng):
    world, starts, goals, T = _demos(rng, n_demos=6)
    X = _local_data(world, starts, goals, T)
    for seed in range(3):
        _, info = G.fit_tpgmm(jax.random.PRNGKey(seed), X, 4, max_iter=60, tol=0.0)
        assert np.all(np.diff(np.asarray(info.log_likelihood)) >= -1e-9)


def test_product_matches_numpy_and_generalizes_to_new_frames(x64, rng):
    world, starts, goals, T = _demos(rng, n_demos=8)
    X = _local_data(world, starts, goals, T)
    tp, _ = G.fit_tpgmm(jax.random.PRNGKey(0), X, 5, init="time", max_iter=100, tol=1e-10)
    start, goal = np.array([-1.0, 1.5]), np.array([4.0, -0.5])
    A, b = G.task_frames(jnp.broadcast_to(jnp.eye(2), (2, 2, 2)), jnp.asarray([start, goal]))
    fused = G.tp_product(tp, A, b)
    for k in range(5):  # the product of Gaussians by hand
        covs = [np.asarray(A[p] @ tp.covariances[p, k] @ A[p].T) for p in range(2)]
        mus = [np.asarray(A[p] @ tp.means[p, k] + b[p]) for p in range(2)]
        S = np.linalg.inv(sum(np.linalg.inv(c) for c in covs))
        mu = S @ sum(np.linalg.solve(c, m) for c, m in zip(covs, mus, strict=True))
        np.testing.assert_allclose(fused.covariances[k], S, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fused.means[k], mu, rtol=1e-9, atol=1e-12)
    t = jnp.linspace(0, 1, T)
    res = G.tp_gmr(tp, A, b, t, [0], [1, 2])
    for q in (0, T // 3, T - 1):  # GMR per frame, then the product, by hand
        covs, mus = [], []
        for p in range(2):
            r = G.gmr(G.GMM(tp.weights, tp.means[p], tp.covariances[p]), t[q : q + 1], [0], [1, 2])
            Ao = np.asarray(A[p, 1:, 1:])
            covs.append(Ao @ np.asarray(r.covariance[0]) @ Ao.T)
            mus.append(Ao @ np.asarray(r.mean[0]) + np.asarray(b[p, 1:]))
        S = np.linalg.inv(sum(np.linalg.inv(c) for c in covs))
        mu = S @ sum(np.linalg.solve(c, m) for c, m in zip(covs, mus, strict=True))
        np.testing.assert_allclose(res.covariance[q], S, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.mean[q], mu, rtol=1e-9, atol=1e-12)
    path = res.mean
    # GMR per frame is smoother in time than GMR of the joint product (which counts
    # time once per frame and steps between components)
    joint = G.gmr(G.tp_product(tp, A, b), t, [0], [1, 2]).mean
    wiggle = lambda p: np.abs(np.diff(np.asarray(p), 2, axis=0)).max()  # noqa: E731
    assert wiggle(path) < 0.5 * wiggle(joint)
    # the new start and goal are outside every demonstration's; the path still joins them
    assert np.linalg.norm(path[0] - start) < 0.1
    assert np.linalg.norm(path[-1] - goal) < 0.1


def test_vmaps_over_data_sets_and_frames(x64, rng):
    sets = [_local_data(*_demos(np.random.default_rng(s))) for s in range(3)]
    X = jnp.stack(sets)
    fit = jax.vmap(lambda x: G.fit_tpgmm(jax.random.PRNGKey(0), x, 3, init="time")[0])
    tps = fit(X)
    one = G.fit_tpgmm(jax.random.PRNGKey(0), sets[1], 3, init="time")[0]
    np.testing.assert_allclose(tps.means[1], one.means, atol=1e-10)
    # zero-weight padding leaves the fit unchanged (so data sets of different sizes vmap)
    padded = jnp.concatenate([sets[1], jnp.zeros((2, 7, 3))], axis=1)
    w = jnp.r_[jnp.ones(sets[1].shape[1]), jnp.zeros(7)]
    pad_fit = G.fit_tpgmm(jax.random.PRNGKey(0), padded, 3, init="time", sample_weight=w)[0]
    np.testing.assert_allclose(pad_fit.means, one.means, atol=1e-8)
    np.testing.assert_allclose(pad_fit.covariances, one.covariances, atol=1e-8)
    origins = jnp.asarray(rng.normal(size=(4, 2, 2)))
    frames = jax.vmap(lambda o: G.task_frames(jnp.broadcast_to(jnp.eye(2), (2, 2, 2)), o))(origins)
    paths = jax.vmap(lambda A, b: G.tp_gmr(one, A, b, jnp.linspace(0, 1, 9), [0], [1, 2]).mean)(
        *frames
    )
    assert paths.shape == (4, 9, 2) and np.isfinite(np.asarray(paths)).all()


def test_bad_inputs_raise(x64, rng):
    world, starts, goals, T = _demos(rng)
    X = _local_data(world, starts, goals, T)
    with pytest.raises(ValueError, match=r"data must have shape \(P, N, d\)"):
        G.fit_tpgmm(jax.random.PRNGKey(0), world, 3)
    with pytest.raises(ValueError, match="data"):
        G.fit_tpgmm(jax.random.PRNGKey(0), X.at[0, 3, 1].set(jnp.nan), 3)
    with pytest.raises(ValueError, match="n_components"):
        G.fit_tpgmm(jax.random.PRNGKey(0), X[:, :2], 3)
    tp, _ = G.fit_tpgmm(jax.random.PRNGKey(0), X, 3, max_iter=3)
    with pytest.raises(ValueError, match="frames must be A"):
        G.tp_product(tp, jnp.eye(3)[None], jnp.zeros((1, 3)))
    with pytest.raises(ValueError, match="init must have means"):
        G.fit_tpgmm(jax.random.PRNGKey(0), X[:1], 3, init=tp)
    with pytest.raises(ValueError, match="rotations must be"):
        G.task_frames(jnp.eye(2), jnp.zeros(2))


def test_switched_off_components_leave_the_tpgmm_unchanged(x64, rng):
    t = np.tile(np.linspace(0, 1, 40), 3)
    X = np.c_[t, np.cos(2 * t) + 0.05 * rng.normal(size=t.size), t]
    frames = np.stack([X, X - np.r_[0.0, 1.0, 0.5]])  # (2, N, 3)
    key = jax.random.PRNGKey(0)
    fit = jax.jit(lambda n: G.fit_tpgmm(key, frames, 5, init="time", tol=1e-9, n_active=n))
    for K in (2, 5):
        tp, info = fit(K)
        ref, ref_info = G.fit_tpgmm(key, frames, K, init="time", tol=1e-9)
        np.testing.assert_allclose(tp.means[:, :K], ref.means, atol=1e-8)
        np.testing.assert_allclose(tp.covariances[:, :K], ref.covariances, atol=1e-8)
        assert int(info.n_iter) == int(ref_info.n_iter)
        np.testing.assert_allclose(
            G.tp_log_likelihood(tp, frames), G.tp_log_likelihood(ref, frames), atol=1e-9
        )
        A = np.broadcast_to(np.eye(3), (2, 3, 3))
        b = np.array([[0.0, 0.1, 0.0], [0.0, 0.9, 0.4]])
        q = np.linspace(0, 1, 5)
        np.testing.assert_allclose(
            G.tp_gmr(tp, A, b, q, [0], [1, 2]).mean, G.tp_gmr(ref, A, b, q, [0], [1, 2]).mean,
            atol=1e-8,
        )  # fmt: skip
