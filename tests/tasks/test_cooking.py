"""The cooking task: trials, outcome bookkeeping (eqs. 5.1, 5.2), the Bayesian variant."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import intent
from hrijax.tasks import cooking as T


@pytest.fixture(scope="module")
def trials():
    config = dataclasses.replace(T.Config(), n_steps=80)
    return config, T.sample(jax.random.PRNGKey(0), config, 2, 3, setup=1, subjects="default")


def test_trials_shapes_and_timing(trials):
    config, tr = trials
    chex.assert_shape(tr.paths, (2, 3, 80, 3))
    chex.assert_shape(tr.bowls, (2, 3, 3, 3))
    assert np.all(np.asarray(tr.pick) == round(config.hold / config.dt) + 1)  # first moving
    assert np.all(np.asarray(tr.drop) > np.asarray(tr.pick))
    # the hand ends above the target bowl (drop height 10 cm, spread 3 cm)
    end = np.asarray(tr.paths[:, :, -1])
    bowl = np.take_along_axis(np.asarray(tr.bowls), np.asarray(tr.target)[..., None, None], 2)
    assert np.all(np.linalg.norm(end - bowl[:, :, 0], axis=-1) < 0.25)


def test_sample_compiles_once_for_both_setups_and_drop_heights(trials):
    config, tr = trials
    before = T._sample_chunk._cache_size()
    for setup, height in [(1, config.drop_height), (2, 0.1), (2, 0.05)]:
        at = dataclasses.replace(config, drop_height=height)
        other = T.sample(jax.random.PRNGKey(0), at, 2, 3, setup=setup, subjects="default")
        if setup == 1 and height == config.drop_height:
            np.testing.assert_array_equal(np.asarray(other.paths), np.asarray(tr.paths))
    # any number of subjects and trials: the same program, over chunks of trials (here
    # two subjects alike but for speed, their trials across a chunk's border)
    from hrijax.sim.subjects import default_cook_subjects

    one = jax.tree.map(lambda a: jnp.repeat(jnp.asarray(a)[:1], 2), default_cook_subjects())
    pair = one._replace(speed=one.speed * jnp.array([1.0, 2.0]))
    n = T._CHUNK // 2 + 20
    many = T.sample(jax.random.PRNGKey(1), config, 2, n, subjects=pair)
    chex.assert_shape(many.paths, (2, n, 80, 3))
    assert T._sample_chunk._cache_size() == before  # the fixture's sizes: compiled already
    moving = np.asarray(many.drop - many.pick, np.float64).mean(axis=1)  # (2,) steps
    assert 1.7 < moving[0] / moving[1] < 2.3  # each trial moved at its own subject's speed
    high = np.asarray(other.paths[:, :, -1, 2])
    low = np.asarray(T.sample(jax.random.PRNGKey(0), dataclasses.replace(config, drop_height=0.0),
                              2, 3, setup=2, subjects="default").paths[:, :, -1, 2])  # fmt: skip
    assert np.all(high > low)  # the traced release height is used


def test_evaluate_equals_first_prediction_per_trial(trials):
    config, tr = trials
    th = jnp.array([0.1, 0.15])
    out = T.evaluate(tr, th)
    chex.assert_shape(out.step, (2, 3, 2))
    for s in range(2):
        for n in range(3):
            fp = intent.first_prediction(
                tr.paths[s, n], tr.bowls[s, n], th, start=tr.pick[s, n], stop=tr.drop[s, n]
            )
            np.testing.assert_array_equal(out.step[s, n], fp.step)
            np.testing.assert_array_equal(out.bowl[s, n], fp.bowl)
    made = np.asarray(out.step) >= 0
    assert np.all(
        np.asarray(out.step)[made]
        < np.broadcast_to(np.asarray(tr.drop)[..., None], made.shape)[made]
    )


def test_summarize_outcomes_and_lead():
    dt = 0.05
    tr = T.Trials(
        paths=jnp.zeros((1, 3, 4, 3)),
        target=jnp.array([[1, 2, 2]]),
        pick=jnp.array([[20, 20, 20]]),
        drop=jnp.array([[50, 50, 40]]),
        bowls=jnp.zeros((1, 3, 3, 3)),
        dt=jnp.full((1, 3), dt),
    )
    step, bowl = jnp.array([[30, -1, 20]]), jnp.array([[1, -1, 0]])
    out = jax.vmap(jax.vmap(T._score))(step, bowl, tr.target, tr.drop, tr.dt)
    s = T.summarize(out).per_subject
    np.testing.assert_allclose([s.correct[0], s.none[0], s.wrong[0]], [100 / 3] * 3, rtol=1e-6)
    lead = (50 - 30) * dt  # eq. 5.1, correct predictions only
    np.testing.assert_allclose(s.lead[0], lead, rtol=1e-6)
    np.testing.assert_allclose(s.lead_pct[0], 100 * lead / (50 * dt), rtol=1e-6)  # eq. 5.2


def test_bayes_predictor_runs_and_is_sensible(trials):
    _, tr = trials
    out = T.evaluate_bayes(tr, jnp.array([0.9, 0.99]), beta=100.0)
    chex.assert_shape(out.step, (2, 3, 2))
    # a stricter posterior threshold never predicts earlier
    a, b = np.asarray(out.step[..., 0]), np.asarray(out.step[..., 1])
    both = (a >= 0) & (b >= 0)
    assert np.all(a[both] <= b[both])


def test_sample_errors():
    with pytest.raises(ValueError, match="setup"):
        T.sample(jax.random.PRNGKey(0), T.Config(), 2, 2, setup=3)
    with pytest.raises(ValueError, match="window"):
        T.sample(jax.random.PRNGKey(0), T.Config(window=1), 2, 2)


def test_evaluate_many_is_one_call_through_one_program(trials):
    """Chunks of 4 trials (small, so that the 6 trials cross a border) and blocks of at
    least 8 thresholds: every outcome equals one direct call's, and one program serves
    every trial count and every threshold count up to 8; 9 thresholds take a block
    of 16."""
    config, tr = trials
    th = jnp.array([0.02, 0.05, 0.1, 0.15, 0.3])
    kw = dict(min_motion=config.min_motion, window=config.window, dims=(0, 1))
    many = T.evaluate_many(tr, th, chunk=4, min_block=8, **kw)
    direct = T.evaluate(tr, th, **kw)
    before = T._chunk_outcome._cache_size()
    for a, b in zip(many, direct, strict=True):
        assert isinstance(a, np.ndarray) and a.shape == (2, 3, 5)
        np.testing.assert_array_equal(a, np.asarray(b))
    # a scalar threshold and fewer trials: (S, N) outcomes, the same program
    one = T.evaluate_many(jax.tree.map(lambda a: a[:1], tr), 0.05, chunk=4, min_block=8, **kw)
    np.testing.assert_array_equal(one.step, np.asarray(direct.step)[:1, :, 1])
    assert T._chunk_outcome._cache_size() == before
    nine = T.evaluate_many(tr, jnp.linspace(0.02, 0.3, 9), chunk=4, min_block=8, **kw)
    assert nine.step.shape == (2, 3, 9) and T._chunk_outcome._cache_size() == before + 1
    bayes = T.evaluate_many(tr, [0.9, 0.99], predictor="bayes", beta=100.0, chunk=4, min_block=8)
    ref = T.evaluate_bayes(tr, jnp.array([0.9, 0.99]), beta=100.0)
    for a, b in zip(bayes, ref, strict=True):
        np.testing.assert_array_equal(a, np.asarray(b))


def test_evaluate_many_errors(trials):
    _, tr = trials
    with pytest.raises(ValueError, match="predictor"):
        T.evaluate_many(tr, 0.1, predictor="kalman")
    with pytest.raises(ValueError, match="thresholds"):
        T.evaluate_many(tr, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="thresholds"):
        T.evaluate_many(tr, [])
    with pytest.raises(ValueError, match="chunk"):
        T.evaluate_many(tr, 0.1, chunk=0)
    with pytest.raises(ValueError, match="min_block"):
        T.evaluate_many(tr, 0.1, min_block=0)
    with pytest.raises(ValueError, match="beta"):
        T.evaluate_many(tr, 0.1, beta=10.0)
