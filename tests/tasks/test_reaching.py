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


def test_config_rejects_bad_values():
    from hrijax.runner.config import apply_overrides

    with pytest.raises(ValueError, match="robot_scale"):
        apply_overrides(tg.Config(), {"robot_scale": 2.0})
    with pytest.raises(ValueError, match="unknown config key"):
        apply_overrides(tg.Config(), {"n_tabels": 3})
