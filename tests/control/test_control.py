"""Guided Q-learning (Algorithm 1), the behaviour gain (4.10) and the closed-loop lift."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import control as C
from hrijax.sim.subjects import default_lift_subjects, intended_lift


def test_env_states_and_reward():
    env = C.TableLiftEnv()
    assert env.n_states == 5 and env.n_actions == 5
    np.testing.assert_array_equal(
        env.state(jnp.array([-50.0, -20.0, 0.0, 20.0, 50.0])), np.arange(5)
    )
    nxt, r = env.transition(jnp.asarray(-25.0), 1)  # +1 x 20 mm
    assert float(nxt) == pytest.approx(-5.0) and float(r) == pytest.approx(20.0)  # eq. 4.11
    np.testing.assert_array_equal(env.optimal_policy(), [0, 1, 2, 3, 4])
    with pytest.raises(ValueError, match="edges"):
        C.TableLiftEnv(edges=(1.0, 0.0))


def test_guided_visits_follow_algorithm_1():
    env = C.TableLiftEnv()
    res = C.guided_q_learning(jax.random.PRNGKey(0), env, 150)
    states, actions = np.asarray(res.states), np.asarray(res.actions)
    counts = np.zeros((5, 5), int)
    for s, a in zip(states, actions, strict=True):
        assert counts[s, a] == counts[s].min()  # always a least-visited action
        counts[s, a] += 1
    np.testing.assert_array_equal(counts, res.visits)
    assert counts.sum() == 150


def test_guided_converges_faster_than_epsilon_greedy():
    env = C.TableLiftEnv()
    keys = jax.random.split(jax.random.PRNGKey(1), 10)
    g = jax.vmap(lambda k: C.guided_q_learning(k, env, 200))(keys)
    e = jax.vmap(lambda k: C.epsilon_greedy_q_learning(k, env, 200))(keys)
    opt = env.optimal_policy()
    it_g = np.asarray(C.convergence_iteration(g.greedy, opt))
    it_e = np.asarray(C.convergence_iteration(e.greedy, opt))
    assert np.all(it_g > 0)  # every seed settles on the optimal policy
    assert np.median(it_g) < np.median(np.where(it_e > 0, it_e, 10**6))


def test_convergence_iteration():
    opt = np.array([0, 1])
    greedy = jnp.array([[1, 1], [0, 1], [0, 0], [0, 1], [0, 1]])
    assert int(C.convergence_iteration(greedy, opt)) == 4
    assert int(C.convergence_iteration(greedy[:3], opt)) == -1


def test_mix_actions():
    np.testing.assert_allclose(C.mix_actions(0.25, 40.0, 0.0), 10.0)
    np.testing.assert_allclose(C.mix_actions(jnp.array([0.0, 1.0]), 5.0, -5.0), [-5.0, 5.0])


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
    params = C.LiftParams(0.45, 1.0, 70.0)
    keys = jax.random.split(jax.random.PRNGKey(3), 5)

    def rmse(predict):
        f = jax.jit(jax.vmap(lambda k, zz, s: C.lift_trial(k, zz, s, q, params, predict=predict)))
        tr = f(keys, z, subjects)
        assert tr.z1.shape == (5, 60)
        return np.sqrt(np.mean((np.asarray(tr.z1) - np.asarray(tr.z2)) ** 2, 1))

    without, with_ = rmse(False), rmse(True)
    assert np.all(np.isfinite(with_)) and np.mean(with_) < np.mean(without)
    with pytest.raises(ValueError, match="phi"):
        C.lift_trial(
            keys[0], z[0], jax.tree.map(lambda a: a[0], subjects), q, C.LiftParams(0.0, 1.0, 70.0)
        )


def test_gradient_wrt_phi_matches_finite_differences(x64, lift_setup):
    q, subjects, z = lift_setup
    s = jax.tree.map(lambda a: a[1], subjects)
    zz = jnp.asarray(z[1], jnp.float64)

    def loss(phi):
        tr = C.lift_trial(jax.random.PRNGKey(4), zz, s, q, C.LiftParams(phi, 1.0, 70.0), relax=5.0)
        return jnp.sqrt(jnp.mean((tr.z1 - tr.z2) ** 2))

    g = jax.grad(loss)(0.45)
    h = 1e-5
    fd = (loss(0.45 + h) - loss(0.45 - h)) / (2 * h)
    assert np.isfinite(g)
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-8)


def test_mjx_arm_tracks_commands():
    from hrijax.sim import load_nao

    arm = C.lift_arm(load_nao("v5"))
    assert arm.height_grid[-1] > 350  # mm of lift range
    env = C.TableLiftEnv()
    q = C.guided_q_learning(jax.random.PRNGKey(0), env, 200).q
    s = jax.tree.map(lambda a: a[0], default_lift_subjects())
    zi = 1e3 * intended_lift(jax.random.PRNGKey(5), s, n_steps=50)
    tr = jax.jit(lambda k: C.lift_trial(k, zi, s, q, C.LiftParams(0.45, 1.0, 70.0), arm=arm))(
        jax.random.PRNGKey(6)
    )
    err = np.abs(np.asarray(tr.z1) - np.asarray(tr.z2))
    assert np.isfinite(err).all() and np.sqrt(np.mean(err**2)) < 30.0
