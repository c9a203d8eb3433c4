"""Simulated subjects reaching a grasp point on a table (thesis chapter 3).

The subject's left hand moves from a random start to the grasp point on the table
along a minimum-jerk path with a sideways bow (human reaches are curved), with a
subject-specific duration, curvature and tremor. Trajectories come in the world frame
and in the table's frame (eq. 3.2), for any table pose (position and yaw).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax.geometry import rotation_from_fixed_xyz, to_frame
from hrijax.sim.subjects._motion import bowed_path, minimum_jerk, random_params, smooth_noise

__all__ = [
    "GRASP_POINT",
    "ReachSubject",
    "ReachTrial",
    "default_reach_subjects",
    "random_reach_subjects",
    "reach",
    "table_pose",
]

# the grasp point in the table's frame (metres): the middle of the table's near edge
GRASP_POINT = np.array([-0.30, 0.0, 0.02])


class ReachSubject(NamedTuple):
    """Attributes:
    duration: fraction of the recording the reach takes (the rest: holding the grasp).
    curvature: peak sideways bow of the path, metres.
    start_spread: std of the random start position, metres.
    tremor: positional tremor std, metres.
    """

    duration: float
    curvature: float
    start_spread: float
    tremor: float


class ReachTrial(NamedTuple):
    """``world (T, 3)`` and ``table (T, 3)`` hand positions (metres), ``start (3,)``."""

    world: jax.Array
    table: jax.Array
    start: jax.Array


def default_reach_subjects() -> ReachSubject:
    """Five default subjects (stacked): steady, quick, curvy, wide starts, shaky."""
    return ReachSubject(
        duration=jnp.array([0.8, 0.6, 0.75, 0.85, 0.7]),
        curvature=jnp.array([0.03, 0.02, 0.08, 0.04, 0.05]),
        start_spread=jnp.array([0.05, 0.05, 0.06, 0.12, 0.07]),
        tremor=jnp.array([0.0005, 0.001, 0.0008, 0.0006, 0.002]),
    )


def random_reach_subjects(key, n: int) -> ReachSubject:
    """``n`` random subjects (stacked, leading axis ``n``)."""
    return ReachSubject(
        **random_params(
            key,
            n,
            {
                "duration": (0.55, 0.9),
                "curvature": (0.0, 0.1),
                "start_spread": (0.03, 0.12),
                "tremor": (0.0003, 0.002),
            },
        )
    )


def table_pose(position, yaw):
    """``(R (3, 3), p (3,))`` of a table at ``position`` (metres) turned by ``yaw`` (rad)."""
    zero = jnp.zeros_like(jnp.asarray(yaw, float))
    return rotation_from_fixed_xyz(jnp.stack([zero, zero, jnp.asarray(yaw, float)])), jnp.asarray(
        position, float
    )


def reach(
    key, subject: ReachSubject, R_table, p_table, *, n_steps: int = 100, rest=(0.0, 0.35, 1.0)
) -> ReachTrial:
    """One reach of the subject's left hand to the grasp point of a table.

    Args:
      key: ``jax.random`` key. subject: :class:`ReachSubject` (scalar fields).
      R_table, p_table: the table's world pose (see :func:`table_pose`).
      n_steps: samples. rest: the mean start position of the hand (world, metres).

    Returns:
      :class:`ReachTrial`.
    """
    k_start, k_side, k_tremor = jax.random.split(key, 3)
    goal = R_table @ jnp.asarray(GRASP_POINT) + p_table
    start = jnp.asarray(rest) + subject.start_spread * jax.random.normal(k_start, (3,))
    t = jnp.linspace(0.0, 1.0, n_steps)
    s = jnp.clip(t / subject.duration, 0.0, 1.0)
    bow = subject.curvature * jax.random.uniform(k_side, (), minval=0.5, maxval=1.5)
    path = bowed_path(start, goal, minimum_jerk(s), bow)
    path = path + smooth_noise(k_tremor, n_steps, 3, subject.tremor)
    return ReachTrial(path, to_frame(path, R_table, p_table), start)
