"""Beyond the thesis: Bayesian goal inference over bowls from the whole observed path.

A noisy-rational observer: at each step after the pick, the hand's displacement
``v_t`` is more likely the better it points at the goal,
``log p(v_t | bowl b) = beta |v_t| cos(v_t, g_b - x_t)`` (up to a constant shared
by the bowls; weighting by the step length ignores tremor while the hand is still).
The posterior over bowls is the softmax of the summed log-likelihoods plus a
uniform prior. The robot acts when the posterior of one bowl passes a threshold.

``model="progress"`` is the goal inference of Dragan & Srinivasa (2013) with path
length as the cost: ``P(g | path S->Q) ~ exp(-beta (len(S->Q) + |Q - g|)) /
exp(-beta |S - g|)``, i.e. ``log p ~ beta (|S - g| - |Q - g|)`` up to terms shared by
the goals: how much closer the hand has come to each bowl since the pick.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hrijax._checks import as_float, check_positive

__all__ = ["bowl_posterior", "first_confident"]


MODELS = ("direction", "progress")


def bowl_posterior(path, bowls, *, beta=50.0, start=0, dims=(0, 1, 2), model="direction"):
    """``(T, B)`` posterior over bowls after each step of ``path (T, 3)`` (metres).

    ``beta`` (1/m) is the rationality: larger trusts the motion more.
    Steps before ``start`` (the pick) are ignored. ``dims`` selects the coordinates
    the model looks at (``(0, 1)``: the table plane only, ignoring the lift).
    ``model``: ``"direction"`` (each step's heading) or ``"progress"`` (distance gained
    towards each bowl since the pick).
    """
    check_positive(beta, "beta")
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    dims = list(dims)
    if not dims or len(set(dims)) != len(dims) or not set(dims) <= {0, 1, 2}:
        raise ValueError(f"dims must be distinct coordinates among 0, 1, 2, got {tuple(dims)}")
    path = as_float(path, "path", (None, 3))[:, dims]
    bowls = as_float(bowls, "bowls", (None, 3))[:, dims]
    if model == "progress":
        dist = jnp.linalg.norm(path[:, None] - bowls[None], axis=-1)  # (T, B)
        at_pick = jnp.take(dist, jnp.asarray(start), axis=0)
        after = (jnp.arange(path.shape[0]) >= start)[:, None]
        return jax.nn.softmax(jnp.where(after, beta * (at_pick[None] - dist), 0.0), axis=-1)
    v = jnp.diff(path, axis=0)  # (T-1, 3)
    to_goal = bowls[None] - path[:-1, None]  # (T-1, B, 3)
    cos = jnp.einsum("td,tbd->tb", v, to_goal) / jnp.maximum(
        jnp.linalg.norm(to_goal, axis=-1), 1e-9
    )  # |v| cos
    steps = jnp.arange(1, path.shape[0])
    loglik = jnp.where((steps >= start + 1)[:, None], beta * cos, 0.0)
    cum = jnp.concatenate([jnp.zeros((1, bowls.shape[0]), path.dtype), jnp.cumsum(loglik, 0)])
    return jax.nn.softmax(cum, axis=-1)


def first_confident(posterior, threshold, *, stop=None):
    """First step (before ``stop``) where one bowl's posterior exceeds ``threshold``:
    ``(step, bowl)``, ``(-1, -1)`` if never."""
    p = jnp.asarray(posterior)
    best = jnp.max(p, axis=-1)
    stop = p.shape[0] if stop is None else stop
    hit = (best > threshold) & (jnp.arange(p.shape[0]) < stop)
    i = jnp.argmax(hit)
    anyp = jnp.any(hit)
    return jnp.where(anyp, i, -1), jnp.where(anyp, jnp.argmax(p[i]), -1)
