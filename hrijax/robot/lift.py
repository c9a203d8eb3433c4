"""The table-lift controller (thesis 4.4-4.5) on any robot backend."""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from hrijax.robot.backend import SafetyLayer

__all__ = ["Lift", "drive_lift"]


class Lift(NamedTuple):
    """Per period ``(T,)``: ``times`` (s), the observed human height ``z1_obs``, the
    robot's hand height ``z2`` read back before the command, the commanded ``target``
    and the ``confidence``; heights in mm above the rest height."""

    times: np.ndarray
    z1_obs: np.ndarray
    z2: np.ndarray
    target: np.ndarray
    confidence: np.ndarray


def drive_lift(
    robot: SafetyLayer,
    controller,
    arm,
    observe_human,
    n_steps: int,
    *,
    max_speed_fraction: float = 1.0,
) -> Lift:
    """Run ``controller`` (:func:`hrijax.tasks.lift_loop.lift_controller`) on ``robot``.

    Every period: the human's height ``observe_human(t)`` (mm, e.g. from a mocap
    stream; NaN for a lost frame), the robot's hand height from its sensed shoulder
    pitch (the table of ``arm``, :func:`~hrijax.tasks.lift_loop.lift_arm`), one
    controller step, and the commanded height sent as a right shoulder pitch with
    the arm's other joints at ``arm.q_rest``: unchanged on the MJX Nao and a real one.
    """
    from hrijax.tasks.lift_loop import arm_height, height_pitch

    if not isinstance(robot, SafetyLayer):
        raise TypeError("drive_lift needs a SafetyLayer(backend); wrap the backend first")
    if "RShoulderPitch" not in robot.joint_names:
        raise ValueError(f"the robot must drive RShoulderPitch, drives {robot.joint_names}")
    if int(n_steps) < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    nao = arm.nao
    pitch = robot.joint_names.index("RShoulderPitch")
    hold = np.asarray(arm.q_rest, np.float64)[[nao.joint_index(n) for n in robot.joint_names]]
    step = jax.jit(controller.step)
    t, _, _ = robot.read()
    state = controller.init(float(observe_human(t)))
    rows = []
    for _ in range(int(n_steps)):
        t, q, _ = robot.read()
        z2 = float(arm_height(arm, q[pitch]))
        z1 = float(observe_human(t))
        state, c = step(state, z1, z2)
        target = hold.copy()
        target[pitch] = float(height_pitch(arm, c.target))
        robot.command(target, max_speed_fraction)
        rows.append((t, z1, z2, float(c.target), float(c.confidence)))
    return Lift(*(np.asarray(col) for col in zip(*rows, strict=True)))
