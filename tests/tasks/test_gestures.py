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


def test_sample_is_one_program_per_length_with_the_op_by_op_numbers():
    """Every gesture at a demo length runs through one compiled sampler (its keyframes
    padded, their count traced); the demos are those of the gesture's own keyframes
    op by op, up to float rounding."""
    from hrijax.sim.subjects import GESTURES, default_gesture_subjects, perform_gesture
    from hrijax.sim.subjects.gestures import padded_keyframes

    config = T.Config(n_steps=24)
    subjects = jax.tree.map(lambda a: a[1:2], default_gesture_subjects())
    size = T._sample_core._cache_size()
    for gesture in ("knock", "letter_N"):  # 7 and 4 keyframes
        key = T.gesture_key(0, gesture)
        tr = T.sample(key, config, 1, 2, gesture=gesture, subjects=subjects)
        keys, n_keys = padded_keyframes(gesture)
        assert keys.shape == (7, 5) and n_keys == len(GESTURES[gesture])
        k_demo, k_cap = (jax.random.split(half, 2) for half in jax.random.split(key))
        subject = jax.tree.map(lambda a: a[0], subjects)
        for n, (kd, kc) in enumerate(zip(k_demo, k_cap, strict=True)):
            trial = perform_gesture(kd, subject, gesture, 24)
            raw = T._captured_angles(kc, trial.rotations, trial.positions, config.noise)
            np.testing.assert_allclose(tr.raw[0, n], raw, atol=2e-5)
    assert T._sample_core._cache_size() == size + 1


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
