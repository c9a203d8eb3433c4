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


def test_sample_is_one_program_with_the_op_by_op_numbers():
    """Every gesture at every demo length up to 512 runs through one compiled sampler
    (its keyframes padded, their count traced; the demos padded to 512 samples, their
    length traced); the demos are those of the gesture's own keyframes at their own
    length op by op, up to float rounding, and so are their filtered versions."""
    from hrijax.sim.subjects import GESTURES, default_gesture_subjects, perform_gesture
    from hrijax.sim.subjects.gestures import padded_keyframes

    subjects = jax.tree.map(lambda a: a[1:2], default_gesture_subjects())
    size = T._sample_core._cache_size()
    for gesture, n_steps in (("knock", 24), ("letter_N", 24), ("knock", 37)):  # 7, 4 keys
        config = T.Config(n_steps=n_steps)
        key = T.gesture_key(0, gesture)
        tr = T.sample(key, config, 1, 2, gesture=gesture, subjects=subjects)
        chex.assert_shape([tr.raw, tr.filtered], (1, 2, n_steps, 4))
        keys, n_keys = padded_keyframes(gesture)
        assert keys.shape == (7, 5) and n_keys == len(GESTURES[gesture])
        k_demo, k_cap = (jax.random.split(half, 2) for half in jax.random.split(key))
        subject = jax.tree.map(lambda a: a[0], subjects)
        for n, (kd, kc) in enumerate(zip(k_demo, k_cap, strict=True)):
            trial = perform_gesture(kd, subject, gesture, n_steps)
            raw = T._captured_angles(kc, trial.rotations, trial.positions, config.noise)
            np.testing.assert_allclose(tr.raw[0, n], raw, atol=2e-5)
            np.testing.assert_allclose(tr.filtered[0, n], sd.moving_average(raw, 5), atol=2e-5)
    assert T._sample_core._cache_size() == size + 1


def test_sample_with_plate_dropouts_runs_at_its_own_length():
    """Dropouts are placed over the whole recording, so a padded recording would lose
    other samples: with them the sampler runs unpadded (its own program)."""
    from hrijax.sim.mocap import MocapNoise

    noise = MocapNoise(0.001, 0.01, dropout_fraction=0.2, dropout_length=4)
    assert T._length_bucket(30, noise) == 30
    assert T._length_bucket(30, MocapNoise(0.001, 0.01)) == 512
    assert T._length_bucket(513, MocapNoise(0.001, 0.01)) == 1024


def test_play_on_the_nao_tracks_the_generalization(trials):
    from hrijax.sim import load_nao

    config, tr = trials
    out = T.evaluate(tr, config=config, nao=load_nao("v5"), key=jax.random.PRNGKey(1))
    chex.assert_shape(out.executed, (2, 30, 4))
    mse = np.asarray(T.summarize(out).mse)
    assert np.all(mse < 0.01), mse  # rad^2 (measured <= 0.003): the servo follows the plan
    assert np.all(mse > 0)


def test_play_runs_v5_and_v32_through_one_program(trials):
    """V3.2 differs from V5 only in numbers (link lengths, geom sizes, joint ranges):
    its playback reuses V5's compiled rollout with its own model, and gets the
    numbers of a rollout with the V3.2 model built in, to float rounding."""
    import jax.numpy as jnp

    from hrijax.runner.timing import compile_profile
    from hrijax.sim import load_nao, rollout

    config, tr = trials
    gens = np.asarray(tr.filtered[:, 0])  # (2, 30, 4)
    v5, v32 = load_nao("v5"), load_nao("v3.2")
    key = jax.random.PRNGKey(1)
    compile_profile()  # counting from here
    a = T.play(key, config, v5, gens)
    compiled = compile_profile().get("jit(roll)", (0.0, 0))[1]
    b = T.play(key, config, v32, gens)
    assert compile_profile().get("jit(roll)", (0.0, 0))[1] == compiled  # no second compile
    commands = jnp.asarray(np.stack([T.robot_commands(v32, g) for g in gens]), jnp.float32)
    ref = jax.jit(
        lambda c: rollout(v32, c, q0=c[:, 0], control_dt=config.control_dt, sites=T._SITES)
    )(commands)
    np.testing.assert_allclose(b.executed[0], T._captured_angles(
        jax.random.fold_in(key, 0), jnp.moveaxis(ref.site_rot[0], 1, 0),
        jnp.moveaxis(ref.site_pos[0], 1, 0), config.noise,
    ), atol=1e-5)  # fmt: skip
    assert np.abs(np.asarray(a.executed) - np.asarray(b.executed)).max() > 1e-3  # its own arm
    # the same playback in C MuJoCo (float64): MJX's angles to float32 rounding
    c = T.play(key, config, v32, gens, engine="mujoco")
    np.testing.assert_allclose(c.executed, b.executed, atol=1e-5)
    np.testing.assert_array_equal(c.clipped, b.clipped)
    with pytest.raises(ValueError, match="engine"):
        T.play(key, config, v32, gens, engine="warp")


def test_errors():
    with pytest.raises(ValueError, match="gesture"):
        T.sample(jax.random.PRNGKey(0), T.Config(), 1, 2, gesture="wave")
    with pytest.raises(ValueError, match="smooth_window"):
        T.sample(jax.random.PRNGKey(0), T.Config(smooth_window=4), 1, 2, gesture="sweep")
    with pytest.raises(ValueError, match="key"):
        from hrijax.sim import load_nao

        tr = T.Trials(np.zeros((1, 2, 10, 4)), np.zeros((1, 2, 10, 4)))
        T.evaluate(tr, nao=load_nao("v5"))
