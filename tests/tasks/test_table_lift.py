"""The table-lift task: the closed loop (MJX and ideal arm), gradients, the task API."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import control as C
from hrijax.sim.subjects import default_lift_subjects, intended_lift
from hrijax.tasks import table_lift as T


@pytest.fixture(scope="module")
def lift_setup():
    env = C.TableLiftEnv()
    q = C.guided_q_learning(jax.random.PRNGKey(0), env, 200).q
    subjects = default_lift_subjects()
    z = jax.vmap(lambda k, s: 1e3 * intended_lift(k, s, n_steps=60))(
        jax.random.split(jax.random.PRNGKey(2), 5), subjects
    )
    return q, subjects, z


def test_closed_loop_jit_vmap_and_prediction_helps(lift_setup):
    q, subjects, z = lift_setup
    params = T.LiftParams(0.45, 1.0, 70.0)
    keys = jax.random.split(jax.random.PRNGKey(3), 5)

    def rmse(predict):
        f = jax.jit(jax.vmap(lambda k, zz, s: T.lift_trial(k, zz, s, q, params, predict=predict)))
        tr = f(keys, z, subjects)
        assert tr.z1.shape == (5, 60)
        return np.sqrt(np.mean((np.asarray(tr.z1) - np.asarray(tr.z2)) ** 2, 1))

    without, with_ = rmse(False), rmse(True)
    assert np.all(np.isfinite(with_)) and np.mean(with_) < np.mean(without)
    with pytest.raises(ValueError, match="phi"):
        T.lift_trial(
            keys[0], z[0], jax.tree.map(lambda a: a[0], subjects), q, T.LiftParams(0.0, 1.0, 70.0)
        )


def test_gradient_wrt_phi_matches_finite_differences(x64, lift_setup):
    q, subjects, z = lift_setup
    s = jax.tree.map(lambda a: a[1], subjects)
    zz = jnp.asarray(z[1], jnp.float64)

    def loss(phi):
        tr = T.lift_trial(jax.random.PRNGKey(4), zz, s, q, T.LiftParams(phi, 1.0, 70.0), relax=5.0)
        return jnp.sqrt(jnp.mean((tr.z1 - tr.z2) ** 2))

    g = jax.grad(loss)(0.45)
    h = 1e-5
    fd = (loss(0.45 + h) - loss(0.45 - h)) / (2 * h)
    assert np.isfinite(g)
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-8)


def test_mjx_arm_tracks_commands():
    from hrijax.sim import load_nao

    arm = T.lift_arm(load_nao("v5"))
    assert arm.height_grid[-1] > 350  # mm of lift range
    env = C.TableLiftEnv()
    q = C.guided_q_learning(jax.random.PRNGKey(0), env, 200).q
    s = jax.tree.map(lambda a: a[0], default_lift_subjects())
    zi = 1e3 * intended_lift(jax.random.PRNGKey(5), s, n_steps=50)
    tr = jax.jit(lambda k: T.lift_trial(k, zi, s, q, T.LiftParams(0.45, 1.0, 70.0), arm=arm))(
        jax.random.PRNGKey(6)
    )
    err = np.abs(np.asarray(tr.z1) - np.asarray(tr.z2))
    assert np.isfinite(err).all() and np.sqrt(np.mean(err**2)) < 30.0
    # the same loop with the arm in C MuJoCo (one host call a period): MJX's trace up to
    # float32 rounding, alone or as a batch (the vmapped callback steps every trial)
    c_arm = T.lift_arm(load_nao("v5"), engine="mujoco")
    c_run = jax.jit(
        jax.vmap(lambda k: T.lift_trial(k, zi, s, q, T.LiftParams(0.45, 1.0, 70.0), arm=c_arm))
    )
    c = c_run(jnp.stack([jax.random.PRNGKey(6), jax.random.PRNGKey(7)]))
    np.testing.assert_allclose(c.z2[0], tr.z2, atol=1e-3)  # mm
    np.testing.assert_allclose(c.z1[0], tr.z1, atol=1e-3)
    np.testing.assert_array_equal(c.action[0], tr.action)
    assert np.abs(np.asarray(c.z1[1] - c.z1[0])).max() > 0.1  # the second key's own trial
    with pytest.raises(ValueError, match="engine must be one of"):
        T.lift_arm(load_nao("v5"), engine="warp")


def test_sample_evaluate_summarize_match_the_loop(lift_setup):
    q = lift_setup[0]
    config = dataclasses.replace(T.Config(), n_steps=40)
    trials = T.sample(jax.random.PRNGKey(7), config, 2, 3, subjects="default")
    chex.assert_shape(trials.intended, (2, 3, 40))
    out = T.evaluate(trials, q, config.params)
    chex.assert_shape(out.rmse, (2, 3))
    # one trial by hand: lift_trial with that trial's key, intended lift and subject
    s1 = jax.tree.map(lambda a: a[1], trials.subjects)
    tr = T.lift_trial(trials.keys[1, 2], trials.intended[1, 2], s1, q, config.params)
    ref = jnp.sqrt(jnp.mean((tr.z1 - tr.z2) ** 2))
    chex.assert_trees_all_close(out.rmse[1, 2], ref, rtol=1e-6)
    # the whole traces of the same loops: any trial's is trace()'s, its outcome evaluate()'s
    runs = T.traces(trials, q, config.params)
    chex.assert_shape(runs.confidence, (2, 3, 40))
    one = T.trace(trials, q, config.params, subject=1, trial=2)
    chex.assert_trees_all_close(jax.tree.map(lambda a: a[1, 2], runs), one, rtol=1e-5, atol=1e-4)
    chex.assert_trees_all_close(T.outcome(runs), out, rtol=1e-6)
    summary = T.summarize(out)
    chex.assert_trees_all_close(summary.rmse, out.rmse.mean(1))
    chex.assert_trees_all_close(summary.mean, out.rmse.mean())
    # the human-human team follows the leader closely but not exactly
    hh = T.human_human(trials).rmse
    assert np.all(np.asarray(hh) > 0) and np.all(np.asarray(hh) < np.asarray(out.rmse) * 3)
    # the trials run as one batch: subject 1's trials alone give its row (its parameters)
    alone = jax.tree.map(lambda a: a[1:2], trials)
    chex.assert_trees_all_close(T.human_human(alone).rmse[0], hh[1], rtol=1e-6)


def test_sample_errors():
    with pytest.raises(ValueError, match="n_subjects"):
        T.sample(jax.random.PRNGKey(0), T.Config(), 6, 2, subjects="default")
    with pytest.raises(ValueError, match="phi"):
        T.sample(jax.random.PRNGKey(0), T.Config(phi=2.0), 2, 2)
    with pytest.raises(ValueError, match="subjects"):
        T.sample(jax.random.PRNGKey(0), T.Config(), 2, 2, subjects="thesis")


def test_confidence_drop():
    c = [1.0, 1.0, 0.9, 0.6, 0.4, 0.3, 0.6, 0.8]
    assert T.confidence_drop(c, 2) == (2, True)
    assert T.confidence_drop([1.0] * 5, 1) == (None, False)
    assert T.confidence_drop([1.0, 0.2, 0.1], 0) == (1, False)


def test_tune_lowers_the_smooth_loss(lift_setup):
    q = lift_setup[0]
    trials = T.sample(jax.random.PRNGKey(8), T.Config(n_steps=40), 2, 2)
    tuned, history = T.tune(trials, q, T.Config().params, steps=8, lr=0.1)
    assert len(history) == 8 and np.all(np.isfinite(history))
    assert history[-1] < history[0]  # Adam on (logit phi, log q, log r) descends
    assert 0 < float(tuned.phi) <= 1 and float(tuned.q) > 0 and float(tuned.r) > 0


def test_actuation_delay_oracle_and_speed_calibration(lift_setup):
    q, subjects, z = lift_setup
    s0 = jax.tree.map(lambda a: a[0], subjects)
    params = T.LiftParams(0.45, 1.0, 70.0)
    key = jax.random.PRNGKey(4)
    base = T.lift_trial(key, z[0], s0, q, params)
    late = T.lift_trial(key, z[0], s0, q, params, actuation_delay=2)
    # with an ideal arm the delayed robot's end is an earlier command: z2 at t + 2 in
    # the delayed trial equals the command the controller issued 2 periods before
    cmds = np.asarray(late.z2)
    assert np.allclose(cmds[:3], 0.0) and not np.allclose(cmds, np.asarray(base.z2))
    oracle = T.lift_trial(key, z[0], s0, q, params, oracle=True)
    rmse = lambda tr: float(np.sqrt(np.mean((np.asarray(tr.z1) - np.asarray(tr.z2)) ** 2)))  # noqa: E731
    assert rmse(oracle) < rmse(base)  # knowing the intended profile beats predicting it
    with pytest.raises(ValueError, match="actuation_delay"):
        T.lift_trial(key, z[0], s0, q, params, actuation_delay=-1)
    # speed calibration: bisection hits the target and the RMSE grows with the speed
    config = T.Config(n_steps=60)
    speed, level = T.calibrate_speed(jax.random.PRNGKey(5), config, 4.0, 2, 2)
    assert level == pytest.approx(4.0, rel=1e-3)
    slow = T.sample(jax.random.PRNGKey(5), config, 2, 2, subjects="default", speed=0.5 * speed)
    assert float(T.human_human(slow).rmse.mean()) < 4.0
    with pytest.raises(ValueError, match="outside"):
        T.calibrate_speed(jax.random.PRNGKey(5), config, 1e4, 2, 2)
    with pytest.raises(ValueError, match="speed"):
        T.sample(jax.random.PRNGKey(5), T.Config(speed=0.0), 2, 2)


def test_traced_switches_give_the_static_variants(lift_setup):
    """predict / actuation_delay / oracle / confidence kind as jit arguments: one
    compile, the same lifts."""
    q, subjects, z = lift_setup
    s0 = jax.tree.map(lambda a: a[0], subjects)
    params = T.LiftParams(0.45, 1.0, 70.0)
    key = jax.random.PRNGKey(4)
    traced = jax.jit(
        lambda p, d, o, c: (
            T.lift_trial(
                key, z[0], s0, q, params, predict=p, actuation_delay=d, oracle=o, max_delay=2,
                confidence_kind=c,
            ).z2
        )
    )  # fmt: skip
    variants = [(True, 0, False, False), (False, 0, False, False), (True, 2, False, False),
                (False, 1, False, False), (True, 0, True, False), (True, 0, False, True),
                (True, 1, False, True)]  # fmt: skip
    outs = []
    for predict, delay, oracle, predictive in variants:
        static = T.lift_trial(
            key, z[0], s0, q, params, predict=predict, actuation_delay=delay, oracle=oracle,
            confidence_kind="predictive" if predictive else "thesis",
        ).z2  # fmt: skip
        got = traced(*(jnp.asarray(x) for x in (predict, delay, oracle, predictive)))
        np.testing.assert_array_equal(np.asarray(got), np.asarray(static))
        outs.append(np.asarray(static))
    assert not np.array_equal(outs[0], outs[5])  # the confidence kind changes the lift
    assert traced._cache_size() == 1
    with pytest.raises(TypeError, match="confidence_kind must be"):
        T.lift_trial(key, z[0], s0, q, params, confidence_kind=jnp.asarray(1))
    with pytest.raises(ValueError, match="confidence_kind must be"):
        T.lift_trial(key, z[0], s0, q, params, confidence_kind="bayes")
    with pytest.raises(ValueError, match="max_delay"):
        jax.jit(lambda d: T.lift_trial(key, z[0], s0, q, params, actuation_delay=d).z2)(1)
    with pytest.raises(ValueError, match="actuation_delay"):
        T.lift_trial(key, z[0], s0, q, params, actuation_delay=3, max_delay=2)
