"""The reaching task (ch. 3) on small inputs: calibration, bias, GMR in the table frame, IK."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import geometry
from hrijax.sim import load_nao
from hrijax.sim.subjects import GRASP_POINT, default_reach_subjects
from hrijax.tasks import reaching as tg

SUBJECT0 = jax.tree.map(lambda a: a[:1], default_reach_subjects())


@pytest.fixture(scope="module")
def setup():
    config = dataclasses.replace(tg.Config(), n_steps=30, n_calib=12)
    nao = load_nao("v5")
    cal = tg.calibrate(jax.random.PRNGKey(0), config, nao)
    return config, nao, cal.H, cal.before_mm, cal.after_mm


def test_calibration_recovers_the_transform(setup):
    config, nao, H, before, after = setup
    assert float(before.mean()) > 500  # the frames differ by a metre and a turn
    assert float(after.max()) < 5 * 1e3 * config.position_noise
    R, p = tg.mocap_transform()  # H maps captured (mocap) points back to the robot frame
    x = jnp.array([[0.1, -0.1, 0.3], [0.2, 0.0, 0.4]])
    back = geometry.apply_homogeneous(H, geometry.from_frame(x, R, p))
    np.testing.assert_allclose(back, x, atol=3e-3)


def test_bias_is_the_marker_offset(setup):
    config, nao, H, _, _ = setup
    s0 = jax.tree.map(lambda a: a[0], SUBJECT0)
    bias = tg.estimate_bias(jax.random.PRNGKey(1), config, nao, H, s0)
    # the human's marker sits marker_offset above the fingers; the robot grasps precisely
    np.testing.assert_allclose(bias, np.asarray(config.marker_offset), atol=6e-3)


def test_demos_in_table_frame_end_at_the_grasp_point(setup):
    config = setup[0]
    trials = tg.sample(jax.random.PRNGKey(2), config, 1, 4, subjects=SUBJECT0)
    demos, world = trials.demos[0], trials.world[0]
    assert demos.shape == (4, config.n_steps, 3)
    end = np.asarray(demos[:, -1]) - np.asarray(config.marker_offset)
    np.testing.assert_allclose(end, np.tile(GRASP_POINT, (4, 1)), atol=8e-3)
    # different table poses in the world, the same task in the table frame
    assert np.ptp(np.asarray(world[:, -1]), axis=0).max() > 0.02


def test_reproduction_reaches_new_tables(setup):
    config, nao, H, _, _ = setup
    trials = tg.sample(jax.random.PRNGKey(3), config, 1, 4, subjects=SUBJECT0)
    tables = tg.new_tables(jax.random.PRNGKey(4), config, nao, 2)
    out = tg.evaluate(
        trials,
        jax.random.PRNGKey(0),
        3,
        config=config,
        bias=jnp.asarray(config.marker_offset),
        robot=(nao, H, tables),
    )
    assert np.all(np.asarray(out.final_distance) < config.success_radius)
    summary = tg.summarize(out, config.success_radius)
    np.testing.assert_allclose(summary.success, [100.0])
    # the GMR spread narrows towards the grasp point (the thesis' observation)
    assert float(summary.spread_mm[0, 2]) < float(summary.spread_mm[0, 0])
    # the executed path is the planned one reproduced by IK + MJX
    np.testing.assert_allclose(out.executed[..., -1, :], out.targets[..., -1, :], atol=0.01)
    # the same execution with the physics in C MuJoCo (float64): MJX's up to float32
    # rounding (the hand within 20 um over 30 periods), the plan the same program's
    c = tg.evaluate(
        trials, jax.random.PRNGKey(0), 3, config=config, bias=jnp.asarray(config.marker_offset),
        robot=(nao, H, tables), engine="mujoco",
    )  # fmt: skip
    assert c.executed.dtype == out.executed.dtype
    np.testing.assert_array_equal(c.targets, out.targets)
    np.testing.assert_allclose(c.executed, out.executed, atol=2e-5)
    with pytest.raises(ValueError, match="engine must be one of"):
        tg.evaluate(trials, jax.random.PRNGKey(0), 3, config=config, engine="warp")


def test_tp_plan_starts_at_the_hand_and_ends_at_the_grasp_point(setup):
    config = setup[0]
    trials = tg.sample(jax.random.PRNGKey(5), config, 1, 6, subjects=SUBJECT0)
    bias = jnp.asarray(config.marker_offset)
    demos = tg.retarget(config, trials.demos[0], bias)
    g = np.asarray(GRASP_POINT)
    np.testing.assert_allclose(demos[:, -1], np.tile(g, (6, 1)), atol=6e-3)  # retargeted
    tp = tg.fit_tp_task(jax.random.PRNGKey(0), config, trials.demos[0], 3, bias)
    start = demos[:, 0].mean(0) + jnp.array([0.02, -0.02, 0.01])  # a new start
    plan = np.asarray(tg.tp_plan(tp, start, config.n_steps))
    assert np.linalg.norm(plan[0] - np.asarray(start)) < 0.005
    assert np.linalg.norm(plan[-1] - g) < 0.006
    # the table-frame GMM starts where the demos did on average, not at the new start
    gmm, _, _ = tg.fit_task(jax.random.PRNGKey(0), config, demos, 3)
    from hrijax import gmm as G

    thesis = np.asarray(G.gmr(gmm, jnp.linspace(0, 1, config.n_steps), [0], [1, 2, 3]).mean)
    assert np.linalg.norm(thesis[0] - np.asarray(start)) > 0.02


def test_new_starts_on_the_nao(setup):
    config, nao, H, _, _ = setup
    s0 = jax.tree.map(lambda a: a[0], SUBJECT0)
    sit = tg.new_situations(jax.random.PRNGKey(6), config, nao, s0, 2)
    assert sit.start.shape == (2, 3) and sit.reference.shape == (2, config.n_steps, 3)
    assert sit.n_candidates >= 2
    np.testing.assert_allclose(sit.start, sit.reference[:, 0], atol=2e-3)  # reachable
    again = tg.new_situations(jax.random.PRNGKey(6), config, nao, s0, 2)
    np.testing.assert_array_equal(sit.q_start, again.q_start)  # deterministic
    trials = tg.sample(jax.random.PRNGKey(7), config, 1, 6, subjects=SUBJECT0)
    out = tg.compare_starts(
        jax.random.PRNGKey(0),
        config,
        trials.demos[0],
        3,
        jnp.asarray(config.marker_offset),
        nao,
        H,
        sit,
    )
    assert out.reach_error.shape == (2, 2) and out.executed.shape == (2, 2, config.n_steps, 3)
    assert np.all(np.asarray(out.reach_error) < config.success_radius)
    # both start at rest at the robot's hand; after the first period (the first sample)
    # the TP-GMM's is still there, the table-frame GMM's has left for its own start
    gap = np.linalg.norm(np.asarray(out.executed[:, :, 0] - sit.start[None]), axis=-1)
    assert np.all(gap[1] < 0.01) and np.all(gap[0] > gap[1])
    assert np.all(np.asarray(out.path_error[1]) < np.asarray(out.path_error[0]))
    c = tg.compare_starts(
        jax.random.PRNGKey(0), config, trials.demos[0], 3, jnp.asarray(config.marker_offset),
        nao, H, sit, engine="mujoco",
    )  # fmt: skip
    np.testing.assert_allclose(c.executed, out.executed, atol=2e-5)  # MJX's, float32 rounding
    np.testing.assert_allclose(c.reach_error, out.reach_error, atol=2e-5)
    with pytest.raises(ValueError, match="reachable by the Nao"):
        tg.new_situations(jax.random.PRNGKey(6), config, nao, s0, 2, start_tol=0.0)


def test_config_rejects_bad_values():
    from hrijax.runner.config import apply_overrides

    with pytest.raises(ValueError, match="robot_scale"):
        apply_overrides(tg.Config(), {"robot_scale": 2.0})
    with pytest.raises(ValueError, match="unknown config key"):
        apply_overrides(tg.Config(), {"n_tabels": 3})
