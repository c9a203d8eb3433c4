"""Forward kinematics, Jacobians and inverse kinematics of the Nao in MJX.

All functions take ONE configuration ``q`` ``(nq,)`` (radians) and return metres in
the world frame; batch with ``jax.vmap``. ``nao`` is a :class:`~hrijax.sim.nao.Nao`
(static: close over it or pass it outside ``jit``).

A site's pose is computed along its kinematic chain only (the bodies from the world
to the site's body), from the model's body and joint tables, as MuJoCo's
``mj_kinematics`` composes them (body offset, then each hinge about its anchor, each
slide along its axis). It equals ``mjx.kinematics`` to float rounding (tested against
C MuJoCo) and is far smaller: one IK program compiles in about a tenth of the time,
and its Jacobian has one column per chain joint, not one per ``nq``. A chain with a
ball or free joint falls back to ``mjx.kinematics``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import lax

from hrijax._checks import is_concrete_tree
from hrijax.sim._mjx import mjx, mjx_promotion

__all__ = ["IKResult", "forward_kinematics", "inverse_kinematics", "site_jacobian", "site_pose"]


def _site_id(nao, site):
    return nao.site_id(site) if isinstance(site, str) else int(site)


def _check_q(nao, q):
    q = jnp.asarray(q)
    if q.shape != (nao.mj.nq,):
        raise ValueError(f"q must have shape ({nao.mj.nq},) (one configuration), got {q.shape}")
    return q


def _kinematics(nao, q):
    # MJX broadcasts implicitly; keep it working under a user's strict promotion setting
    with mjx_promotion():
        data = mjx.make_data(nao.mjx).replace(qpos=q.astype(jnp.result_type(float)))
        return mjx.kinematics(nao.mjx, data)


_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


def _chain(nao, site_id: int):
    """Body ids from the world's first child to the body of site ``site_id``."""
    m, body, ids = nao.mj, int(nao.mj.site_bodyid[site_id]), []
    while body != 0:
        ids.append(body)
        body = int(m.body_parentid[body])
    return ids[::-1]


def _chain_joints(nao, site_id: int):
    """qpos indices of the chain's joints (hinges and slides), root first; None if the
    chain holds a ball or free joint (or a mocap body)."""
    m, out = nao.mj, []
    for b in _chain(nao, site_id):
        if m.body_mocapid[b] >= 0:
            return None
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if int(m.jnt_type[j]) not in (_HINGE, _SLIDE):
                return None
            out.append(int(m.jnt_qposadr[j]))
    return out


def _quat_matrix(quat) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, np.float64))
    return out.reshape(3, 3)


def _axis_rotation(axis: np.ndarray, angle):
    """Rotation matrix ``(3, 3)`` by ``angle`` (traced) about the unit ``axis``
    (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    c, s = jnp.cos(angle), jnp.sin(angle)
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _chain_pose(nao, q, site_id: int):
    """World ``(position (3,), rotation (3, 3))`` of a site along its chain, as
    ``mj_kinematics``: ``p += R body_pos; R = R body_rot``, then per hinge ``R = R
    rot(axis, q - qpos0)`` about the anchor ``jnt_pos``, per slide ``p += R axis (q -
    qpos0)``; finally the site's offset."""
    m, dt = nao.mj, q.dtype
    R, p = jnp.eye(3, dtype=dt), jnp.zeros(3, dt)
    for b in _chain(nao, site_id):
        p = p + R @ m.body_pos[b].astype(dt)
        R = R @ _quat_matrix(m.body_quat[b]).astype(dt)
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            adr, offset = m.jnt_qposadr[j], m.jnt_pos[j].astype(dt)
            angle = q[adr] - m.qpos0[adr].astype(dt)
            if int(m.jnt_type[j]) == _SLIDE:
                p = p + (R @ m.jnt_axis[j].astype(dt)) * angle
            else:  # hinge: rotate about the anchor p + R offset
                anchor = p + R @ offset
                R = R @ _axis_rotation(m.jnt_axis[j], angle).astype(dt)
                p = anchor - R @ offset
    return p + R @ m.site_pos[site_id].astype(dt), R @ _quat_matrix(m.site_quat[site_id]).astype(dt)


@partial(jax.jit, static_argnums=(0, 2))
def _site_pose(nao, q, i):
    # jitted: called eagerly, one dispatch instead of a few dozen small ops
    if _chain_joints(nao, i) is not None:
        return _chain_pose(nao, q, i)
    d = _kinematics(nao, q)
    return d.site_xpos[i], d.site_xmat[i].reshape(3, 3)


def forward_kinematics(nao, q, site: str = "RHand") -> jax.Array:
    """World position ``(3,)`` of ``site`` at configuration ``q`` ``(nq,)``."""
    q = _check_q(nao, q)
    return _site_pose(nao, q, _site_id(nao, site))[0]


def site_pose(nao, q, site: str = "RHand"):
    """World ``(position (3,), rotation (3, 3))`` of ``site`` at ``q``."""
    q = _check_q(nao, q)
    return _site_pose(nao, q, _site_id(nao, site))


def site_jacobian(nao, q, site: str = "RHand") -> jax.Array:
    """``(3, nq)`` positional Jacobian of ``site`` (by forward-mode autodiff)."""
    return jax.jacfwd(lambda qq: forward_kinematics(nao, qq, site))(_check_q(nao, q))


class IKResult(NamedTuple):
    """Attributes:
    q: ``(nq,)`` solution (within the joint ranges).
    residual: ``()`` final position error, metres.
    converged: ``()`` bool, residual below ``tol``.
    iterations: ``()`` int, iterations used.
    """

    q: jax.Array
    residual: jax.Array
    converged: jax.Array
    iterations: jax.Array


def inverse_kinematics(
    nao,
    target,
    q0,
    *,
    site: str = "RHand",
    joints=None,
    damping: float = 1e-2,
    tol: float = 1e-4,
    max_iter: int = 100,
    max_step: float = 0.2,
) -> IKResult:
    """Damped least-squares IK for a site position, within the joint ranges.

    ``dq = J^T (J J^T + damping^2 I)^-1 e`` on the chosen joints, each step clipped to
    ``max_step`` rad and the result to the joint ranges; stops (inside a
    ``lax.while_loop``) when ``|e| < tol`` or after ``max_iter`` iterations. An
    unreachable target ends with ``converged = False`` and the closest reached point.

    Args:
      nao: the model. target: ``(3,)`` world position, metres. q0: ``(nq,)`` start.
      site: the end-effector site. joints: qpos indices allowed to move (default: the
        right arm's five joints for ``"RHand"``, the left arm's for ``"LHand"``).
      damping, tol (metres), max_iter, max_step (rad): solver settings.

    Called on values (Python numbers for the settings) it runs compiled, one program
    per Nao, site, joints and settings; under ``jit``/``vmap`` it is traced into the
    enclosing program.
    """
    target = jnp.asarray(target)
    if target.shape != (3,):
        raise ValueError(f"target must have shape (3,), got {target.shape}")
    q0 = _check_q(nao, q0)
    if joints is None:
        joints = nao.arm_indices("L" if site.startswith("L") else "R")
    settings = (site, tuple(int(j) for j in np.asarray(joints)), damping, tol, max_iter, max_step)
    numbers = all(isinstance(v, int | float) for v in (damping, tol, max_iter, max_step))
    if numbers and is_concrete_tree((target, q0)):
        return _compiled_ik(nao, target, q0, *settings)
    return _ik(nao, target, q0, *settings)


def _ik(nao, target, q0, site, joints, damping, tol, max_iter, max_step) -> IKResult:
    """:func:`inverse_kinematics` after its checks (``joints`` a tuple).

    One chain evaluation an iteration: the Jacobian's forward-mode pass over the moving
    joints gives the hand's position as its primal, so the error at ``q`` comes with
    the Jacobian at ``q`` (the step is taken only while the error is above ``tol`` and
    fewer than ``max_iter`` steps were taken). The same iterates bit for bit as a loop
    that evaluates the error apart (tested), at about three quarters of the compile
    and 60 % of the run time (a vmapped program of 1000 targets: 4.1 -> 3.1 s, 515 ->
    299 ms)."""
    joints = np.asarray(joints)
    lo, hi = jnp.asarray(nao.lower[joints]), jnp.asarray(nao.upper[joints])

    def hand(q, qj):
        p = forward_kinematics(nao, q.at[joints].set(qj), site)
        return p, p

    def body(state):
        q, _, it, _ = state
        # (3, len(joints)): forward mode over the moving joints only; p: the hand at q
        J, p = jax.jacfwd(partial(hand, q), has_aux=True)(q[joints])
        err = target - p
        stop = ~(jnp.linalg.norm(err) >= tol) | (it >= max_iter)  # NaN stops, as before
        JJt = J @ J.T + damping**2 * jnp.eye(3, dtype=J.dtype)
        dq = jnp.clip(J.T @ jnp.linalg.solve(JJt, err), -max_step, max_step)
        stepped = q.at[joints].set(jnp.clip(q[joints] + dq, lo, hi))
        return jnp.where(stop, q, stepped), err, jnp.where(stop, it, it + 1), stop

    q_start = q0.at[joints].set(jnp.clip(q0[joints], lo, hi))
    err0 = jnp.zeros(3, jnp.result_type(target, q_start))
    init = (q_start, err0, jnp.asarray(0), jnp.asarray(False))
    q, err, it, _ = lax.while_loop(lambda state: ~state[3], body, init)
    res = jnp.linalg.norm(err)
    return IKResult(q, res, res < tol, it)


# a call on values runs as one program compiled once per Nao, site, joints and settings
# (op by op, its while loop compiled anew on every call: 1.2-1.7 s each on 2 cores);
# under a trace :func:`_ik` is traced inline, so the programs that call it are unchanged
_compiled_ik = jax.jit(_ik, static_argnums=(0, *range(3, 9)))
