"""The robot-backend protocol, the safety layer every command passes, and replay.

A backend is anything with

* ``joint_names``: the joints it drives, NAOqi's names (``"RShoulderPitch"``, ...);
* ``period``: seconds per control period (the thesis: 0.1);
* ``read() -> (t, q, dq)``: time (s), joint angles (rad) and velocities (rad/s),
  ``q`` of shape ``(n,)`` (or ``(B, n)`` for a batched simulator);
* ``command(q_target, max_speed_fraction)``: send joint targets (rad) and return at
  the start of the next period; ``max_speed_fraction`` in (0, 1] as NAOqi's
  ``fractionMaxSpeed``;
* ``close()``.

:class:`~hrijax.robot.mjx.MjxBackend` (the simulated Nao) and
:class:`~hrijax.robot.naoqi.NaoqiBackend` (a real Nao over ``qi``) implement it.
Code that drives a robot wraps the backend in :class:`SafetyLayer`, which clamps every
command to the joint ranges and the velocity limits before the backend sees it, and
then runs unchanged on either (:func:`replay`).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

__all__ = ["Backend", "JointLimits", "Replay", "SafetyLayer", "joint_limits", "replay"]


@runtime_checkable
class Backend(Protocol):
    """What a robot backend provides (see the module docstring)."""

    joint_names: tuple[str, ...]
    period: float

    def read(self) -> tuple[float, np.ndarray, np.ndarray]: ...

    def command(self, q_target, max_speed_fraction: float = 1.0) -> None: ...

    def close(self) -> None: ...


class JointLimits(NamedTuple):
    """Per joint of a backend, in its ``joint_names`` order: ``lower``/``upper`` (rad)
    and ``velocity`` (rad/s)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray


def joint_limits(joint_names, nao=None, *, margin: float = 0.0) -> JointLimits:
    """The Nao's joint ranges and speed limits (SoftBank's tables, as the MJX model
    carries them) for ``joint_names``, each range shrunk by ``margin`` rad."""
    if nao is None:
        from hrijax.sim import load_nao

        nao = load_nao()
    if margin < 0:
        raise ValueError(f"margin must be >= 0 rad, got {margin}")
    idx = np.array([nao.joint_index(name) for name in joint_names])
    lower, upper = nao.lower[idx] + margin, nao.upper[idx] - margin
    if np.any(lower > upper):
        raise ValueError(f"margin {margin} rad leaves an empty range for some joint")
    return JointLimits(lower, upper, np.asarray(nao.velocity_limit)[idx])


class SafetyLayer:
    """A backend whose commands are made safe before they leave the process.

    Every command is checked (shape, finite) and clamped: into
    ``[lower, upper]``, and to at most ``max_speed_fraction * velocity * period`` rad
    from the previous command (the first from the angles read at start). The
    counters ``range_clamps`` and ``speed_clamps`` count the joint samples changed.
    ``sent`` keeps every command as the backend received it.

    Args:
      backend: any :class:`Backend`.
      limits: :class:`JointLimits` for ``backend.joint_names`` (default
        :func:`joint_limits` of the Nao v5 model).
      max_speed_fraction: the cap on any command's speed fraction, in (0, 1].
    """

    def __init__(self, backend, limits: JointLimits | None = None, *, max_speed_fraction=1.0):
        if not isinstance(backend, Backend):
            raise TypeError(f"backend must implement hrijax.robot.Backend, got {type(backend)}")
        self.backend = backend
        self.joint_names = tuple(backend.joint_names)
        self.period = float(backend.period)
        self.limits = joint_limits(self.joint_names) if limits is None else limits
        n = len(self.joint_names)
        if any(np.shape(a) != (n,) for a in self.limits):
            raise ValueError(f"limits must give ({n},) arrays for {self.joint_names}")
        self.max_speed_fraction = _fraction(max_speed_fraction, "max_speed_fraction")
        _, q, _ = backend.read()
        self._last = np.clip(np.asarray(q, np.float64), self.limits.lower, self.limits.upper)
        self.range_clamps = 0
        self.speed_clamps = 0
        self.sent: list[np.ndarray] = []

    def read(self):
        return self.backend.read()

    def safe(self, q_target, max_speed_fraction: float = 1.0) -> np.ndarray:
        """The command that :meth:`command` would send now (no state change)."""
        return self._clamp(q_target, max_speed_fraction)[0]

    def _clamp(self, q_target, max_speed_fraction):
        q = np.asarray(q_target, np.float64)
        if q.shape != self._last.shape:
            raise ValueError(
                f"q_target must have shape {self._last.shape} (joints {self.joint_names}), "
                f"got {q.shape}"
            )
        if not np.isfinite(q).all():
            raise ValueError("q_target contains NaN or inf; refusing to command the robot")
        fraction = min(_fraction(max_speed_fraction, "max_speed_fraction"), self.max_speed_fraction)
        in_range = np.clip(q, self.limits.lower, self.limits.upper)
        step = fraction * self.limits.velocity * self.period
        return np.clip(in_range, self._last - step, self._last + step), in_range, fraction

    def command(self, q_target, max_speed_fraction: float = 1.0) -> None:
        q, in_range, fraction = self._clamp(q_target, max_speed_fraction)
        self.range_clamps += int(np.sum(in_range != np.asarray(q_target, np.float64)))
        self.speed_clamps += int(np.sum(q != in_range))
        self.backend.command(q, fraction)
        self._last = q
        self.sent.append(q)

    def close(self) -> None:
        self.backend.close()


def _fraction(value, name: str) -> float:
    v = float(value)
    if not (0.0 < v <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return v


class Replay(NamedTuple):
    """A replayed joint trajectory: per period ``times (T,)`` s, ``commanded (T, n)``
    (after the safety layer), ``executed (T, n)`` (read back at the end of the period)
    rad; ``range_clamps``/``speed_clamps`` as :class:`SafetyLayer` counts them."""

    times: np.ndarray
    commanded: np.ndarray
    executed: np.ndarray
    range_clamps: int
    speed_clamps: int


def replay(robot: SafetyLayer, q_targets, *, max_speed_fraction: float = 1.0) -> Replay:
    """Send ``q_targets (T, n)`` one row per period through ``robot`` and read back.

    ``robot`` must be a :class:`SafetyLayer` (nothing reaches a robot unchecked); the
    same call drives the MJX Nao and a real one.
    """
    if not isinstance(robot, SafetyLayer):
        raise TypeError("replay needs a SafetyLayer(backend); wrap the backend first")
    q_targets = np.asarray(q_targets, np.float64)
    n = len(robot.joint_names)
    if q_targets.ndim < 2 or q_targets.shape[-1] != n or q_targets.shape[0] == 0:
        raise ValueError(f"q_targets must have shape (T >= 1, ..., {n}), got {q_targets.shape}")
    clamps0 = robot.range_clamps, robot.speed_clamps
    times, commanded, executed = [], [], []
    for row in q_targets:
        robot.command(row, max_speed_fraction)
        t, q, _ = robot.read()
        times.append(t)
        commanded.append(robot.sent[-1])
        executed.append(np.asarray(q, np.float64))
    return Replay(
        np.asarray(times, np.float64),
        np.stack(commanded),
        np.stack(executed),
        robot.range_clamps - clamps0[0],
        robot.speed_clamps - clamps0[1],
    )
