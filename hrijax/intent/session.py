"""A cooperative cooking session, one human transfer at a time (thesis 5.4, Figs. 5.4/5.5).

The robot keeps the bowls' contents and the plans still consistent with them. When
the human picks an ingredient, the bowl predictor may name its bowl before the drop;
the robot then acts on the plans that remain *if the prediction is right*, and takes
every imperative action (an ingredient of its own that all those plans put in one
bowl). :func:`session_step` is that update as a pure, jit-able function; a session
is a loop (or ``lax.scan``) over it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hrijax.intent.plans import imperative_actions, prune_plans

__all__ = ["SessionState", "SessionStep", "session_start", "session_step"]


class SessionState(NamedTuple):
    """``contents (B, I)`` bool: what the bowls hold; ``valid (P,)`` bool: the plans
    consistent with every observed drop."""

    contents: jax.Array
    valid: jax.Array


class SessionStep(NamedTuple):
    """What one transfer did: ``predicted_valid (P,)``: the plans left if the
    prediction is right (``valid`` before the drop when no prediction was made);
    ``actions (B, I)``: the robot's imperative actions, now in the bowls."""

    predicted_valid: jax.Array
    actions: jax.Array


def session_start(plans) -> SessionState:
    """Empty bowls, every plan valid, for ``plans (P, B, I)``."""
    plans = jnp.asarray(plans)
    return SessionState(jnp.zeros(plans.shape[1:], bool), jnp.ones(plans.shape[0], bool))


def session_step(plans, state: SessionState, ingredient, predicted_bowl, dropped_bowl, robot):
    """One human transfer: predict, prune, act, observe the drop.

    Args:
      plans: ``(P, B, I)`` bool (:func:`~hrijax.intent.enumerate_plans`).
      state: :class:`SessionState` before the transfer.
      ingredient: index of the ingredient the human carries.
      predicted_bowl: the predictor's bowl before the drop, ``-1`` for none.
      dropped_bowl: where the human drops it.
      robot: ``(I,)`` bool, the ingredients the robot handles.

    Returns:
      ``(state, SessionStep)``. The robot's actions follow the plans left by the
      prediction when one was made and leaves a plan; otherwise (no prediction, or a
      prediction no plan allows) the plans left by the observed drop. The new state's
      ``valid`` is pruned by the drop (not by the actions, which follow the plans).
    """
    plans = jnp.asarray(plans)
    predicted = predicted_bowl >= 0
    guess = state.contents.at[jnp.maximum(predicted_bowl, 0), ingredient].set(True)
    predicted_valid = jnp.where(predicted, prune_plans(plans, guess, state.valid), state.valid)
    contents = state.contents.at[dropped_bowl, ingredient].set(True)
    valid = prune_plans(plans, contents, state.valid)
    basis = jnp.where(predicted & jnp.any(predicted_valid), predicted_valid, valid)
    actions = imperative_actions(plans, basis, contents, robot)
    return SessionState(contents | actions, valid), SessionStep(predicted_valid, actions)
