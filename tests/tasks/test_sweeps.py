"""Sweeps are one line: vmap over a method's parameter equals the per-value loop exactly,
and the vmapped evaluation is traced once."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import control as C
from hrijax.tasks import cooking, table_lift


def test_threshold_sweep_equals_loop_and_traces_once():
    config = cooking.Config(n_steps=60)
    trials = cooking.sample(jax.random.PRNGKey(1), config, 2, 4, setup=2)
    thresholds = jnp.linspace(0.02, 0.3, 6)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def sweep(th):
        return jax.vmap(lambda d: cooking.evaluate(trials, d_thresh=d))(th)

    def same(a, b):
        """Decisions bit-identical; lead times (a division) to the last float32 ulp."""
        decisions = ("step", "bowl", "correct", "wrong")
        chex.assert_trees_all_equal(*(tuple(getattr(x, f) for f in decisions) for x in (a, b)))
        chex.assert_trees_all_close((a.lead, a.lead_pct), (b.lead, b.lead_pct), rtol=1e-6)

    swept = sweep(thresholds)
    sweep(thresholds + 0.01)  # new values, same shapes: no retrace
    one = jax.jit(lambda d: cooking.evaluate(trials, d_thresh=d))
    for k, d in enumerate(thresholds):
        same(jax.tree.map(lambda a, k=k: a[k], swept), one(d))
    # the vector form (line fits shared) gives the same outcomes
    vec = cooking.evaluate(trials, d_thresh=thresholds)
    same(swept, jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0), vec))
    summary = jax.vmap(cooking.summarize)(swept)
    chex.assert_shape(summary.mean.correct, (6,))
    m = summary.mean
    np.testing.assert_allclose(np.asarray(m.correct + m.none + m.wrong), 100.0, rtol=1e-5)
    assert np.ptp(np.asarray(m.correct)) > 0  # the threshold changes the outcomes


def test_phi_sweep_equals_loop_and_traces_once():
    config = table_lift.Config(n_steps=40)
    trials = table_lift.sample(jax.random.PRNGKey(2), config, 2, 2)
    q = C.guided_q_learning(jax.random.PRNGKey(0), C.TableLiftEnv(), 200).q
    phis = jnp.array([0.1, 0.45, 0.9])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def sweep(ph):
        return jax.vmap(
            lambda p: table_lift.evaluate(trials, q, table_lift.LiftParams(p, config.q, config.r))
        )(ph)

    swept = sweep(phis)
    sweep(phis * 0.9)
    one = jax.jit(lambda p: table_lift.evaluate(trials, q, table_lift.LiftParams(p, 1.0, 70.0)))
    for k, p in enumerate(phis):
        chex.assert_trees_all_close(jax.tree.map(lambda a, k=k: a[k], swept), one(p), rtol=1e-6)
    assert not np.allclose(np.asarray(swept.rmse[0]), np.asarray(swept.rmse[2]))  # phi matters


@pytest.mark.slow
def test_mjx_arm_phi_sweep_equals_loop():
    """The same sweep through the Nao's arm in MJX (the experiment's Fig. 4.6 sweep)."""
    from hrijax.sim import load_nao

    config = table_lift.Config(n_steps=30)
    trials = table_lift.sample(jax.random.PRNGKey(3), config, 2, 2, subjects="default")
    q = C.guided_q_learning(jax.random.PRNGKey(0), C.TableLiftEnv(), 200).q
    arm = table_lift.lift_arm(load_nao("v5", chains=("right",)))

    def run(p):
        return table_lift.evaluate(trials, q, table_lift.LiftParams(p, 1.0, 70.0), arm=arm)

    phis = jnp.array([0.2, 0.9])
    swept = jax.jit(jax.vmap(run))(phis)
    one = jax.jit(run)
    for k, p in enumerate(phis):
        chex.assert_trees_all_close(jax.tree.map(lambda a, k=k: a[k], swept), one(p), rtol=1e-5)
