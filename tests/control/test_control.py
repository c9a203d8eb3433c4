"""Guided Q-learning (Algorithm 1) and the behaviour gain (4.10)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import control as C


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
