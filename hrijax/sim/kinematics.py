"""Forward kinematics, Jacobians and inverse kinematics of the Nao in MJX.

All functions take ONE configuration ``q`` ``(nq,)`` (radians) and return metres in
the world frame; batch with ``jax.vmap``. ``nao`` is a :class:`~hrijax.sim.nao.Nao`
(static: close over it or pass it outside ``jit``).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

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


@partial(jax.jit, static_argnums=(0, 2))
def _site_pose(nao, q, i):
    # jitted: called eagerly, MJX's kinematics dispatched (and compiled) ~100 small ops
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
    """
    target = jnp.asarray(target)
    if target.shape != (3,):
        raise ValueError(f"target must have shape (3,), got {target.shape}")
    q0 = _check_q(nao, q0)
    if joints is None:
        joints = nao.arm_indices("L" if site.startswith("L") else "R")
    joints = np.asarray(joints)
    lo, hi = jnp.asarray(nao.lower[joints]), jnp.asarray(nao.upper[joints])

    def error(q):
        return target - forward_kinematics(nao, q, site)

    def cond(state):
        q, err, it = state
        return (jnp.linalg.norm(err) >= tol) & (it < max_iter)

    def body(state):
        q, err, it = state
        J = site_jacobian(nao, q, site)[:, joints]
        JJt = J @ J.T + damping**2 * jnp.eye(3, dtype=J.dtype)
        dq = J.T @ jnp.linalg.solve(JJt, err)
        dq = jnp.clip(dq, -max_step, max_step)
        q = q.at[joints].set(jnp.clip(q[joints] + dq, lo, hi))
        return q, error(q), it + 1

    q_start = q0.at[joints].set(jnp.clip(q0[joints], lo, hi))
    q, err, it = lax.while_loop(cond, body, (q_start, error(q_start), jnp.asarray(0)))
    res = jnp.linalg.norm(err)
    return IKResult(q, res, res < tol, it)
