"""Simulated humans lifting one end of a table with the robot (thesis chapter 4).

A subject intends a height profile for their end of the table: rest, lift to a random
height, hold, lower (optionally with a pause mid-lift: the irregular trials of
Fig. 4.7). While lifting, their hand is coupled to the table: with compliance ``c``
it yields to the tilt the robot's end causes, ``z_h <- z_intended + c (z_r - z_h)``,
so the robot's motion feeds back into the human's. Heights in metres, one sample per
robot control period (100 ms).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hrijax.sim.subjects._motion import minimum_jerk, random_params, smooth_noise

__all__ = [
    "LiftSubject",
    "default_lift_subjects",
    "human_hand_step",
    "intended_lift",
    "random_lift_subjects",
]


class LiftSubject(NamedTuple):
    """Attributes:
    height_min, height_max: range of the random lift height, metres.
    lift_time: duration of the lift (and of the lowering), seconds.
    smoothness: 1 = minimum-jerk lift, 0 = constant velocity (abrupt).
    tremor: hand tremor std, metres.
    compliance: how much the hand yields to the table's tilt per step, in [0, 1).
    hesitation: length of the mid-lift pause of irregular trials, seconds.
    """

    height_min: float
    height_max: float
    lift_time: float
    smoothness: float
    tremor: float
    compliance: float
    hesitation: float


def default_lift_subjects() -> LiftSubject:
    """Five default subjects (stacked): calm, fast, abrupt, shaky, yielding."""
    return LiftSubject(
        height_min=jnp.array([0.15, 0.20, 0.15, 0.10, 0.15]),
        height_max=jnp.array([0.25, 0.35, 0.30, 0.25, 0.25]),
        lift_time=jnp.array([2.5, 1.5, 2.0, 2.5, 3.0]),
        smoothness=jnp.array([1.0, 0.8, 0.3, 0.9, 1.0]),
        tremor=jnp.array([0.001, 0.0015, 0.001, 0.003, 0.001]),
        compliance=jnp.array([0.1, 0.05, 0.1, 0.1, 0.3]),
        hesitation=jnp.array([1.0, 0.5, 1.0, 1.5, 2.0]),
    )


def random_lift_subjects(key, n: int) -> LiftSubject:
    """``n`` random subjects (stacked, leading axis ``n``)."""
    p = random_params(
        key,
        n,
        {
            "height_min": (0.1, 0.2),
            "height_span": (0.05, 0.15),
            "lift_time": (1.5, 3.0),
            "smoothness": (0.3, 1.0),
            "tremor": (0.0005, 0.003),
            "compliance": (0.0, 0.3),
            "hesitation": (0.5, 2.0),
        },
    )
    p["height_max"] = p["height_min"] + p.pop("height_span")
    return LiftSubject(**p)


def intended_lift(
    key, subject: LiftSubject, *, n_steps: int = 120, dt: float = 0.1, irregular: bool = False
):
    """The height ``(T,)`` the subject means to give their end (before coupling).

    Rest 1 s, lift over ``lift_time`` to a random height in
    ``[height_min, height_max]``, hold, lower over ``lift_time`` and rest until the end.
    ``irregular`` pauses for ``hesitation`` s halfway up (Fig. 4.7). Tremor included.
    """
    k_h, k_hold, k_tremor = jax.random.split(key, 3)
    height = jax.random.uniform(k_h, (), minval=subject.height_min, maxval=subject.height_max)
    t = jnp.arange(n_steps, dtype=jnp.result_type(float)) * dt
    total = n_steps * dt
    t_up = 1.0
    pause = subject.hesitation if irregular else 0.0
    hold = jax.random.uniform(k_hold, (), minval=0.25, maxval=0.4) * total
    t_down = t_up + subject.lift_time + pause + hold

    def profile(s):
        return subject.smoothness * minimum_jerk(s) + (1 - subject.smoothness) * jnp.clip(s, 0, 1)

    half = 0.5 * subject.lift_time
    s_up = jnp.where(
        t < t_up + half,
        (t - t_up) / subject.lift_time,
        jnp.where(t < t_up + half + pause, 0.5, (t - t_up - pause) / subject.lift_time),
    )
    up = height * profile(s_up)
    down = height * (1 - profile((t - t_down) / subject.lift_time))
    z = jnp.where(t < t_down, up, down)
    return z + smooth_noise(k_tremor, n_steps, 1, subject.tremor, window=3)[:, 0]


def human_hand_step(z_intended, z_human, z_robot, subject: LiftSubject):
    """The human's next hand height given the robot's end: yields to the tilt.

    ``z_next = z_intended + compliance * (z_robot - z_human)`` (metres).
    """
    return z_intended + subject.compliance * (z_robot - z_human)
