"""Rollouts of joint-target sequences on the Nao in MJX (one trial; vmap for many).

The robot is commanded once per control period (100 ms in the thesis); between
commands the physics runs ``substeps`` MuJoCo steps. The servo setpoint moves towards
the command no faster than each joint's velocity limit (a rate limiter, as the
Nao's motion controller does), so commanded jumps respect the limits.
"""

from __future__ import annotations

import os
import threading
import weakref
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax._checks import is_concrete_tree
from hrijax.sim._mjx import mjx, mjx_promotion

__all__ = [
    "RolloutResult",
    "default_substeps",
    "rollout",
    "rollout_mujoco",
    "servo_setpoints",
    "step_period",
    "step_period_mujoco",
]


class RolloutResult(NamedTuple):
    """Samples at the end of every control period.

    Attributes:
      qpos: ``(T, nq)`` joint angles, rad.
      qvel: ``(T, nq)`` joint velocities, rad/s.
      site_pos: ``(T, n_sites, 3)`` world positions of the requested sites, metres.
      site_rot: ``(T, n_sites, 3, 3)`` world rotations of the requested sites.
    """

    qpos: jax.Array
    qvel: jax.Array
    site_pos: jax.Array
    site_rot: jax.Array


def default_substeps(nao, control_dt: float) -> int:
    """Physics steps per control period: ``round(control_dt / timestep)``."""
    n = int(round(control_dt / float(nao.mj.opt.timestep)))
    if n < 1 or abs(n * nao.mj.opt.timestep - control_dt) > 1e-9:
        raise ValueError(
            f"control_dt={control_dt} must be a positive multiple of the physics timestep "
            f"{nao.mj.opt.timestep}"
        )
    return n


def _check_substeps(nao, control_dt: float, substeps) -> int:
    """``substeps`` as an int >= 1 (None: ``control_dt / timestep``)."""
    substeps = default_substeps(nao, control_dt) if substeps is None else int(substeps)
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    return substeps


def servo_setpoints(nao, q_targets, ctrl0, substeps: int, speed_fraction=1.0):
    """Rate-limited servo setpoints for every physics step, ``(T * substeps, nu)``.

    Commands are clipped to the joint ranges (the model enforces the ranges this way,
    not by limit constraints); each step the setpoint moves towards the current command
    by at most ``speed_fraction * velocity_limit * timestep`` (``speed_fraction`` as
    NAOqi's ``fractionMaxSpeed``, may be traced). Depends only on the commands, so MJX
    and C MuJoCo can be driven by the very same setpoints.
    """
    dt = float(nao.mj.opt.timestep)
    vmax = jnp.asarray(nao.velocity_limit * dt, q_targets.dtype) * speed_fraction
    lo = jnp.asarray(nao.lower, q_targets.dtype)
    hi = jnp.asarray(nao.upper, q_targets.dtype)
    cmd = jnp.repeat(jnp.clip(q_targets, lo[None], hi[None]), substeps, axis=0)

    def step(u, c):
        u = u + jnp.clip(c - u, -vmax, vmax)
        return u, u

    _, u = lax.scan(step, ctrl0.astype(q_targets.dtype), cmd)
    return u


def step_period(nao, data, setpoints):
    """Advance MJX ``data`` by one control period: one ``mjx.step`` per row of
    ``setpoints (substeps, nu)`` (from :func:`servo_setpoints`). Returns the new data.

    A batch of ``B`` simulations (``data`` with a leading ``B`` axis on every field,
    ``setpoints (substeps, B, nu)``) steps as one vmapped ``mjx.step`` per substep.
    The one physics loop that :func:`rollout`, the table-lift arm and the MJX
    benchmark share.
    """
    step = lambda d, u: mjx.step(nao.mjx, d.replace(ctrl=u))  # noqa: E731
    if setpoints.ndim == 3:
        step = jax.vmap(step)

    def physics(d, u):
        return step(d, u), None

    data, _ = lax.scan(physics, data, setpoints)
    return data


def rollout(
    nao,
    q_targets,
    *,
    q0=None,
    control_dt: float = 0.1,
    substeps: int | None = None,
    sites=("RHand",),
) -> RolloutResult:
    """Play a ``(T, nu)`` sequence of joint commands (one per control period) in MJX.

    A batch, ``q_targets (..., T, nu)`` with ``q0 (..., nq)`` (or one ``(nq,)`` for
    all), runs as one simulation of the whole batch: a scan over time of a vmapped
    step. The same numbers as ``jax.vmap`` of single rollouts, and far cheaper to
    trace (vmap of a scan re-batches its body until the carry's batching settles, and
    MJX's step is large).

    Called on values it runs compiled, one program per Nao, shapes, substeps and
    sites (a second call of the same shapes compiles nothing); under ``jit``/``vmap``
    it is traced into the enclosing program.

    Args:
      nao: :class:`~hrijax.sim.nao.Nao`.
      q_targets: ``(..., T, nu)`` commanded joint angles, rad (actuators are in qpos
        order).
      q0: ``(..., nq)`` or ``(nq,)`` initial configuration at rest (default:
        ``nao.home``).
      control_dt: control period, seconds (thesis: 0.1).
      substeps: physics steps per period (default ``control_dt / timestep``).
      sites: names of the sites whose poses are recorded.

    Returns:
      :class:`RolloutResult` sampled at the end of each period, each field with the
      batch's leading axes.
    """
    q_targets = jnp.asarray(q_targets)
    nu, nq = nao.mj.nu, nao.mj.nq
    if q_targets.ndim < 2 or q_targets.shape[-1] != nu:
        raise ValueError(f"q_targets must have shape (..., T, {nu}), got {q_targets.shape}")
    substeps = _check_substeps(nao, control_dt, substeps)
    dtype = jnp.result_type(float)
    q_targets = q_targets.astype(dtype)
    q0 = jnp.asarray(nao.home if q0 is None else q0, dtype)
    batch = q_targets.shape[:-2]
    if q0.shape not in ((nq,), (*batch, nq)):
        raise ValueError(f"q0 must have shape ({nq},) or {(*batch, nq)}, got {q0.shape}")
    site_ids = tuple(nao.site_id(s) for s in sites)
    if is_concrete_tree((q_targets, q0, nao.mjx)):
        return _compiled_rollout(nao, q_targets, q0, substeps, site_ids)
    return _rollout(nao, q_targets, q0, substeps, site_ids)


def _rollout(nao, q_targets, q0, substeps: int, site_ids: tuple) -> RolloutResult:
    """:func:`rollout` after its checks (``q_targets`` and ``q0`` in the default float)."""
    nu, nq = nao.mj.nu, nao.mj.nq
    batch, T = q_targets.shape[:-2], q_targets.shape[-2]
    site_ids = np.array(site_ids)
    B = int(np.prod(batch))
    targets = q_targets.reshape(B, T, nu)
    starts = jnp.broadcast_to(q0, (*batch, nq)).reshape(B, nq)
    u = jax.vmap(lambda t, c: servo_setpoints(nao, t, c, substeps))(targets, starts)
    u = u.reshape(B, T, substeps, nu)

    def period(d, u_period):
        d = step_period(nao, d, u_period)
        pos, rot = d.site_xpos.take(site_ids, axis=-2), d.site_xmat.take(site_ids, axis=-3)
        out = (d.qpos, d.qvel, pos, rot.reshape(*pos.shape, 3))
        return d, out

    # MJX broadcasts implicitly; keep it working under a user's strict promotion setting
    with mjx_promotion():
        # at rest at q0: no mjx.forward first, each mjx.step begins with one (a step
        # reads only qpos, qvel, act, ctrl and time, the rest it recomputes)
        data = mjx.make_data(nao.mjx)
        if batch:  # time-major: (T, substeps, B, nu)
            data = jax.tree.map(lambda a: jnp.broadcast_to(a, (B, *a.shape)), data)
            data = data.replace(qpos=starts, ctrl=starts)
            _, out = lax.scan(period, data, u.transpose(1, 2, 0, 3))
            out = [jnp.moveaxis(x, 0, 1) for x in out]  # (B, T, ...)
        else:
            _, out = lax.scan(period, data.replace(qpos=starts[0], ctrl=starts[0]), u[0])
    qpos, qvel, pos, rot = (x.reshape(*batch, *x.shape[1 if batch else 0 :]) for x in out)
    return RolloutResult(qpos, qvel, pos, rot)


# a call on values (not under a trace) runs as one program, compiled once per Nao, shapes,
# substeps and sites: op by op, its scan of MJX steps compiled anew on every call (7.7-8.9
# s each on 2 cores, the Nao's 12 joints); under a trace :func:`_rollout` is traced
# inline, so the programs that call it are unchanged
_compiled_rollout = jax.jit(_rollout, static_argnums=(0, 3, 4))


def rollout_mujoco(
    nao,
    q_targets,
    *,
    q0=None,
    control_dt: float = 0.1,
    substeps: int | None = None,
    sites=("RHand",),
    n_threads: int | None = None,
) -> RolloutResult:
    """:func:`rollout` in C MuJoCo on the host, in float64 (NumPy out).

    The same servo (commands clipped to the ranges, the setpoint rate-limited at the
    joints' speed limits, as :func:`servo_setpoints`) and the same samples: the state
    after each period's last ``mj_step``, the sites as that step's forward pass left
    them (MJX's step does the same). A batch ``q_targets (..., T, nu)`` runs in
    ``mujoco.rollout`` on ``n_threads`` threads, each trial from rest with a zero
    solver warm start, so its numbers do not depend on the threads or on the rest of
    the batch (tested). Nothing to compile: the reaching task's 100 tables x 100
    periods x 20 steps run in about 1 s on 2 cores, where their MJX program took 8-10 s to
    trace and compile. MJX for gradients, accelerators and use inside ``jit``. Under
    float64 the two agree to 1e-9 rad (tested); MJX in float32 to float32 rounding.

    Args:
      nao: :class:`~hrijax.sim.nao.Nao`.
      q_targets: ``(..., T, nu)`` commands, rad.
      q0: ``(..., nq)`` or ``(nq,)`` start at rest (default ``nao.home``).
      control_dt, substeps, sites: as :func:`rollout`.
      n_threads: threads for the batch (default: the cores this process may use).

    Returns:
      :class:`RolloutResult` of NumPy arrays, each with the batch's leading axes.
    """
    if np.iscomplexobj(q_targets) or np.asarray(q_targets).dtype.kind not in "fiu":
        raise TypeError(f"q_targets must be a real array, got {np.asarray(q_targets).dtype}")
    q_targets = np.asarray(q_targets, np.float64)
    m = nao.mj
    if q_targets.ndim < 2 or q_targets.shape[-1] != m.nu:
        raise ValueError(f"q_targets must have shape (..., T, {m.nu}), got {q_targets.shape}")
    if not np.isfinite(q_targets).all():
        raise ValueError("q_targets must be finite")
    substeps = _check_substeps(nao, control_dt, substeps)
    batch, T = q_targets.shape[:-2], q_targets.shape[-2]
    q0 = np.asarray(nao.home if q0 is None else q0, np.float64)
    if q0.shape not in ((m.nq,), (*batch, m.nq)) or not np.isfinite(q0).all():
        raise ValueError(
            f"q0 must be finite of shape ({m.nq},) or {(*batch, m.nq)}, got {q0.shape}"
        )
    n_threads = _check_threads(n_threads)
    B = int(np.prod(batch))
    commands = np.clip(q_targets.reshape(B, T, m.nu), nao.lower, nao.upper)
    starts = np.broadcast_to(q0, (*batch, m.nq)).reshape(B, m.nq)
    site_ids = [nao.site_id(s) for s in sites]
    if B == 0:  # no trials: empty fields
        n = len(site_ids)
        shapes = ((m.nq,), (m.nv,), (n, 3), (n, 3, 3))
        return RolloutResult(*(np.empty((*batch, T, *shape)) for shape in shapes))
    sim = _host_sim(nao, n_threads)
    # trials per call: the states of every physics step stay under _STATE_DOUBLES
    chunk = max(1, _STATE_DOUBLES // ((T * substeps + 1) * sim.n_state))
    parts = [
        _rollout_chunk(sim, commands[i : i + chunk], starts[i : i + chunk], substeps, site_ids)
        for i in range(0, B, chunk)
    ]
    fields = (np.concatenate(f).reshape(*batch, *f[0].shape[1:]) for f in zip(*parts, strict=True))
    return RolloutResult(*fields)


_STATE_DOUBLES = 1 << 23  # 64 MB of float64 states per mujoco.rollout call


def _check_threads(n_threads) -> int:
    """``n_threads`` as an int >= 1 (None: the cores this process may use)."""
    if n_threads is None:
        affinity = getattr(os, "sched_getaffinity", None)
        return len(affinity(0)) if affinity else os.cpu_count() or 1
    if isinstance(n_threads, bool) or not isinstance(n_threads, (int, np.integer)) or n_threads < 1:
        raise ValueError(f"n_threads must be an int >= 1, got {n_threads!r}")
    return int(n_threads)


class _HostSim:
    """C MuJoCo trials on the host for ``nao``: :meth:`states` runs a batch in
    ``mujoco.rollout`` on ``n_threads`` threads; :meth:`sites` gives site poses."""

    def __init__(self, nao, n_threads: int):
        import mujoco
        from mujoco import rollout as mj_rollout

        self.nao = nao
        m = nao.mj
        self.datas = [mujoco.MjData(m) for _ in range(n_threads)]
        # its thread pool, kept for every call (one thread: the calling one)
        self.pool = mj_rollout.Rollout(nthread=n_threads if n_threads > 1 else 0)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.n_state = mujoco.mj_stateSize(m, full)
        self.rest = np.empty(self.n_state)
        mujoco.mj_getState(m, self.datas[0], self.rest, full)  # time 0, at rest
        # the full physics state is time, qpos, qvel, ... (mjtState's order)
        start = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self.qpos = slice(start, start + m.nq)
        self.qvel = slice(self.qpos.stop, self.qpos.stop + m.nv)

    def states(self, qpos, qvel, controls):
        """From ``qpos (B, nq)``, ``qvel (B, nv)`` (None: at rest), time 0 and a zero
        solver warm start, the ``controls (B, K, nu)``: every state ``(B, 1 + K,
        n_state)``, ``[:, 0]`` the start and ``[:, k]`` after ``k`` steps."""
        initial = np.tile(self.rest, (qpos.shape[0], 1))
        initial[:, self.qpos] = qpos
        if qvel is not None:
            initial[:, self.qvel] = qvel
        state, _ = self.pool.rollout(
            self.nao.mj,
            self.datas,
            initial,
            np.asarray(controls, np.float64),
            initial_warmstart=np.zeros((1, self.nao.mj.nv)),
        )
        return np.concatenate([initial[:, None], state], axis=1)

    def sites(self, qpos, site_ids, rotations: bool = True):
        """Poses of ``site_ids`` at configurations ``qpos (..., nq)``: ``(..., n, 3)``
        positions and ``(..., n, 3, 3)`` rotations (None unless ``rotations``), by
        ``mj_kinematics`` row by row (a lean loop: 5 us a row for the lift's arm)."""
        import mujoco

        m, d = self.nao.mj, self.datas[0]
        batch, ids = qpos.shape[:-1], np.asarray(site_ids)
        rows = qpos.reshape(-1, m.nq)
        pos = np.empty((len(rows), len(ids), 3))
        rot = np.empty((len(rows), len(ids), 9)) if rotations else None
        for r in range(len(rows)):
            d.qpos[:] = rows[r]
            mujoco.mj_kinematics(m, d)
            pos[r] = d.site_xpos[ids]
            if rotations:
                rot[r] = d.site_xmat[ids]
        pos = pos.reshape(*batch, len(ids), 3)
        return pos, None if rot is None else rot.reshape(*batch, len(ids), 3, 3)


def _rollout_chunk(sim: _HostSim, commands, starts, substeps: int, site_ids):
    """:func:`rollout_mujoco` of ``commands (B, T, nu)`` (clipped) from ``starts (B,
    nq)`` at rest: the :class:`RolloutResult` fields, NumPy."""
    n = substeps
    states = sim.states(starts, None, _host_setpoints(sim.nao, commands, starts, n))
    # period t ends after step (t + 1) n
    after, before = states[:, n::n], states[:, n - 1 : -1 : n]
    # the sites as the last step's forward pass left them: the kinematics of the
    # configuration before that step
    pos, rot = sim.sites(before[..., sim.qpos], site_ids)
    return after[..., sim.qpos], after[..., sim.qvel], pos, rot


_HOST_SIMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _host_sim(nao, n_threads: int) -> _HostSim:
    """One :class:`_HostSim` per Nao, thread count and calling thread (its MjData
    reused; callbacks on two devices may run at once)."""
    per_nao = _HOST_SIMS.setdefault(nao, {})
    key = (n_threads, threading.get_ident())
    if key not in per_nao:
        per_nao[key] = _HostSim(nao, n_threads)
    return per_nao[key]


def step_period_mujoco(nao, qpos, qvel, setpoints, sites=("RHand",)):
    """:func:`step_period` in C MuJoCo (float64) on the host, traceable: under
    ``jit`` it is a ``jax.pure_callback``, and under ``vmap`` one host call steps the
    whole batch (``mujoco.rollout`` on the cores this process may use).

    Args:
      nao: :class:`~hrijax.sim.nao.Nao`.
      qpos: ``(nq,)`` and qvel ``(nv,)``: the state at the period's start.
      setpoints: ``(substeps, nu)`` servo setpoints (:func:`servo_setpoints`).
      sites: names of the sites to report.

    Returns:
      ``(qpos, qvel, site_pos (n_sites, 3))`` at the period's end, in ``qpos``'s
      dtype; the sites as the last step's forward pass left them (as MJX's
      ``site_xpos`` after :func:`step_period`). Not differentiable (a callback): MJX's
      :func:`step_period` for gradients.
    """
    site_ids = [nao.site_id(s) for s in sites]
    m = nao.mj
    if setpoints.ndim != 2 or setpoints.shape[-1] != m.nu:
        raise ValueError(f"setpoints must have shape (substeps, {m.nu}), got {setpoints.shape}")
    dtype = jnp.result_type(qpos)
    n_site = len(site_ids)

    def host(qp, qv, u):
        qp, qv, u = (np.asarray(a, np.float64) for a in (qp, qv, u))
        batch = qp.shape[:-1]
        sim = _host_sim(nao, _check_threads(None))
        flat = sim.states(qp.reshape(-1, m.nq), qv.reshape(-1, m.nv), u.reshape(-1, *u.shape[-2:]))
        pos, _ = sim.sites(flat[:, -2, sim.qpos], site_ids, rotations=False)
        # one array back (each output of a callback costs a transfer)
        out = np.concatenate(
            [flat[:, -1, sim.qpos], flat[:, -1, sim.qvel], pos.reshape(-1, 3 * n_site)], 1
        )
        return out.astype(dtype).reshape(*batch, -1)

    shape = jax.ShapeDtypeStruct((m.nq + m.nv + 3 * n_site,), dtype)
    out = jax.pure_callback(host, shape, qpos, qvel, setpoints, vmap_method="broadcast_all")
    return out[: m.nq], out[m.nq : m.nq + m.nv], out[m.nq + m.nv :].reshape(n_site, 3)


def _host_setpoints(nao, commands, ctrl0, substeps: int):
    """:func:`servo_setpoints` in NumPy float64 for a batch: ``commands (B, T, nu)``
    (clipped), ``ctrl0 (B, nu)`` -> ``(B, T substeps, nu)``."""
    vmax = nao.velocity_limit * nao.mj.opt.timestep
    B, T, nu = commands.shape
    u = np.empty((B, T * substeps, nu))
    ctrl = np.array(ctrl0, np.float64)
    for k in range(T * substeps):
        ctrl = ctrl + np.clip(commands[:, k // substeps] - ctrl, -vmax, vmax)
        u[:, k] = ctrl
    return u
