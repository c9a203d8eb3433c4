"""The chapter 3 pipeline on small inputs: calibration, bias, GMR in the table frame, IK."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import task_gmr as tg
from hrijax import geometry
from hrijax.runner.config import apply_overrides
from hrijax.sim import load_nao
from hrijax.sim.subjects import GRASP_POINT


@pytest.fixture(scope="module")
def setup():
    config = dataclasses.replace(tg.Config(), n_steps=30, n_tables=2, n_calib=12, n_demos=4)
    nao = load_nao("v5")
    H, cap, internal, before, after = tg.calibration(config, nao, jax.random.PRNGKey(0))
    return config, nao, H, before, after


def test_calibration_recovers_the_transform(setup):
    config, nao, H, before, after = setup
    assert float(before.mean()) > 500  # the frames differ by a metre and a turn
    assert float(after.max()) < 5 * 1e3 * config.position_noise
    R, p = tg._mocap_transform()  # H maps captured (mocap) points back to the robot frame
    x = jnp.array([[0.1, -0.1, 0.3], [0.2, 0.0, 0.4]])
    back = geometry.apply_homogeneous(H, geometry.from_frame(x, R, p))
    np.testing.assert_allclose(back, x, atol=3e-3)


def test_bias_is_the_marker_offset(setup):
    config, nao, H, _, _ = setup
    bias = tg.estimate_bias(config, nao, H, jax.random.PRNGKey(1))
    # the human's marker sits marker_offset above the fingers; the robot grasps precisely
    np.testing.assert_allclose(bias, np.asarray(config.marker_offset), atol=6e-3)


def test_demos_in_table_frame_end_at_the_grasp_point(setup):
    config = setup[0]
    demos, world = tg.demonstrations(config, jax.random.PRNGKey(2))
    assert demos.shape == (config.n_demos, config.n_steps, 3)
    end = np.asarray(demos[:, -1]) - np.asarray(config.marker_offset)
    np.testing.assert_allclose(end, np.tile(GRASP_POINT, (config.n_demos, 1)), atol=8e-3)
    # different table poses in the world, the same task in the table frame
    assert np.ptp(np.asarray(world[:, -1]), axis=0).max() > 0.02


def test_reproduction_reaches_new_tables(setup):
    config, nao, H, _, _ = setup
    demos, _ = tg.demonstrations(config, jax.random.PRNGKey(3))
    demos = geometry.mirror(demos, axis=1) - jnp.asarray(config.marker_offset)[None, None]
    gmm, _, _ = tg.fit_task(
        dataclasses.replace(config, n_components=3), jax.random.PRNGKey(0), demos
    )
    t = jnp.linspace(0.0, 1.0, config.n_steps)
    res = jax.numpy.asarray(tg.G.gmr(gmm, t, [0], [1, 2, 3]).mean)
    g = jnp.asarray(GRASP_POINT)[None]
    path = g + config.robot_scale * (res - g)
    tables = tg.new_tables(config, nao, jax.random.PRNGKey(4))
    executed, _ = tg.reproduce(config, nao, H, path, tables)
    final = np.linalg.norm(np.asarray(executed[:, -1] - tables[2]), axis=1)
    assert np.all(final < config.success_radius)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="robot_scale"):
        apply_overrides(tg.Config(), {"robot_scale": 2.0})
    with pytest.raises(ValueError, match="unknown config key"):
        apply_overrides(tg.Config(), {"n_tabels": 3})
