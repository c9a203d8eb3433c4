"""Dynamic time warping (thesis section 2.3.4, eqs. 2.4-2.7)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._checks import as_batch, as_series, is_concrete
from hrijax._parallel import check_devices, padded_map, split_over
from hrijax._xla import wide_jit
from hrijax.soft_dtw import _engine, _windowed

__all__ = ["DTWResult", "dtw", "dtw_distance", "frechet_distance", "pairwise_dtw"]


class DTWResult(NamedTuple):
    """Result of :func:`dtw` for one pair ``x (n, d)``, ``y (m, d)``.

    Attributes:
      distance: ``()`` the minimal summed local cost ``E(F)`` (eq. 2.6) over warping
        paths; with ``metric="euclidean"`` it is in the units of the series.
      path: ``(n + m - 1, 2)`` int32; rows ``[:path_length]`` are the warping path
        ``c(k) = (i(k), j(k))`` from ``(0, 0)`` to the last cell (eq. 2.4), the
        remaining rows are ``-1`` (a fixed size, so it is jit-able).
      path_length: ``()`` int32, number of valid rows in ``path``.
      cost: ``(n, m)`` accumulated cost ``p(i, j)`` of eq. 2.7; ``inf`` on cells the
        band or the lengths exclude.
    """

    distance: jax.Array
    path: jax.Array
    path_length: jax.Array
    cost: jax.Array


def prepare_pair(x, y, band, lengths, metric):
    """Validate one pair and its options; returns ``(x, y, band, n_eff, m_eff)``."""
    x = as_series(x, "x")
    y = as_series(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must have the same number of dimensions d, got {x.shape[1]} and {y.shape[1]}"
        )
    if metric not in ("euclidean", "sqeuclidean"):
        raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")
    dtype = jnp.promote_types(x.dtype, y.dtype)
    x, y = x.astype(dtype), y.astype(dtype)
    ne, me = _engine.cast_lengths(x, y, lengths)
    b = _engine.band_value(band, x.shape[0], y.shape[0])
    return x, y, b, ne, me


@wide_jit(static_argnames="metric")
def _dtw_core(x, y, band, ne, me, metric):
    n, m = x.shape[0], y.shape[0]
    D = _engine.pair_cost(x, y, metric)
    S, _ = _engine.skew(D, _engine.valid_mask(n, m, ne, me, band))
    acc = _engine.hard_accumulate(S)
    distance = acc[ne + me - 2, ne - 1]
    path, length = _engine.backtrack(acc, ne, me)
    cost = _engine.unskew(acc)
    return DTWResult(distance, path, length, jnp.where(cost >= _engine.BIG, jnp.inf, cost))


@wide_jit(static_argnames="metric")
def _distance_core(x, y, band, ne, me, metric):
    n, m = x.shape[0], y.shape[0]
    D = _engine.pair_cost(x, y, metric)
    S, _ = _engine.skew(D, _engine.valid_mask(n, m, ne, me, band))
    return _engine.hard_value(S, ne + me - 2, ne - 1)


def dtw(x, y, *, band=None, lengths=None, metric: str = "euclidean") -> DTWResult:
    """DTW of one pair with Sakoe's symmetric1 step pattern (eq. 2.7).

    ``p(i, j) = D(i, j) + min(p(i-1, j), p(i, j-1), p(i-1, j-1))`` with the local
    cost ``D(i, j) = ||x_i - y_j||`` (eq. 2.5, L2, not squared). Paths are monotone,
    continuous and run from ``(0, 0)`` to ``(n-1, m-1)`` (section 2.3.4).

    Args:
      x: ``(n, d)`` (or ``(n,)``) series, finite.
      y: ``(m, d)`` (or ``(m,)``) series, finite.
      band: optional Sakoe-Chiba half-width: cells with ``|i - j|`` beyond ``band``
        (widened by the length difference) are excluded; ``0`` is the diagonal.
      lengths: optional ``(n_eff, m_eff)`` valid lengths (may be traced, for vmapping
        over padded batches); samples past them are ignored.
      metric: ``"euclidean"`` (eq. 2.5, default) or ``"sqeuclidean"``.

    Returns:
      :class:`DTWResult`.

    Raises:
      ValueError: on a wrong rank, mismatched ``d``, NaN/inf, a bad band or lengths.
    """
    x, y, b, ne, me = prepare_pair(x, y, band, lengths, metric)
    return _dtw_core(x, y, b, ne, me, metric)


@wide_jit(static_argnames=("metric", "band_rows", "dp_runs"))
def _full_distance_core(x, y, band, metric, band_rows=None, dp_runs=_windowed._HARD_BLOCKS):
    return _windowed.dtw_to_data(x[None], y[None], band, metric, dp_runs, band_rows)[0]


def dtw_distance(
    x, y, *, band=None, lengths=None, metric: str = "euclidean", dp_runs: int | None = None
):
    """DTW distance only (:func:`dtw` without the path; faster, less memory).

    The local costs are computed inside the DP (no cost matrix; about 3x faster under
    ``vmap``). A ``band`` known when tracing (a Python int) restricts that DP to the
    rows inside the band, so its cost shrinks with the band (one compile per band
    value). ``lengths`` (may be traced: one compile serves every length): without a
    band, both series get one more sample and everything from their lengths on is
    set to one padding value (:func:`~hrijax.soft_dtw._engine.pad_past`), the same
    distance exactly; with a band, the cost-matrix kernel runs. ``dp_runs``: as
    :func:`~hrijax.soft_dtw.generalize`.
    """
    x, y, b, ne, me = prepare_pair(x, y, band, lengths, metric)
    runs = _windowed.check_dp_runs(dp_runs)
    if lengths is None:
        rows = _engine.static_band(band, x.shape[0], y.shape[0])
        return _full_distance_core(x, y, b, metric, rows, runs)
    if band is None:
        return _padded_distance_core(x, y, ne, me, metric, runs)
    return _distance_core(x, y, b, ne, me, metric)


@wide_jit(static_argnames=("metric", "dp_runs"))
def _padded_distance_core(x, y, ne, me, metric, dp_runs=_windowed._HARD_BLOCKS):
    """:func:`dtw_distance` of ``x[:ne]``, ``y[:me]`` by the full-length kernel: one
    padding sample more on each, so both have padding (:func:`_engine.pad_past`)."""
    x, y = (jnp.pad(a, ((0, 1), (0, 0))) for a in (x, y))
    n_plus_m = x.shape[0] + y.shape[0]
    x, y = _engine.pad_past([(x, ne), (y, me)], n_plus_m)
    return _windowed.dtw_to_data(x[None], y[None], jnp.asarray(n_plus_m), metric, dp_runs)[0]


@wide_jit
def _frechet_core(x, y, band, ne, me):
    n, m = x.shape[0], y.shape[0]
    D = _engine.pair_cost(x, y, "euclidean")
    S, _ = _engine.skew(D, _engine.valid_mask(n, m, ne, me, band))
    return _engine.hard_value(S, ne + me - 2, ne - 1, step=_engine._frechet_step)


def frechet_distance(x, y, *, band=None, lengths=None):
    """Discrete Frechet distance of one pair (Eiter and Mannila 1994), series units.

    The DTW recursion with ``max`` for the sum: ``c(i, j) = max(||x_i - y_j||,
    min(c(i-1, j), c(i, j-1), c(i-1, j-1)))``, the smallest over monotone couplings
    of the largest distance between coupled samples (``similaritymeasures.frechet_dist``
    computes the same). ``x (n, d)``, ``y (m, d)``; ``band`` and ``lengths`` as
    :func:`dtw`. Jit- and vmap-able (not differentiable in a useful way: a max).
    """
    x, y, b, ne, me = prepare_pair(x, y, band, lengths, "euclidean")
    return _frechet_core(x, y, b, ne, me)


def batched_distances(xs, ys, n_eff, m_eff, band, metric: str = "euclidean"):
    """DTW distances of ``B`` pairs ``xs[b]``, ``ys[b]`` at once, ``(B,)``.

    The batched fast path behind :func:`pairwise_dtw` (pairs in the vector
    dimension, see ``_engine.batched_hard_values``). ``xs (B, n, d)``, ``ys (B, m, d)``,
    ``n_eff``/``m_eff`` ``(B,)`` int, ``band`` int scalar. Unvalidated: a building block.
    """
    D = _engine.batched_costs(xs, ys, n_eff, m_eff, band, metric)
    return _engine.batched_hard_values(D, n_eff, m_eff)


# all-pairs DTW of full-length series: pairs mapped 2 at a time through the in-loop
# cost kernel in 8 runs (190 pairs of 200 x 4: 7.5 ms, against 12 ms for the pairs
# in the vector dimension of batched_distances; wider batches leave the cache)
_PAIRS_PER_STEP = 2
_PAIRWISE_BLOCKS = 8


def _full_distances(a, b, band, metric, band_rows=None):
    def one(pair):
        return _windowed.dtw_to_data(
            pair[0][None], pair[1][None], band, metric, _PAIRWISE_BLOCKS, band_rows
        )

    return padded_map(one, (a, b), _PAIRS_PER_STEP)[:, 0]


@wide_jit(static_argnames=("metric", "devices", "full", "band_rows"))
def _pairwise_core(xs, iu, ju, band, lengths, metric, devices=None, full=False, band_rows=None):
    def distances(a, b, la, lb):
        if full:  # every series at its full length: the faster kernel
            return _full_distances(a, b, band, metric, band_rows)
        return batched_distances(a, b, la, lb, band, metric)

    pairs = (xs[iu], xs[ju], lengths[iu], lengths[ju])
    d = distances(*pairs) if devices is None else split_over(devices, distances, *pairs)
    n = xs.shape[0]
    out = jnp.zeros((n, n), d.dtype).at[iu, ju].set(d)
    return out + out.T


def pairwise_dtw(xs, *, band=None, lengths=None, metric: str = "euclidean", devices=None):
    """All-pairs DTW distances of a batch, ``(N, N)`` symmetric with a zero diagonal.

    The ``N (N - 1) / 2`` pairs run in one jitted program; calls with the same shapes
    reuse one compilation. Without ``lengths`` each pair's costs are computed inside
    its anti-diagonal DP, two pairs per step; with ``lengths`` the padded pairs run
    at once in the vector dimension of one DP over their cost arrays.

    Args:
      xs: ``(N, T, d)`` (or ``(N, T)``) series, finite.
      band: as :func:`dtw`.
      lengths: optional ``(N,)`` int valid lengths of padded series.
      metric: as :func:`dtw`.
      devices: optional sequence of devices to split the pairs over, e.g.
        ``jax.devices()`` (on a CPU, ``jax.config.update("jax_num_cpu_devices", n)``
        before JAX starts gives one host device per core); the same numbers up to float
        rounding (each device's batch is narrower).
    """
    xs = as_batch(xs, "xs")
    N, T = xs.shape[:2]
    if metric not in ("euclidean", "sqeuclidean"):
        raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")
    full = lengths is None
    if full:
        lengths = jnp.full((N,), T)
    else:
        lengths = jnp.asarray(lengths)
        if lengths.shape != (N,) or not jnp.issubdtype(lengths.dtype, jnp.integer):
            raise ValueError(f"lengths must be an int array of shape ({N},), got {lengths!r}")
        if is_concrete(lengths):
            if int(lengths.min()) < 1 or int(lengths.max()) > T:
                raise ValueError(f"lengths must lie in [1, {T}]")
    b = _engine.band_value(band, T, T)
    if N < 2:
        return jnp.zeros((N, N), xs.dtype)
    devices = check_devices(devices)
    iu, ju = (jnp.asarray(a) for a in np.triu_indices(N, k=1))
    rows = _engine.static_band(band, T, T) if full else None
    return _pairwise_core(xs, iu, ju, b, lengths, metric, devices, full, rows)
