"""Motion primitives shared by the simulated subjects: minimum jerk, keyframes, warps."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hrijax import _random


def minimum_jerk(s):
    """Minimum-jerk profile ``10 s^3 - 15 s^4 + 6 s^5`` on ``s`` in [0, 1] (Flash & Hogan)."""
    s = jnp.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def keyframe_path(keys, s, n_keys=None):
    """Piecewise minimum-jerk interpolation through keyframes at equal phase spacing.

    Args:
      keys: ``(K, d)`` keyframes (K >= 2). s: ``(T,)`` phase in [0, 1].
      n_keys: optional int (traced or not): only the first ``n_keys`` rows of ``keys``
        are keyframes (default all ``K``), so keyframes of several lengths padded to
        one shape run through one compiled program.

    Returns:
      ``(T, d)``: rests at every keyframe, moves between them with minimum jerk.
    """
    K = keys.shape[0] if n_keys is None else n_keys
    x = jnp.clip(s, 0.0, 1.0) * jnp.asarray(K - 1, s.dtype)
    seg = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, K - 2)
    frac = minimum_jerk(x - seg.astype(x.dtype))[:, None]
    return keys[seg] * (1 - frac) + keys[seg + 1] * frac


def unit_grid(T: int, length=None):
    """``T`` points: ``jnp.linspace(0, 1, T)``, or with ``length`` (an int, may be
    traced, ``2 <= length <= T``) a padded grid whose first ``length`` points are
    ``jnp.linspace(0, 1, length)``'s, bit for bit (the same ``i * (1 / (length -
    1))``, the last exactly 1), and the rest continue past 1 (increasing), so one
    program serves every ``length`` up to ``T``."""
    if length is None:
        return jnp.linspace(0.0, 1.0, T)
    dtype = jnp.result_type(float)
    div = jnp.asarray(length, dtype) - 1
    i = jnp.arange(T, dtype=dtype)
    return jnp.where(i == div, jnp.asarray(1.0, dtype), (1.0 / div) * i)


def interp_prefix(x, xp, fp, length):
    """``jnp.interp(x, xp[:length], fp[:length])`` for ``x`` in ``[xp[0],
    xp[length - 1]]`` and strictly increasing ``xp``, with ``length`` traced: the
    same interval (``searchsorted`` clipped to ``[1, length - 1]``) and the same
    arithmetic as ``jnp.interp``, so the same values bit for bit."""
    i = jnp.clip(jnp.searchsorted(xp, x, side="right"), 1, length - 1)
    x_left, f_left = xp[i - 1], fp[i - 1]
    return f_left + ((x - x_left) / (xp[i] - x_left)) * (fp[i] - f_left)


def monotone_warp(key, T: int, strength, n_modes: int = 3, *, length=None):
    """A smooth random monotone map of [0, 1] onto itself, sampled at ``T`` points.

    ``w(t) = t + sum_k a_k sin(pi k t) / (pi k)`` with ``sum |a_k| <= strength < 1``,
    so ``w' = 1 + sum_k a_k cos(pi k t) > 0`` and ``w(0) = 0``, ``w(1) = 1``.
    ``length``: sampled on :func:`unit_grid` ``(T, length)`` (the first ``length``
    points are those of ``T = length``; the rest padding).
    """
    t = unit_grid(T, length)
    a = jax.random.uniform(key, (n_modes,), minval=-1.0, maxval=1.0)
    a = strength * a / jnp.maximum(jnp.sum(jnp.abs(a)), 1e-9)
    k = jnp.arange(1, n_modes + 1, dtype=t.dtype)
    return t + jnp.sum(
        a[None, :] * jnp.sin(jnp.pi * k[None, :] * t[:, None]) / (jnp.pi * k[None, :]), -1
    )


def smooth_noise(key, T: int, d: int, std, window: int = 9):
    """Band-limited noise ``(T, d)`` (white noise under a moving average), std ``std``."""
    white = _random.normal(key, (T + window - 1, d))
    kernel = jnp.ones(window) / jnp.sqrt(window)
    smooth = jax.vmap(lambda c: jnp.convolve(c, kernel, mode="valid"), 1, 1)(white)
    return std * smooth


def random_params(key, n: int, ranges: dict) -> dict:
    """``{name: (n,) uniform in [lo, hi]}`` for ``ranges = {name: (lo, hi)}``."""
    keys = _random.split(key, len(ranges))
    return {
        name: _random.uniform(k, (n,), minval=lo, maxval=hi)
        for k, (name, (lo, hi)) in zip(keys, ranges.items(), strict=True)
    }


def bowed_path(start, goal, m, bow, lift=0.0):
    """``(T, 3)`` path from ``start`` to ``goal`` along progress ``m`` ``(T,)`` in [0, 1].

    The straight line plus a sideways bow ``bow * sin(pi m)`` (horizontal, normal to the
    line; negative bows to the other side) and a rise ``lift * sin(pi m)`` (metres).
    """
    direction = goal - start
    up = jnp.array([0.0, 0.0, 1.0])
    side = jnp.cross(direction, up)
    side = side / jnp.maximum(jnp.linalg.norm(side), 1e-9)
    bump = jnp.sin(jnp.pi * m)[:, None]
    return start[None] + m[:, None] * direction[None] + bump * (bow * side + lift * up)[None]
