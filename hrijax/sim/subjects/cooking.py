"""Simulated cooks moving ingredients to bowls (thesis chapter 5, Fig. 5.6).

The kitchen: ingredient spots and bowls on a table (metres, table frame, z up).
Setup 1 spreads the bowls in different directions from the ingredient spot; setup 2
puts them in more similar directions (harder to tell apart early). A transfer is a hold of
``hold`` seconds at the ingredient (the pick), a curved minimum-jerk path to the bowl
with a subject-specific curvature and speed, and a hold at the bowl (the drop).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random
from hrijax.sim.subjects._motion import bowed_path, minimum_jerk, random_params, smooth_noise

__all__ = [
    "INGREDIENTS",
    "SETUPS",
    "CookSubject",
    "Transfer",
    "default_cook_subjects",
    "random_cook_subjects",
    "transfer",
]

INGREDIENTS = ("rice", "veg", "eggs", "noodles")


def _bowls(ranges, bearings_deg, z=0.05):
    """Bowls at ``ranges`` (m) and ``bearings`` (degrees, from +x) from the ingredient."""
    a = np.deg2rad(np.asarray(bearings_deg, float))
    r = np.asarray(ranges, float)
    return np.stack([r * np.cos(a), r * np.sin(a), np.full_like(r, z)], axis=1)


# Fig. 5.6 (metres, table frame, z up): one ingredient spot (the orange circle) at the
# origin and three bowls (the blue circles) "more than 250 mm" apart. Setup 1: the
# bowls' directions from the ingredient are "quite different" (bearings -40, 0, 40
# degrees, 400 mm away: 274 mm between neighbours). Setup 2: "the directional
# separation of the bowls is less" (bearings -20, 0, 20 degrees; the middle bowl at
# 650 mm, the outer two at 400 mm: 274 and 306 mm apart). The figure gives no
# numbers: these were fixed from the text before any run.
SETUPS = {
    1: {
        "bowls": _bowls([0.40, 0.40, 0.40], [-40.0, 0.0, 40.0]),
        "ingredients": np.array([[0.0, 0.0, 0.05]]),
    },
    2: {
        "bowls": _bowls([0.40, 0.65, 0.40], [-20.0, 0.0, 20.0]),
        "ingredients": np.array([[0.0, 0.0, 0.05]]),
    },
}


class CookSubject(NamedTuple):
    """Attributes:
    speed: average hand speed of a transfer, m/s.
    curvature: peak sideways bow as a fraction of the transfer length.
    lift: peak height of the hand above the straight line, metres.
    tremor: std, metres.
    """

    speed: float
    curvature: float
    lift: float
    tremor: float


class Transfer(NamedTuple):
    """``path (T, 3)`` hand positions (m) and ``moving (T,)`` bool, True while the hand
    travels: the first True sample is the pick, the step after the last is the drop."""

    path: jax.Array
    moving: jax.Array


def default_cook_subjects() -> CookSubject:
    """Five default subjects (stacked): neat, quick, curvy, high-arcing, shaky."""
    return CookSubject(
        speed=jnp.array([0.35, 0.55, 0.4, 0.35, 0.3]),
        curvature=jnp.array([0.05, 0.08, 0.2, 0.1, 0.1]),
        lift=jnp.array([0.08, 0.06, 0.08, 0.18, 0.1]),
        tremor=jnp.array([0.001, 0.0015, 0.001, 0.001, 0.004]),
    )


def random_cook_subjects(key, n: int) -> CookSubject:
    """``n`` random subjects (stacked, leading axis ``n``)."""
    return CookSubject(
        **random_params(
            key,
            n,
            {
                "speed": (0.25, 0.6),
                "curvature": (0.0, 0.2),
                "lift": (0.04, 0.2),
                "tremor": (0.0005, 0.004),
            },
        )
    )


def transfer(
    key,
    subject: CookSubject,
    start,
    goal,
    *,
    n_steps: int = 120,
    dt: float = 0.05,
    hold: float = 1.0,
) -> Transfer:
    """One pick-move-drop of an ingredient from ``start`` to a bowl at ``goal``.

    The hand holds ``hold`` s at the start (the pick), moves for ``distance / speed``
    seconds (times a random factor in [0.85, 1.15]) and then holds at the goal (the
    drop) until ``n_steps`` samples at ``dt`` s are filled.
    """
    start, goal = jnp.asarray(start, float), jnp.asarray(goal, float)
    k_side, k_time, k_tremor = _random.split(key, 3)
    dist = jnp.linalg.norm(goal - start)
    duration = dist / subject.speed * jax.random.uniform(k_time, (), minval=0.85, maxval=1.15)
    t = jnp.arange(n_steps, dtype=jnp.result_type(float)) * dt
    s = jnp.clip((t - hold) / duration, 0.0, 1.0)
    sign = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
    bow = sign * subject.curvature * dist
    path = bowed_path(start, goal, minimum_jerk(s), bow, subject.lift)
    path = path + smooth_noise(k_tremor, n_steps, 3, subject.tremor, window=5)
    moving = (s > 0) & (s < 1)
    return Transfer(path, moving)
