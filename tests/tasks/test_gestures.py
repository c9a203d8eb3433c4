"""The gestures task: captured demos, generalization per subject, the robot's execution."""

import chex
import jax
import numpy as np
import pytest

from hrijax import soft_dtw as sd
from hrijax.tasks import gestures as T


@pytest.fixture(scope="module")
def trials():
    config = T.Config(n_steps=30)
    key = T.gesture_key(0, "sweep")
    return config, T.sample(key, config, 2, 3, gesture="sweep", subjects="default")


def test_sample_and_evaluate_match_the_pipeline(trials):
    config, tr = trials
    chex.assert_shape(tr.raw, (2, 3, 30, 4))
    # the filtered demos are the moving average of the captured angles
    chex.assert_trees_all_close(tr.filtered[1, 2], sd.moving_average(tr.raw[1, 2], 5), rtol=1e-6)
    # different subjects, different demonstrations
    assert not np.allclose(tr.raw[0], tr.raw[1])
    out = T.evaluate(tr, config=config)
    for s in range(2):
        ref = sd.generalize(tr.filtered[s], smooth_window=config.smooth_window, eps=config.eps)
        chex.assert_trees_all_close(out.generalized[s], ref.trajectory, rtol=1e-5, atol=1e-6)
    assert np.isnan(np.asarray(out.mse)).all()  # no robot: no execution error


def test_play_on_the_nao_tracks_the_generalization(trials):
    from hrijax.sim import load_nao

    config, tr = trials
    out = T.evaluate(tr, config=config, nao=load_nao("v5"), key=jax.random.PRNGKey(1))
    chex.assert_shape(out.executed, (2, 30, 4))
    mse = np.asarray(T.summarize(out).mse)
    assert np.all(mse < 0.01), mse  # rad^2 (measured <= 0.003): the servo follows the plan
    assert np.all(mse > 0)


def test_errors():
    with pytest.raises(ValueError, match="gesture"):
        T.sample(jax.random.PRNGKey(0), T.Config(), 1, 2, gesture="wave")
    with pytest.raises(ValueError, match="smooth_window"):
        T.sample(jax.random.PRNGKey(0), T.Config(smooth_window=4), 1, 2, gesture="sweep")
    with pytest.raises(ValueError, match="key"):
        from hrijax.sim import load_nao

        tr = T.Trials(np.zeros((1, 2, 10, 4)), np.zeros((1, 2, 10, 4)))
        T.evaluate(tr, nao=load_nao("v5"))
