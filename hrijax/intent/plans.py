"""Plan inference for cooperative cooking (thesis 5.3.3-5.4, Figs. 5.4/5.5).

A *menu* maps dish names to sets of ingredients (5.4: FR = {rice, veg, eggs},
FN = {noodles, veg}, SP = {noodles, eggs}). An *order* is a list of dishes; a *plan*
assigns every ordered dish to a distinct bowl (Fig. 5.4). Plans are boolean arrays
``(P, n_bowls, n_ingredients)``: ``plan[p, b, i]`` says that plan ``p`` puts
ingredient ``i`` in bowl ``b``. Observed bowl contents prune the plans that do not
contain them; an *imperative action* is an ingredient of the robot's that every
remaining plan puts in a bowl and that is not there yet. Enumeration runs in Python
(static); pruning and the imperative actions are jit-able array code.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

__all__ = [
    "MENU",
    "PlanSet",
    "contents_array",
    "enumerate_plans",
    "imperative_actions",
    "prune_plans",
]

INGREDIENT_NAMES = ("rice", "veg", "eggs", "noodles")
MENU = {
    "FR": ("rice", "veg", "eggs"),  # fried rice
    "FN": ("noodles", "veg"),  # fried noodles
    "SP": ("noodles", "eggs"),  # (the thesis' third dish)
}


class PlanSet(NamedTuple):
    """``plans (P, B, I)`` bool; ``assignment (P, n_dishes)`` bowl of each ordered dish;
    ``dishes`` and ``ingredients`` name the axes."""

    plans: np.ndarray
    assignment: np.ndarray
    dishes: tuple[str, ...]
    ingredients: tuple[str, ...]


def enumerate_plans(order, n_bowls: int, *, menu=None, ingredients=None) -> PlanSet:
    """All assignments of the ordered dishes to distinct bowls (order of dishes free).

    Raises ``ValueError`` for an empty order, an unknown dish or ingredient, or more
    dishes than bowls (the order cannot be served).
    """
    menu = MENU if menu is None else menu
    order = tuple(order)
    if not order:
        raise ValueError("order must name at least one dish")
    unknown = [d for d in order if d not in menu]
    if unknown:
        raise ValueError(f"unknown dish(es) {unknown} in order; the menu has {sorted(menu)}")
    if ingredients is None:
        ingredients = tuple(dict.fromkeys(i for d in menu.values() for i in d))
        ingredients = tuple(sorted(ingredients, key=lambda i: (INGREDIENT_NAMES + (i,)).index(i)))
    ingredients = tuple(ingredients)
    for d in order:
        bad = [i for i in menu[d] if i not in ingredients]
        if bad:
            raise ValueError(f"dish {d!r} uses unknown ingredient(s) {bad}; known: {ingredients}")
    if not isinstance(n_bowls, int | np.integer) or n_bowls < 1:
        raise ValueError(f"n_bowls must be a positive integer, got {n_bowls!r}")
    if len(order) > n_bowls:
        raise ValueError(
            f"an order of {len(order)} dishes cannot be served in {n_bowls} bowls "
            "(each dish needs its own bowl)"
        )
    recipe = np.array([[i in menu[d] for i in ingredients] for d in order])  # (D, I)
    assignment = np.array(list(itertools.permutations(range(n_bowls), len(order))))
    plans = np.zeros((len(assignment), n_bowls, len(ingredients)), bool)
    for p, bowls in enumerate(assignment):
        plans[p, bowls] = recipe
    return PlanSet(plans, assignment, order, ingredients)


def contents_array(contents: dict, n_bowls: int, ingredients) -> np.ndarray:
    """``{bowl: [ingredient names]}`` -> ``(B, I)`` bool (unknown names raise)."""
    out = np.zeros((n_bowls, len(ingredients)), bool)
    for b, items in contents.items():
        if not 0 <= b < n_bowls:
            raise ValueError(f"bowl index {b} out of range 0..{n_bowls - 1}")
        for i in items:
            if i not in ingredients:
                raise ValueError(f"unknown ingredient {i!r}; known: {tuple(ingredients)}")
            out[b, list(ingredients).index(i)] = True
    return out


def prune_plans(plans, bowl_contents, valid=None):
    """``(P,)`` bool: plans consistent with ``bowl_contents (B, I)`` (everything in a
    bowl belongs to that plan's dish for the bowl), and ``valid`` if given."""
    plans = jnp.asarray(plans)
    contents = jnp.asarray(bowl_contents)
    ok = jnp.all(~contents[None] | plans, axis=(1, 2))
    return ok if valid is None else ok & jnp.asarray(valid)


def imperative_actions(plans, valid, bowl_contents, robot_ingredients):
    """``(B, I)`` bool: robot ingredients every valid plan puts in the bowl, not there yet.

    Args:
      plans: ``(P, B, I)``. valid: ``(P,)`` (e.g. from :func:`prune_plans`).
      bowl_contents: ``(B, I)``. robot_ingredients: ``(I,)`` bool, what the robot handles.
    """
    plans, valid = jnp.asarray(plans), jnp.asarray(valid)
    every = jnp.all(plans | ~valid[:, None, None], axis=0) & jnp.any(valid)
    return every & ~jnp.asarray(bowl_contents) & jnp.asarray(robot_ingredients)[None]
