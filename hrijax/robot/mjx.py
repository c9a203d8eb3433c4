"""The simulated Nao as a robot backend (MJX; batched over ``B`` robots)."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from hrijax.sim import default_substeps, load_nao, servo_setpoints, step_period
from hrijax.sim._mjx import mjx, mjx_promotion

__all__ = ["RIGHT_ARM", "MjxBackend"]

#: the right arm's joints, NAOqi names (the default of both backends)
RIGHT_ARM = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw")


@partial(jax.jit, static_argnums=2)
def _rest_data(model, q0, batch: int):
    """``batch`` copies of MJX data at rest at ``q0 (nq,)``: one small program per model
    structure and batch, its arrays committed to the device as :class:`MjxBackend`'s
    step returns them (uncommitted start data compiled the step a second time, 5 s on
    2 cores). No ``mjx.forward``: every ``mjx.step`` begins with one (it reads only
    qpos, qvel, act, ctrl and time), as :func:`hrijax.sim.rollout` starts; op by op
    the forward pass took 21 s."""
    with mjx_promotion():
        d = mjx.make_data(model).replace(qpos=q0, ctrl=q0)
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), d)


@partial(jax.jit, static_argnums=(0, 1, 2))
def _advance(nao, substeps: int, idx: tuple, data, target, fraction):
    """One control period of every robot: ``(data, q (B, n), dq (B, n))`` at the joints
    ``idx``. One program per Nao, period and driven joints, shared by every backend of
    them (a new backend on the same Nao compiles nothing)."""

    def one(d, q):
        u = servo_setpoints(nao, q[None], d.ctrl, substeps, fraction)
        with mjx_promotion():
            return step_period(nao, d, u)

    data = jax.vmap(one)(data, target)
    idx = jnp.asarray(idx)
    return data, data.qpos[:, idx], data.qvel[:, idx]


class MjxBackend:
    """``B`` simulated Nao robots in MJX behind the :class:`~hrijax.robot.Backend` protocol.

    ``command`` advances the physics by one period: the servo setpoints move towards
    the targets no faster than ``max_speed_fraction`` x the joint speed limits (as
    NAOqi's ``setAngles`` does), the joints not in ``joint_names`` hold their start
    angles. One compiled call per period: one program per Nao, period and driven joints,
    shared by every backend of them.

    Args:
      nao: a loaded :class:`~hrijax.sim.Nao` (default ``load_nao()``, v5).
      joint_names: the driven joints (default :data:`RIGHT_ARM`).
      period: seconds per command (a multiple of the physics step).
      batch: None for one robot (``q`` of shape ``(n,)``) or ``B`` robots (``(B, n)``).
      q0: ``(nq,)`` start configuration (default ``nao.home``).
    """

    def __init__(self, nao=None, *, joint_names=RIGHT_ARM, period=0.1, batch=None, q0=None):
        self.nao = load_nao() if nao is None else nao
        self.joint_names = tuple(joint_names)
        self._idx = np.array([self.nao.joint_index(name) for name in self.joint_names])
        self.period = float(period)
        self._substeps = default_substeps(self.nao, self.period)
        if batch is not None and int(batch) < 1:
            raise ValueError(f"batch must be None or >= 1, got {batch}")
        self.batch = batch
        dtype = jnp.result_type(float)
        q0 = np.asarray(self.nao.home if q0 is None else q0, np.float64)
        if q0.shape != (self.nao.mj.nq,):
            raise ValueError(f"q0 must have shape ({self.nao.mj.nq},), got {q0.shape}")
        B = 1 if batch is None else int(batch)
        self._data = _rest_data(self.nao.mjx, jnp.asarray(q0, dtype), B)
        self._target = np.tile(q0, (B, 1))
        self._steps = 0
        idx = tuple(int(i) for i in self._idx)
        self._advance = partial(_advance, self.nao, self._substeps, idx)
        self._q = np.asarray(self._data.qpos)[:, self._idx]
        self._dq = np.asarray(self._data.qvel)[:, self._idx]

    def _out(self, a):
        return a[0] if self.batch is None else a

    def read(self):
        """``(t, q, dq)``: simulated seconds, rad, rad/s (``(n,)`` or ``(B, n)``)."""
        return self._steps * self.period, self._out(self._q.copy()), self._out(self._dq.copy())

    def command(self, q_target, max_speed_fraction: float = 1.0) -> None:
        q = np.asarray(q_target, np.float64)
        shape = (len(self.joint_names),) if self.batch is None else (self.batch, len(self._idx))
        if q.shape != shape:
            raise ValueError(f"q_target must have shape {shape}, got {q.shape}")
        self._target[:, self._idx] = q.reshape(-1, len(self._idx))
        dtype = jnp.result_type(float)
        self._data, q_now, dq_now = self._advance(
            self._data, jnp.asarray(self._target, dtype), jnp.asarray(max_speed_fraction, dtype)
        )
        self._q, self._dq = np.asarray(q_now, np.float64), np.asarray(dq_now, np.float64)
        self._steps += 1

    def close(self) -> None:
        pass
