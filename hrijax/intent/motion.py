"""Predicting the target bowl from hand motion (thesis 5.3.2, Fig. 5.3).

After a pick, a line is fitted through the last 3 hand positions (principal
direction by SVD, oriented along the motion). A bowl is a candidate when its
perpendicular distance to the line is below ``d_thresh`` and it lies ahead of the
hand. The distance is measured in the table's plane by default (``dims=(0, 1)``, x-y
of a z-up frame: the thesis' bowls sit on a table and its thresholds of 10-200 mm
only make sense there, since a hand that releases above a bowl never passes within
them in 3-D); ``dims=(0, 1, 2)`` fits the line in 3-D. A prediction is made only
on *significant* motion (the hand moved more than ``min_motion`` over the window)
and only when exactly one bowl is a candidate (the single-bowl condition). Positions
in metres. Everything is array code: vmap over trials and thresholds.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hrijax._checks import as_float, check_int, check_positive

__all__ = [
    "FirstPrediction",
    "first_prediction",
    "fit_line",
    "line_distances",
    "line_features",
    "predict_bowl",
]


def _positions(x, name: str, min_length: int = 1):
    """``(n, 3)`` finite positions (metres), at least ``min_length`` of them."""
    x = as_float(x, name, (None, 3))
    if x.shape[0] < min_length:
        raise ValueError(f"{name} must have shape (n >= {min_length}, 3), got {x.shape}")
    return x


def fit_line(points):
    """Least-squares 3-D line through ``points (n, 3)``: ``(centroid (3,), direction (3,))``.

    The direction is the first right-singular vector of the centred points, signed to
    point from the first towards the last point (the direction of motion).
    """
    p = _positions(points, "points", 2)
    c = jnp.mean(p, axis=0)
    _, _, vt = jnp.linalg.svd(p - c[None], full_matrices=False)
    d = vt[0]
    d = jnp.where(jnp.dot(d, p[-1] - p[0]) < 0, -d, d)
    return c, d


def line_distances(centroid, direction, bowls):
    """Perpendicular distances ``(B,)`` of ``bowls (B, 3)`` to the line, and the signed
    distance along the line ``(B,)`` (positive: ahead of ``centroid``)."""
    centroid = as_float(centroid, "centroid", (3,))
    direction = as_float(direction, "direction", (3,))
    rel = _positions(bowls, "bowls") - centroid[None]
    along = rel @ direction
    perp = jnp.linalg.norm(rel - along[:, None] * direction[None], axis=1)
    return perp, along


def _fit(p):
    c = jnp.mean(p, axis=0)
    _, _, vt = jnp.linalg.svd(p - c[None], full_matrices=False)
    d = vt[0]
    return c, jnp.where(jnp.dot(d, p[-1] - p[0]) < 0, -d, d)


def _check_dims(dims) -> tuple[int, ...]:
    dims = tuple(dims)
    if dims not in ((0, 1), (0, 1, 2)):
        raise ValueError(f"dims must be (0, 1) (the table plane) or (0, 1, 2), got {dims}")
    return dims


def _window_features(points, bowls, dims=(0, 1)):
    """One line fit in ``dims``: perpendicular distances ``(B,)``, bowls ahead of the
    hand ``(B,)`` and how far the hand moved over the window ``()`` (in ``dims``)."""
    points, bowls = points[:, dims], bowls[:, dims]
    c, d = _fit(points)
    rel = bowls - c[None]
    along = rel @ d
    perp = jnp.linalg.norm(rel - along[:, None] * d[None], axis=1)
    ahead = (bowls - points[-1][None]) @ d > 0
    return perp, ahead, jnp.linalg.norm(points[-1] - points[0])


def _decide(perp, ahead, allowed, d_thresh):
    """The single-bowl rule over the last axis: ``(made, bowl)``, bowl -1 where none."""
    cand = (perp < d_thresh) & ahead
    made = allowed & (jnp.sum(cand, axis=-1) == 1)
    return made, jnp.where(made, jnp.argmax(cand, axis=-1), -1).astype(jnp.int32)


def _check_thresholds(d_thresh, min_motion):
    check_positive(d_thresh, "d_thresh")
    check_positive(min_motion, "min_motion", allow_zero=True)


def predict_bowl(points, bowls, d_thresh, *, min_motion=0.01, dims=(0, 1)):
    """The bowl the hand is heading to from its last positions, or -1.

    Args:
      points: ``(n, 3)`` the last hand positions (the thesis uses n = 3), metres.
      bowls: ``(B, 3)`` bowl positions. d_thresh: distance threshold (m, > 0).
      min_motion: "significant motion": the hand moved at least this far (m) over
        the window.
      dims: ``(0, 1)`` distances in the table plane (default) or ``(0, 1, 2)`` in 3-D.

    Returns:
      ``()`` int32 bowl index, -1 when no prediction is made.
    """
    _check_thresholds(d_thresh, min_motion)
    dims = _check_dims(dims)
    points = _positions(points, "points", 2)
    perp, ahead, motion = _window_features(points, _positions(bowls, "bowls"), dims)
    return _decide(perp, ahead, motion >= min_motion, d_thresh)[1]


class FirstPrediction(NamedTuple):
    """``step`` of the first prediction (-1: none) and its ``bowl`` (-1: none)."""

    step: jax.Array
    bowl: jax.Array


def line_features(path, bowls, *, window: int = 3, dims=(0, 1)):
    """Line fits over every window of ``path (T, 3)``: ``(perp (W, B), ahead (W, B),
    motion (W,))`` with ``W = T - window + 1``; window ``w`` ends at step
    ``w + window - 1``. Independent of the threshold, so sweeps reuse it. ``dims``:
    as :func:`predict_bowl`."""
    window = check_int(window, "window", minimum=2)
    dims = _check_dims(dims)
    path, bowls = _positions(path, "path"), _positions(bowls, "bowls")
    if path.shape[0] < window:
        raise ValueError(f"path must hold at least window={window} samples, got {path.shape[0]}")
    T = path.shape[0]
    idx = jnp.arange(T - window + 1)[:, None] + jnp.arange(window)[None]
    pts = path[idx]  # (W, window, 3)
    return jax.vmap(lambda p: _window_features(p, bowls, dims))(pts)


def first_prediction(
    path, bowls, d_thresh, *, start=0, stop=None, min_motion=0.01, window: int = 3, dims=(0, 1)
):
    """Run the line-fit predictor along a path; the first prediction after ``start``.

    Args:
      path: ``(T, 3)`` hand positions (m). bowls: ``(B, 3)``.
      d_thresh: threshold (m), a scalar or ``(K,)`` thresholds evaluated together
        (the line fits are shared).
      start: first step at which the hand has picked (may be traced).
      stop: predictions only before this step (the drop ends the trial; may be traced).
      min_motion: metres over the window. window: positions per line fit (static).
      dims: ``(0, 1)`` distances in the table plane (default) or ``(0, 1, 2)`` in 3-D.

    Returns:
      :class:`FirstPrediction` with scalar fields, or ``(K,)`` for ``(K,)`` thresholds.
    """
    window = check_int(window, "window", minimum=2)
    path = as_float(path, "path", (None, 3))
    if path.shape[0] < window:
        raise ValueError(f"path must hold at least window={window} samples, got {path.shape[0]}")
    _check_thresholds(d_thresh, min_motion)
    perp, ahead, motion = line_features(path, bowls, window=window, dims=dims)
    ends = jnp.arange(window - 1, path.shape[0])
    stop = path.shape[0] if stop is None else stop
    ok_time = (ends - window + 1 >= start) & (ends < stop) & (motion >= min_motion)  # (W,)
    th = jnp.asarray(d_thresh)

    def for_threshold(t):
        made, bowl = _decide(perp, ahead, ok_time, t)  # (W,) each
        i = jnp.argmax(made)
        anyp = jnp.any(made)
        return FirstPrediction(
            jnp.where(anyp, ends[i], -1).astype(jnp.int32), jnp.where(anyp, bowl[i], -1)
        )

    return jax.vmap(for_threshold)(th) if th.ndim == 1 else for_threshold(th)
