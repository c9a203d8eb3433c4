"""Reaching, table-lift and cooking subjects."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax.geometry import from_frame
from hrijax.sim import subjects as sj


def pick(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


def test_reach_ends_at_the_grasp_point_for_any_table_pose():
    subs = sj.default_reach_subjects()
    for i, (pos, yaw) in enumerate([((0.6, 0.0, 0.75), 0.0), ((0.5, 0.4, 0.7), 0.8)]):
        R, p = sj.table_pose(jnp.asarray(pos), yaw)
        trial = sj.reach(jax.random.PRNGKey(i), pick(subs, i), R, p)
        np.testing.assert_allclose(np.asarray(trial.table[-1]), sj.GRASP_POINT, atol=0.01)
        np.testing.assert_allclose(
            np.asarray(from_frame(trial.table, R, p)), np.asarray(trial.world), atol=1e-5
        )
        assert float(jnp.linalg.norm(trial.world[0] - trial.start)) < 0.01


def test_reach_vmaps_over_subjects_and_tables():
    subs = sj.random_reach_subjects(jax.random.PRNGKey(0), 4)
    R, p = jax.vmap(sj.table_pose)(
        jnp.tile(jnp.array([[0.6, 0.0, 0.7]]), (4, 1)), jnp.linspace(-0.5, 0.5, 4)
    )
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    out = jax.jit(jax.vmap(lambda k, s, r, q: sj.reach(k, s, r, q).table))(keys, subs, R, p)
    assert out.shape == (4, 100, 3)


def test_intended_lift_profile_and_irregular_pause():
    s = pick(sj.default_lift_subjects(), 0)
    z = np.asarray(sj.intended_lift(jax.random.PRNGKey(0), s))
    assert abs(z[:8]).max() < 0.01  # rests first
    assert 0.14 < z.max() < 0.26  # lifts into the subject's range
    assert abs(z[-5:]).max() < 0.01  # lowers at the end
    zi = np.asarray(sj.intended_lift(jax.random.PRNGKey(0), s, irregular=True))
    v = np.abs(np.diff(zi))
    mid = (zi > 0.3 * zi.max()) & (zi < 0.7 * zi.max())
    assert (v[mid[1:]] < 0.003).sum() >= 5  # pauses halfway up for about a second


def test_human_yields_to_the_robot():
    s = pick(sj.default_lift_subjects(), 4)
    z = sj.human_hand_step(0.1, 0.1, 0.2, s)
    assert float(z) == pytest.approx(0.1 + float(s.compliance) * 0.1)


@pytest.mark.parametrize("setup", [1, 2])
def test_transfer_holds_moves_and_arrives(setup):
    kitchen = sj.SETUPS[setup]
    s = pick(sj.default_cook_subjects(), 0)
    start, goal = kitchen["ingredients"][0], kitchen["bowls"][2]
    tr = sj.transfer(jax.random.PRNGKey(0), s, start, goal)
    path = np.asarray(tr.path)
    moving = np.asarray(tr.moving)
    assert not moving[:20].any()  # 1 s hold at the pick (dt = 0.05)
    assert moving.any() and not moving[-1]
    np.testing.assert_allclose(path[-1], goal, atol=0.01)
    np.testing.assert_allclose(path[0], start, atol=0.01)


def test_setups_bowls_far_apart():
    for setup in (1, 2):
        b = sj.SETUPS[setup]["bowls"]
        d = np.linalg.norm(b[:, None] - b[None], axis=-1)[np.triu_indices(3, 1)]
        assert 0.25 < d.min() < 0.30  # Fig. 5.6: bowls "more than 250 mm" apart
        assert sj.SETUPS[setup]["ingredients"].shape == (1, 3)  # one ingredient spot

    # setup 2: the bowls lie in more similar directions from the ingredients
    def spread(setup):
        b = sj.SETUPS[setup]["bowls"] - sj.SETUPS[setup]["ingredients"].mean(0)
        ang = np.arctan2(b[:, 1], b[:, 0])
        return np.ptp(ang)

    assert spread(2) < spread(1)
