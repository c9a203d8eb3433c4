"""The LASA benchmark task on synthetic 2-D demos (no dataset needed): folds, the four
methods, K selection, the measures."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import gmm as G
from hrijax import metrics
from hrijax.tasks import lasa

CONFIG = dataclasses.replace(lasa.Config(), n_steps=30, max_components=3, n_weights=8)


def _demos(seed=0, S=2, N=4, T=30):
    """``(S, N, T, 2)`` curved 2-D motions from scattered starts to the origin (mm)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    out = np.empty((S, N, T, 2))
    for a in range(S):
        for i in range(N):
            start = np.array([-40.0, 20.0 * (a + 1)]) + rng.normal(0, 4, 2)
            bow = (8 + 4 * a + rng.normal(0, 1)) * np.sin(np.pi * s)
            out[a, i] = start[None] * (1 - s)[:, None] + np.stack([0 * s, bow], 1)
    return jnp.asarray(out, jnp.float32)


@pytest.fixture(scope="module")
def folds():
    return lasa.folds(_demos())


def test_folds_leave_one_out(folds):
    demos = _demos()
    assert folds.train.shape == (2, 4, 3, 30, 2) and folds.held.shape == (2, 4, 30, 2)
    np.testing.assert_array_equal(folds.train[1, 2], demos[1, np.array([0, 1, 3])])
    with pytest.raises(ValueError, match=r"\(S, N >= 3, T, 2\)"):
        lasa.folds(demos[:, :2])


def test_gmr_fold_equals_fit_gmm_and_gmr(folds):
    out = lasa.reproduce_gmm(jax.random.PRNGKey(0), folds, 3, "gmr", CONFIG)
    train = folds.train[1, 2]
    t = jnp.linspace(0, 1, 30)
    x = jnp.concatenate([jnp.tile(t, 3)[:, None], train.reshape(-1, 2)], 1)
    gm, _ = G.fit_gmm(
        jax.random.PRNGKey(0), x, 3, init="time", reg=CONFIG.reg, max_iter=200, tol=1e-6
    )
    np.testing.assert_allclose(out.paths[1, 2], G.gmr(gm, t, [0], [1, 2]).mean, atol=1e-3)


def test_every_fold_gets_the_numbers_of_its_fit_alone(folds):
    # the folds run one after the other (each EM stops at its own convergence), not
    # as a vmap whose batched reductions round differently. To float rounding: the
    # map's body is compiled apart from the fold's own program, and on an AVX-512 AMD
    # EPYC (Zen 5) the TP-GMM paths differ by up to 2.4e-4 mm and the log-likelihoods
    # by 1.3e-6 relative (the float32 EM stops at a change of 1e-6, so rounding can
    # move its last step); on the Zen 3 and Intel machines before they were the same
    key = jax.random.PRNGKey(0)
    for method in ("gmr", "tpgmm"):
        out = lasa.reproduce_gmm(key, folds, 3, method, CONFIG, jnp.int32(2))
        alone = jax.jit(lambda tr, h, m=method: lasa._one_fold(key, tr, h, 3, m, CONFIG, 2))
        for s, i in np.ndindex(folds.held.shape[:2]):
            path, ll = alone(folds.train[s, i], folds.held[s, i])
            np.testing.assert_allclose(out.paths[s, i], path, rtol=0, atol=1e-3)  # mm
            np.testing.assert_allclose(out.log_likelihood[s, i], ll, rtol=1e-5)


def test_every_method_reproduces_from_the_held_out_start(folds):
    key = jax.random.PRNGKey(0)
    paths = {m: lasa.select_components(key, folds, m, CONFIG)[0] for m in ("gmr", "tpgmm")}
    pytest.importorskip("movement_primitives")
    pytest.importorskip("pytransform3d")
    paths["dmp"] = lasa.reproduce_dmp(folds, CONFIG)
    paths["promp"] = lasa.reproduce_promp(folds, CONFIG)
    start_gap = {
        m: np.linalg.norm(np.asarray(p[..., 0, :] - folds.held[..., 0, :]), axis=-1)
        for m, p in paths.items()
    }
    assert start_gap["dmp"].max() < 1e-6  # a DMP starts where it is put
    assert start_gap["promp"].max() < 1.0  # conditioned within condition_std (0.1 mm)
    # time-driven GMR starts at the training demos' mean start; the TP-GMM's start
    # frame pulls it towards the given one (loosely with K <= 3 over the whole motion)
    assert start_gap["gmr"].mean() > 2.0
    assert start_gap["tpgmm"].mean() < 0.7 * start_gap["gmr"].mean()
    end_gap = {m: np.linalg.norm(np.asarray(p[..., -1, :]), axis=-1) for m, p in paths.items()}
    for p in paths.values():
        assert p.shape == folds.held.shape and np.isfinite(np.asarray(p)).all()
    assert end_gap["promp"].max() < 1.0  # conditioned on the goal
    assert end_gap["dmp"].max() < 1.0  # its attractor
    assert end_gap["gmr"].max() < 2.0  # every demo ends there


def test_select_components_takes_the_best_held_out_likelihood(folds):
    paths, K, ll = lasa.select_components(jax.random.PRNGKey(0), folds, "tpgmm", CONFIG)
    assert ll.shape == (2, 2) and K.shape == (2,)
    np.testing.assert_array_equal(K, 2 + np.argmax(ll, axis=0))
    again = lasa.select_components(jax.random.PRNGKey(0), folds, "tpgmm", CONFIG)[0]
    np.testing.assert_array_equal(paths, again)  # deterministic
    with pytest.raises(ValueError, match="method"):
        lasa.select_components(jax.random.PRNGKey(0), folds, "dmp", CONFIG)


def test_one_program_for_every_candidate_K_equals_each_K_alone(folds):
    # select_components runs K = 2..3 as 3 components with the rest switched off
    key = jax.random.PRNGKey(0)
    for method in ("gmr", "tpgmm"):
        for K in (2, 3):
            alone = lasa.reproduce_gmm(key, folds, K, method, CONFIG)
            shared = lasa.reproduce_gmm(key, folds, 3, method, CONFIG, jnp.int32(K))
            np.testing.assert_allclose(shared.paths, alone.paths, atol=1e-3)  # mm
            np.testing.assert_allclose(shared.log_likelihood, alone.log_likelihood, rtol=1e-4)
    with pytest.raises(ValueError, match="n_active"):
        lasa.reproduce_gmm(key, folds, 3, "gmr", CONFIG, 4)


def test_evaluate_and_summarize(folds):
    paths = folds.held + 1.0  # every sample off by (1, 1) mm
    errors = lasa.evaluate(paths, folds)
    np.testing.assert_allclose(errors.rmse, np.sqrt(2.0), rtol=1e-5)
    np.testing.assert_allclose(errors.frechet, np.sqrt(2.0), rtol=1e-5)
    one = metrics.trajectory_errors(paths[0, 1], folds.held[0, 1])
    np.testing.assert_allclose(errors.sea[0, 1], one.sea, rtol=1e-5)
    np.testing.assert_allclose(errors.dtw[0, 1], one.dtw, rtol=1e-5)
    summary = lasa.summarize(errors)
    assert summary.per_shape.rmse.shape == (2,)
    np.testing.assert_allclose(summary.mean.sea, np.mean(np.asarray(errors.sea)), rtol=1e-5)


def test_config_rejects_bad_values():
    from hrijax.runner.config import apply_overrides

    with pytest.raises(ValueError, match="min_components"):
        apply_overrides(lasa.Config(), {"min_components": 5, "max_components": 3})
    with pytest.raises(ValueError, match="n_steps"):
        apply_overrides(lasa.Config(), {"n_steps": 2})
