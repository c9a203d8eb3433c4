"""The MJX Nao against SoftBank's URDF and C MuJoCo; IK; servo tracking."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from hrijax.sim import kinematics as kin
from hrijax.sim.nao import load_nao
from hrijax.sim.rollout import (
    RolloutResult,
    _compiled_rollout,
    rollout,
    rollout_mujoco,
)

from .urdf_reference import URDF, urdf_path


@pytest.fixture(scope="module")
def nao():
    return load_nao("v5")


def test_joint_ranges_and_velocity_limits_equal_urdf(nao):
    urdf = URDF(urdf_path())
    for i, name in enumerate(nao.joint_names):
        j = urdf.joints[name]
        assert nao.lower[i] == pytest.approx(j["lower"], abs=1e-9), name
        assert nao.upper[i] == pytest.approx(j["upper"], abs=1e-9), name
        assert nao.velocity_limit[i] == pytest.approx(j["velocity"], abs=1e-9), name


def test_hand_positions_match_urdf_over_random_configurations(nao, x64):
    urdf = URDF(urdf_path())
    rng = np.random.default_rng(0)
    torso = np.asarray(nao.mj.body("torso").pos)
    Q = rng.uniform(nao.lower, nao.upper, size=(200, nao.mj.nq))
    fk = jax.jit(
        jax.vmap(
            lambda q: jnp.stack(
                [kin.forward_kinematics(nao, q, "LHand"), kin.forward_kinematics(nao, q, "RHand")]
            )
        )
    )
    ours = np.asarray(fk(jnp.asarray(Q))) - torso
    worst = 0.0
    for q, hands in zip(Q, ours, strict=True):
        qd = dict(zip(nao.joint_names, q, strict=True))
        for k, link in enumerate(("l_gripper", "r_gripper")):
            ref, _ = urdf.link_pose(link, qd)
            worst = max(worst, float(np.linalg.norm(hands[k] - ref)))
    # the brief asks for 1 mm; the model agrees to ~1e-8 m (float32 model arrays)
    assert worst < 1e-6


@pytest.mark.parametrize("chains", [("head", "left", "right"), ("right",)])
def test_site_poses_equal_c_mujoco_kinematics(chains, x64):
    """The chain kinematics against ``mj_kinematics``: every site, 20 configurations."""
    nao = load_nao("v5", chains=chains)
    m, d = nao.mj, mujoco.MjData(nao.mj)
    pose = jax.jit(lambda q: [kin.site_pose(nao, q, m.site(i).name) for i in range(m.nsite)])
    for q in np.random.default_rng(5).uniform(nao.lower, nao.upper, size=(20, m.nq)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for i, (p, R) in enumerate(pose(jnp.asarray(q))):
            np.testing.assert_allclose(np.asarray(p), d.site_xpos[i], atol=1e-12)
            np.testing.assert_allclose(np.asarray(R).ravel(), d.site_xmat[i], atol=1e-12)


def test_a_chain_with_a_free_joint_takes_mjx_kinematics():
    from types import SimpleNamespace

    xml = """<mujoco><worldbody><body><freejoint/><geom size="0.1"/>
      <body pos="0 0 0.2"><joint type="hinge"/><geom size="0.1"/><site name="tip"/></body>
      </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    assert kin._chain_joints(SimpleNamespace(mj=m), 0) is None
    nao = load_nao("v5")
    assert kin._chain_joints(nao, nao.site_id("RHand")) == list(nao.arm_indices("R"))


def test_jacobian_matches_finite_differences(nao, x64):
    q = jnp.asarray(np.random.default_rng(1).uniform(nao.lower, nao.upper))
    J = np.asarray(kin.site_jacobian(nao, q, "RHand"))
    eps = 1e-6
    for i in range(nao.mj.nq):
        dq = jnp.zeros_like(q).at[i].set(eps)
        fd = (kin.forward_kinematics(nao, q + dq) - kin.forward_kinematics(nao, q - dq)) / (2 * eps)
        np.testing.assert_allclose(J[:, i], np.asarray(fd), atol=1e-8)


def test_ik_reaches_reachable_targets_and_flags_unreachable(nao, x64):
    rng = np.random.default_rng(2)
    arm = nao.arm_indices("R")
    solve = jax.jit(lambda t, q0: kin.inverse_kinematics(nao, t, q0, tol=1e-4, max_iter=200))
    hits = 0
    for _ in range(10):
        q_true = np.zeros(nao.mj.nq)
        q_true[arm] = rng.uniform(nao.lower[arm] * 0.7, nao.upper[arm] * 0.7)
        target = kin.forward_kinematics(nao, jnp.asarray(q_true))
        res = solve(target, jnp.zeros(nao.mj.nq))
        q = np.asarray(res.q)[arm]
        assert np.all(q >= nao.lower[arm] - 1e-12) and np.all(q <= nao.upper[arm] + 1e-12)
        if bool(res.converged):
            hits += 1
            assert float(res.residual) < 1e-3
            err = np.linalg.norm(np.asarray(kin.forward_kinematics(nao, res.q) - target))
            assert err < 1e-3
    assert hits >= 9
    far = solve(jnp.array([1.0, -1.0, 1.0]), jnp.zeros(nao.mj.nq))
    assert not bool(far.converged) and float(far.residual) > 0.5


def _ik_error_apart(nao, target, q0, joints, damping=1e-2, tol=1e-4, max_iter=100, step=0.2):
    """The damped least-squares loop written plainly: the Jacobian and the error at the
    new iterate evaluated apart (kin._ik's formulation before it shared the pass)."""
    lo, hi = jnp.asarray(nao.lower[joints]), jnp.asarray(nao.upper[joints])

    def error(q):
        return target - kin.forward_kinematics(nao, q)

    def body(state):
        q, err, it = state
        J = jax.jacfwd(lambda qj: kin.forward_kinematics(nao, q.at[joints].set(qj)))(q[joints])
        dq = J.T @ jnp.linalg.solve(J @ J.T + damping**2 * jnp.eye(3, dtype=J.dtype), err)
        q = q.at[joints].set(jnp.clip(q[joints] + jnp.clip(dq, -step, step), lo, hi))
        return q, error(q), it + 1

    def cond(state):
        return (jnp.linalg.norm(state[1]) >= tol) & (state[2] < max_iter)

    q = q0.at[joints].set(jnp.clip(q0[joints], lo, hi))
    q, err, it = jax.lax.while_loop(cond, body, (q, error(q), jnp.asarray(0)))
    return q, jnp.linalg.norm(err), it


@pytest.mark.parametrize("max_iter", [0, 3, 100])
def test_ik_iterates_equal_the_loop_with_the_error_apart_bit_for_bit(nao, max_iter):
    arm = np.asarray(nao.arm_indices("R"))
    rng = np.random.default_rng(5)
    q_true = np.tile(nao.home, (40, 1))
    q_true[:, arm] = rng.uniform(nao.lower[arm], nao.upper[arm], (40, arm.size))
    targets = jax.vmap(kin.forward_kinematics, (None, 0))(nao, jnp.asarray(q_true, jnp.float32))
    targets = targets.at[20:].add(0.05 * jnp.asarray(rng.normal(size=(20, 3)), jnp.float32))
    home = jnp.asarray(nao.home, jnp.float32)
    ours = jax.jit(
        jax.vmap(lambda t: kin.inverse_kinematics(nao, t, home, joints=arm, max_iter=max_iter))
    )(targets)
    ref = jax.jit(jax.vmap(lambda t: _ik_error_apart(nao, t, home, arm, max_iter=max_iter)))(
        targets
    )
    for a, b in zip((ours.q, ours.residual, ours.iterations), ref, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert 0 < int(ours.converged.sum()) < 40 or max_iter < 100
    np.testing.assert_array_equal(np.asarray(ours.converged), np.asarray(ref[1] < 1e-4))


def test_mjx_rollout_matches_c_mujoco(x64):
    nao = load_nao("v5")  # model arrays in float64 under x64
    rng = np.random.default_rng(3)
    T, substeps = 8, 20
    arm = nao.arm_indices("R")
    q0 = np.zeros(nao.mj.nq)
    targets = np.zeros((T, nao.mj.nu))
    targets[:, arm] = rng.uniform(nao.lower[arm] * 0.5, nao.upper[arm] * 0.5, size=(T, 5))
    targets[3, arm[0]] = nao.upper[arm[0]] + 1.0  # clipped to the range by both
    sites = ("RHand", "RWrist_plate")
    res = rollout(nao, jnp.asarray(targets), q0=jnp.asarray(q0), substeps=substeps, sites=sites)
    ref = rollout_mujoco(nao, targets, q0=q0, substeps=substeps, sites=sites)
    for name in RolloutResult._fields:
        got, want = np.asarray(getattr(res, name)), getattr(ref, name)
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got, want, atol=1e-9, err_msg=name)
    with pytest.raises(ValueError, match="q_targets must have shape"):
        rollout_mujoco(nao, targets[:, :3])
    with pytest.raises(ValueError, match="finite"):
        rollout_mujoco(nao, np.full_like(targets, np.nan))
    with pytest.raises(ValueError, match="q0 must be finite"):
        rollout_mujoco(nao, targets, q0=np.zeros(3))
    with pytest.raises(TypeError, match="real"):
        rollout_mujoco(nao, targets.astype(complex))


def test_rollout_mujoco_batch_is_each_trial_on_any_threads(nao):
    rng = np.random.default_rng(4)
    batch, T = (2, 3), 5
    targets = nao.home + 0.05 * rng.standard_normal((*batch, T, nao.mj.nu)).cumsum(-2)
    q0 = nao.home + 0.1 * rng.standard_normal((*batch, nao.mj.nq))
    sites = ("RHand", "RWrist_plate")
    one = rollout_mujoco(nao, targets, q0=q0, substeps=3, sites=sites, n_threads=1)
    assert one.qpos.shape == (*batch, T, nao.mj.nq)
    assert one.site_rot.shape == (*batch, T, 2, 3, 3)
    two = rollout_mujoco(nao, targets, q0=q0, substeps=3, sites=sites, n_threads=2)
    for i, j in np.ndindex(*batch):
        alone = rollout_mujoco(nao, targets[i, j], q0=q0[i, j], substeps=3, sites=sites)
        for name in RolloutResult._fields:
            # the same numbers bit for bit: each trial from rest, zero warm start
            np.testing.assert_array_equal(getattr(one, name)[i, j], getattr(alone, name))
            np.testing.assert_array_equal(getattr(two, name)[i, j], getattr(alone, name))
    shared = rollout_mujoco(nao, targets, substeps=3)  # one q0 (home) for the batch
    np.testing.assert_array_equal(
        shared.qpos[1, 2], rollout_mujoco(nao, targets[1, 2], substeps=3).qpos
    )
    empty = rollout_mujoco(nao, targets[:0], substeps=3, sites=sites)  # no trials: empty fields
    assert empty.qpos.shape == (0, 3, T, nao.mj.nq) and empty.site_rot.shape == (0, 3, T, 2, 3, 3)
    with pytest.raises(ValueError, match="n_threads"):
        rollout_mujoco(nao, targets, n_threads=0)
    with pytest.raises(ValueError, match="q0 must be finite"):
        rollout_mujoco(nao, targets, q0=q0[0])


def test_step_period_mujoco_matches_mjx(x64):
    from hrijax.sim import servo_setpoints, step_period, step_period_mujoco
    from hrijax.sim._mjx import mjx, mjx_promotion

    nao = load_nao("v5")
    rng = np.random.default_rng(5)
    q0 = nao.home + 0.2 * rng.standard_normal(nao.mj.nq)
    cmd = jnp.asarray(q0 + 0.3 * rng.standard_normal(nao.mj.nq))
    u = servo_setpoints(nao, cmd[None], jnp.asarray(q0), 4)  # (4, nu)
    with mjx_promotion():
        d = mjx.make_data(nao.mjx).replace(qpos=jnp.asarray(q0), ctrl=jnp.asarray(q0))
        d1 = step_period(nao, d, u)
    step = jax.jit(lambda qp, qv, uu: step_period_mujoco(nao, qp, qv, uu, ("RHand", "LHand")))
    qpos, qvel, sites = step(jnp.asarray(q0), jnp.zeros(nao.mj.nv), u)
    np.testing.assert_allclose(qpos, d1.qpos, atol=1e-9)
    np.testing.assert_allclose(qvel, d1.qvel, atol=1e-9)
    ids = [nao.site_id("RHand"), nao.site_id("LHand")]
    np.testing.assert_allclose(sites, d1.site_xpos[np.array(ids)], atol=1e-9)
    # a vmap is one host call for the batch, each row its own period
    both = jax.vmap(step, (0, None, 0))(
        jnp.stack([jnp.asarray(q0), qpos]), jnp.zeros(nao.mj.nv), jnp.stack([u, u])
    )
    np.testing.assert_array_equal(both[0][0], qpos)
    with pytest.raises(ValueError, match="setpoints must have shape"):
        step_period_mujoco(nao, jnp.asarray(q0), jnp.zeros(nao.mj.nv), u[:, :3])


def test_servo_respects_velocity_limits_and_settles_a_2cm_step(nao):
    arm = nao.arm_indices("R")
    q0 = np.zeros(nao.mj.nq, np.float32)
    q0[arm] = [0.3, -0.3, 1.0, 0.8, 0.0]
    p0 = kin.forward_kinematics(nao, jnp.asarray(q0))
    # the joint step that moves the hand 2 cm down
    ik = kin.inverse_kinematics(nao, p0 - jnp.array([0.0, 0.0, 0.02]), jnp.asarray(q0))
    assert bool(ik.converged)
    targets = jnp.stack([jnp.asarray(q0)] + [ik.q] * 3)
    res = rollout(nao, targets, q0=jnp.asarray(q0), sites=("RHand",))
    hand_err = np.linalg.norm(np.asarray(res.site_pos[1, 0] - (p0 - jnp.array([0, 0, 0.02]))))
    assert hand_err < 2e-3  # within 10 % of the step after one 100 ms period
    # a large commanded jump is executed no faster than the velocity limits
    big = jnp.stack([jnp.asarray(q0), jnp.asarray(q0).at[arm[0]].add(1.5)])
    r = rollout(nao, big, q0=jnp.asarray(q0), substeps=20)
    assert float(r.qpos[1, arm[0]] - q0[arm[0]]) <= nao.velocity_limit[arm[0]] * 0.1 + 1e-3


def test_v32_shoulder_roll_and_upper_arm():
    old = load_nao("v3.2")
    i = old.joint_index("RShoulderRoll")
    assert old.lower[i] == pytest.approx(-np.pi / 2) and old.upper[i] == 0.0
    assert np.asarray(old.mj.body("RElbow").pos)[0] == pytest.approx(0.090)
    q = jnp.zeros(old.mj.nq)
    new = load_nao("v5")
    assert float(kin.forward_kinematics(old, q)[0]) < float(kin.forward_kinematics(new, q)[0])


def test_rollout_vmaps_over_trials(nao):
    targets = (
        jnp.zeros((3, 4, nao.mj.nu))
        .at[:, :, nao.joint_index("RShoulderPitch")]
        .set(jnp.linspace(0.0, 0.5, 3)[:, None])
    )
    q0 = jnp.zeros((3, nao.mj.nq)).at[:, 0].set(jnp.array([0.0, 0.1, -0.1]))
    one_by_one = jax.jit(jax.vmap(lambda t, q: rollout(nao, t, q0=q)))(targets, q0)
    out = one_by_one.site_pos
    assert out.shape == (3, 4, 1, 3)
    assert float(out[2, -1, 0, 2]) < float(out[0, -1, 0, 2])  # pitching down lowers the hand
    # a batch in one call (one batched simulation): the same numbers, any leading axes
    batched = rollout(nao, targets[None], q0=q0[None])
    for a, b in zip(one_by_one, batched, strict=True):
        assert b.shape == (1, *a.shape)
        np.testing.assert_allclose(np.asarray(b[0]), np.asarray(a), atol=1e-6)
    shared = rollout(nao, targets, q0=jnp.zeros(nao.mj.nq))  # one q0 for all
    for a, b in zip(one_by_one, shared, strict=True):  # trial 0 starts at zeros in both
        np.testing.assert_allclose(np.asarray(b[0]), np.asarray(a[0]), atol=1e-6)
    assert float(jnp.abs(shared.qpos[2, 0, 0] - one_by_one.qpos[2, 0, 0])) > 1e-3  # not trial 2
    with pytest.raises(ValueError, match="q0 must have shape"):
        rollout(nao, targets, q0=jnp.zeros((2, nao.mj.nq)))


def test_bad_inputs(nao):
    with pytest.raises(ValueError, match="version"):
        load_nao("v9")
    with pytest.raises(ValueError, match="unknown site"):
        kin.forward_kinematics(nao, jnp.zeros(nao.mj.nq), "nose")
    with pytest.raises(ValueError, match="q must have shape"):
        kin.forward_kinematics(nao, jnp.zeros(3))
    with pytest.raises(ValueError, match="q_targets must have shape"):
        rollout(nao, jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="q_targets must have shape"):
        rollout(nao, jnp.zeros(nao.mj.nu))
    with pytest.raises(ValueError, match="control_dt"):
        rollout(nao, jnp.zeros((4, nao.mj.nu)), control_dt=0.0123)


def test_joints_stay_in_range_under_in_range_commands(nao):
    # ranges are enforced on the commands (no MuJoCo limit constraints): check they hold
    rng = np.random.default_rng(4)
    T = 12
    targets = rng.uniform(nao.lower, nao.upper, size=(T, nao.mj.nu)).astype(np.float32)
    targets[::2] = np.where(rng.random((T // 2, nao.mj.nu)) < 0.5, nao.lower, nao.upper)
    programs = _compiled_rollout._cache_size()
    q = np.asarray(rollout(nao, jnp.asarray(targets)).qpos)
    tol = 0.01  # rad: the (near critically damped) servo's overshoot at a range end
    assert np.all(q >= nao.lower - tol) and np.all(q <= nao.upper + tol)
    out_of_range = rollout(nao, jnp.asarray(targets) + 5.0).qpos  # commands are clipped
    assert np.all(np.asarray(out_of_range) <= nao.upper + tol)
    # called on values, both calls ran one compiled program (op by op, each call
    # compiled its scan of MJX steps anew)
    assert _compiled_rollout._cache_size() == programs + 1


def test_single_chain_model_matches_the_full_one():
    import jax.numpy as jnp

    from hrijax.sim import forward_kinematics

    full = load_nao("v5")
    arm = load_nao("v5", chains=("right",))
    assert arm.mj.nq == 5 and arm.joint_names[0] == "RShoulderPitch"
    q = np.array(full.home)
    q[full.arm_indices("R")] = [0.3, -0.2, 0.5, 0.8, 0.1]
    a = forward_kinematics(full, jnp.asarray(q), "RHand")
    b = forward_kinematics(arm, jnp.asarray(q[full.arm_indices("R")]), "RHand")
    np.testing.assert_allclose(a, b, atol=1e-6)
    with pytest.raises(ValueError, match="chains"):
        load_nao("v5", chains=("tail",))
