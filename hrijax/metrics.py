"""Trajectory similarity measures of the learning-from-demonstration literature.

The four measures LASA papers report between a reproduction ``r`` and a held-out
demonstration ``y`` (both ``(T, d)``, the same sampling), in the series' units:

- :func:`rmse`: ``sqrt(mean_t ||r_t - y_t||^2)``, time-aligned;
- :func:`swept_error_area` (2-D): the area swept between the two curves, the sum over
  ``t`` of the tetragons ``(r_t, r_{t+1}, y_{t+1}, y_t)`` (Khansari-Zadeh and Billard
  2014); ``similaritymeasures.area_between_two_curves`` is a different, not
  time-aligned definition, so ours is tested against the shoelace formula instead;
- :func:`~hrijax.soft_dtw.dtw_distance`: the DTW distance (sum of Euclidean local
  costs along the best warping path, eq. 2.7; ``similaritymeasures.dtw``'s value);
- :func:`~hrijax.soft_dtw.frechet_distance`: the discrete Frechet distance
  (``similaritymeasures.frechet_dist``'s).

:func:`trajectory_errors` gives all four for one pair, jit- and vmap-able.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hrijax._checks import as_series
from hrijax.soft_dtw import _engine
from hrijax.soft_dtw.dtw import dtw_distance, frechet_distance

__all__ = [
    "TrajectoryErrors",
    "dtw_distance",
    "frechet_distance",
    "rmse",
    "swept_error_area",
    "trajectory_errors",
]


def _pair(r, y, name_r="reproduction", name_y="reference"):
    r, y = as_series(r, name_r), as_series(y, name_y)
    if r.shape != y.shape:
        raise ValueError(
            f"{name_r} and {name_y} must have the same shape (T, d) (time-aligned), "
            f"got {r.shape} and {y.shape}"
        )
    dtype = jnp.promote_types(r.dtype, y.dtype)
    return r.astype(dtype), y.astype(dtype)


def _rmse(r, y):
    return jnp.sqrt(jnp.mean(jnp.sum((r - y) ** 2, axis=-1)))


def _sea(r, y):
    # shoelace over the tetragon (r_t, r_t+1, y_t+1, y_t) of every step
    quad = jnp.stack([r[:-1], r[1:], y[1:], y[:-1]], axis=1)  # (T-1, 4, 2)
    nxt = jnp.roll(quad, -1, axis=1)
    cross = quad[..., 0] * nxt[..., 1] - quad[..., 1] * nxt[..., 0]
    return jnp.sum(0.5 * jnp.abs(jnp.sum(cross, axis=1)))


def rmse(reproduction, reference):
    """Time-aligned root-mean-square distance of two ``(T, d)`` series (their units)."""
    return _rmse(*_pair(reproduction, reference))


def swept_error_area(reproduction, reference):
    """Swept error area of two time-aligned 2-D curves ``(T, 2)`` (units squared)."""
    r, y = _pair(reproduction, reference)
    if r.shape[1] != 2 or r.shape[0] < 2:
        raise ValueError(f"swept_error_area needs 2-D curves (T >= 2, 2), got {r.shape}")
    return _sea(r, y)


class TrajectoryErrors(NamedTuple):
    """``rmse``, ``sea`` (swept error area, 2-D only, else NaN), ``dtw`` and
    ``frechet`` of one reproduction against one reference (see the module)."""

    rmse: jax.Array
    sea: jax.Array
    dtw: jax.Array
    frechet: jax.Array


def _errors(r, y):
    n = r.shape[0]
    D = _engine.pair_cost(r, y, "euclidean")
    S, _ = _engine.skew(D, jnp.ones((n, n), bool))
    dtw = _engine.hard_value(S, 2 * n - 2, n - 1)
    fre = _engine.hard_value(S, 2 * n - 2, n - 1, step=_engine._frechet_step)
    sea = _sea(r, y) if r.shape[1] == 2 else jnp.asarray(jnp.nan, r.dtype)
    return TrajectoryErrors(_rmse(r, y), sea, dtw, fre)


def trajectory_errors(reproduction, reference) -> TrajectoryErrors:
    """All four measures of ``reproduction`` against ``reference``, both ``(T, d)``.

    One skewed cost matrix serves DTW and Frechet. Validates concrete inputs; batch
    with ``jax.vmap`` (inside, the arrays are traced and only the shapes are checked).
    """
    return _errors(*_pair(reproduction, reference))
