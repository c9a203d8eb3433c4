"""Generalizing demonstrations (thesis sections 2.3.4-2.3.5).

template selection -> DTW warp of every demo onto the template's time axis ->
weighted average (eq. 2.8) -> centred moving-average low-pass filter. One DTW per
joint angle by default, as the thesis does; joint (multivariate) alignment is an
option.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._checks import as_batch, check_finite, check_positive, is_concrete
from hrijax._xla import wide_jit
from hrijax.series import _moving_average, check_window
from hrijax.soft_dtw import _engine, _windowed
from hrijax.soft_dtw.dtw import pairwise_dtw

__all__ = [
    "GeneralizeResult",
    "generalize",
    "select_template",
    "warp_to",
    "weighted_average",
]

DEFAULT_EPS = 1e-6  # rad^2: eq. 2.8's sigma^2 floor (a 1 mrad spread)


def select_template(xs, *, band=None) -> jax.Array:
    """Index of the demo with the least summed DTW distance to the others (2.3.4).

    Args:
      xs: ``(N, T, d)`` demos, finite. band: as :func:`dtw`.

    Returns:
      ``()`` int index into ``xs``.
    """
    return jnp.argmin(pairwise_dtw(xs, band=band).sum(axis=1))


def warp_to(template, x, path) -> jax.Array:
    """Warp ``x`` onto the template's time axis along a DTW path.

    Each template index ``i`` takes the mean of the samples ``x[j]`` that the path
    maps to it (several samples mapped to one index are averaged; every index gets at
    least one since paths are continuous).

    Args:
      template: ``(n, d)`` the template (only its length is used).
      x: ``(m, d)`` the series to warp.
      path: ``(K, 2)`` int path from ``dtw(template, x)``: rows ``(i, j)``, padding
        rows ``-1`` are ignored (a :class:`DTWResult`'s ``path``).

    Returns:
      ``(n, d)`` warped series.
    """
    template = jnp.asarray(template)
    x = jnp.asarray(x)
    if x.ndim == 1:
        x = x[:, None]
    path = jnp.asarray(path)
    if path.ndim != 2 or path.shape[1] != 2:
        raise ValueError(f"path must have shape (K, 2), got {path.shape}")
    n = template.shape[0]
    ok = path[:, 0] >= 0
    seg = jnp.where(ok, path[:, 0], n)
    vals = jnp.where(ok[:, None], x[jnp.clip(path[:, 1], 0, x.shape[0] - 1)], 0.0)
    sums = jax.ops.segment_sum(vals, seg, num_segments=n + 1)[:n]
    counts = jax.ops.segment_sum(ok.astype(x.dtype), seg, num_segments=n + 1)[:n]
    return sums / jnp.maximum(counts, 1.0)[:, None]


def weighted_average(aligned, *, eps: float = DEFAULT_EPS) -> jax.Array:
    """Weighted average of aligned demos (eq. 2.8), with a variance floor.

    ``x_t = sum_i x_it / (s_it^2 + eps) / sum_i 1 / (s_it^2 + eps)`` with
    ``s_it^2 = (x_it - mu_t)^2``. The thesis divides by ``s_it^2`` alone, which is 0
    when a demo sits on the mean (always with two demos): ``eps`` (units of x
    squared, default 1e-6) bounds the weights. NaN samples are missing: they get no
    weight and are left out of ``mu_t``; a time step with no sample at all is NaN.

    Args:
      aligned: ``(N, T, d)`` demos on a common time axis.
      eps: > 0.

    Returns:
      ``(T, d)`` generalized trajectory.
    """
    aligned = as_batch(aligned, "aligned", allow_nan=True)
    check_positive(eps, "eps")
    return _weighted_average(aligned, eps)


def _weighted_average(aligned, eps):
    present = ~jnp.isnan(aligned)
    x = jnp.where(present, aligned, 0.0)
    count = present.sum(axis=0, keepdims=True)
    mu = x.sum(axis=0, keepdims=True) / jnp.maximum(count, 1).astype(x.dtype)
    w = jnp.where(present, 1.0 / ((x - mu) ** 2 + eps), 0.0)
    wsum = w.sum(axis=0)
    mean = (w * x).sum(axis=0) / jnp.where(wsum > 0, wsum, 1.0)
    return jnp.where(count[0] > 0, mean, jnp.nan)


class GeneralizeResult(NamedTuple):
    """Result of :func:`generalize` for ``N`` demos of shape ``(T, d)``.

    Attributes:
      trajectory: ``(T, d)`` generalized trajectory (after the low-pass filter).
      unfiltered: ``(T, d)`` the weighted average before filtering.
      aligned: ``(N, T, d)`` every demo warped onto its template's time axis.
      template_index: ``(d,)`` int template per dimension (per-joint alignment), or
        ``(1,)`` with joint alignment.
    """

    trajectory: jax.Array
    unfiltered: jax.Array
    aligned: jax.Array
    template_index: jax.Array


def template_paths(xs, band, band_rows=None, dp_runs: int = _windowed._HARD_BLOCKS, length=None):
    """Template (least summed DTW distance) and the DTW paths of it to every series.

    ``xs (N, T, k)`` finite; returns the template index and the ``(N, 2T - 1, 2)``
    paths (:class:`~hrijax.soft_dtw.dtw.DTWResult`'s format). The pairs and the
    paths run through the kernel that computes the costs inside the DP
    (``_windowed``: rows in the vector dimension, so batches under ``vmap`` stay
    wide; the paths from one int8 move per cell). ``band_rows``: ``band`` as a static
    int where it is known when tracing (:func:`~hrijax.soft_dtw._engine.static_band`):
    the DPs then sweep only the rows inside the band (the same values). ``dp_runs``:
    the DPs' runs of anti-diagonals (:func:`~hrijax.soft_dtw._windowed.check_dp_runs`).
    ``length``: the series' valid length (traced; None: all ``T``): the samples from it
    on are set to one padding value (:func:`~hrijax.soft_dtw._engine.pad_past`), so
    the distances and the paths up to ``(length - 1, length - 1)`` are those of the
    first ``length`` samples, exactly (a path then runs on through the padding).
    """
    N, T, _ = xs.shape
    if length is not None:
        (xs,) = _engine.pad_past([(xs, length)], 2 * T)
    iu, ju = (jnp.asarray(a) for a in np.triu_indices(N, k=1))
    d = _windowed.dtw_to_data(xs[iu], xs[ju], band, n_blocks=dp_runs, band_rows=band_rows)
    dist = jnp.zeros((N, N), d.dtype).at[iu, ju].set(d)
    template = jnp.argmin((dist + dist.T).sum(axis=1))
    _, paths, _ = _windowed.dtw_paths_to_data(
        jnp.broadcast_to(xs[template], xs.shape), xs, band, band_rows=band_rows, n_blocks=dp_runs
    )
    return template, paths


def _align_block(xs, band, band_rows=None, dp_runs=_windowed._HARD_BLOCKS, length=None):
    """Template selection and warp for one block of dims: ``(N, T, k)`` -> aligned."""
    template, paths = template_paths(xs, band, band_rows, dp_runs, length)
    aligned = jax.vmap(warp_to, (None, 0, 0))(xs[template], xs, paths)
    return aligned, template


def align_blocks(
    block_fn, xs, band, per_dim: bool, band_rows=None, dp_runs=_windowed._HARD_BLOCKS,
    length=None,
):  # fmt: skip
    """Run ``block_fn((N, T, k), band, band_rows, dp_runs, length) -> (aligned,
    template)`` per dimension or jointly (``band_rows``, ``dp_runs``, ``length`` as
    :func:`template_paths`).

    Returns ``aligned (N, T, d)`` (or a pytree of them, as ``block_fn`` returns) and
    ``template`` ``(d,)`` (per dimension) or ``(1,)``.
    """
    block_fn = functools.partial(block_fn, band_rows=band_rows, dp_runs=dp_runs, length=length)
    if per_dim:
        blocks = jnp.moveaxis(xs, 2, 0)[..., None]  # (d, N, T, 1)
        aligned, template = jax.vmap(block_fn, (0, None))(blocks, band)
        aligned = jax.tree.map(lambda a: jnp.moveaxis(a[..., 0], 0, 2), aligned)  # (N, T, d)
        return aligned, template
    aligned, template = block_fn(xs, band)
    return aligned, template[None]


@wide_jit(static_argnames=("per_dim", "smooth_window", "band_rows", "dp_runs"))
def _generalize_core(
    xs, band, eps, per_dim, smooth_window, band_rows=None, dp_runs=_windowed._HARD_BLOCKS,
    length=None,
):  # fmt: skip
    aligned, template = align_blocks(_align_block, xs, band, per_dim, band_rows, dp_runs, length)
    return _average_result(aligned, template, eps, smooth_window, length)


@jax.jit  # one program, not four eager ops
def _zero_past(demos, length):
    """``demos (N, T, d)`` with zeros from ``length`` on."""
    return jnp.where(_engine.past(demos.shape[1], length)[:, None], 0.0, demos)


def nan_past(x, length, axis: int = 0):
    """``x`` with NaN from ``length`` on along ``axis`` (None: ``x``)."""
    if length is None:
        return x
    shape = [1] * x.ndim
    shape[axis] = x.shape[axis]
    return jnp.where(_engine.past(x.shape[axis], length).reshape(shape), jnp.nan, x)


def _average_result(aligned, template, eps, smooth_window, length=None):
    """eq. 2.8 over the aligned demos, then the low-pass filter: a GeneralizeResult
    (NaN from ``length`` on)."""
    mean = _weighted_average(aligned, eps)
    smooth = _moving_average(mean, smooth_window, length)
    return GeneralizeResult(
        nan_past(smooth, length), nan_past(mean, length), nan_past(aligned, length, 1), template
    )


def check_padded(demos, length, name: str = "demos"):
    """``length`` validated (None or an integer in ``[1, T]``); the samples of concrete
    ``demos (N, T, d)`` before it must be finite (the padding may hold anything)."""
    length = _engine.check_length(length, demos.shape[1])
    if length is not None and is_concrete(demos) and is_concrete(length):
        check_finite(np.asarray(demos)[:, : int(length)], name)  # on the host: no slice program
    return length


def generalize(
    demos,
    *,
    per_dim: bool = True,
    band=None,
    eps: float = DEFAULT_EPS,
    smooth_window: int = 5,
    dp_runs: int | None = None,
    length=None,
) -> GeneralizeResult:
    """Generalize demonstrations: template -> DTW warp -> eq. 2.8 -> low-pass filter.

    Per-joint alignment (``per_dim=True``, the thesis' choice) runs one DTW per
    dimension with its own template; ``per_dim=False`` aligns the d-dimensional
    series jointly. Demos must share one length: use :func:`time_normalize` first
    for recordings of different lengths, or pad them to one and give ``length``.

    Args:
      demos: ``(N, T, d)`` (or ``(N, T)``) finite demos, N >= 2 (e.g. joint angles, rad).
      per_dim: align each dimension separately (default) or jointly.
      band: optional Sakoe-Chiba half-width (slope constraint) for the DTW.
      eps: eq. 2.8 variance floor (units of the data squared).
      smooth_window: odd moving-average window of the final filter (1 = none).
      dp_runs: runs of anti-diagonals each DTW sweeps in XLA's loops (None: 4). Any
        count gives the same values; fewer compile faster and run slower (1 suits a
        program called once or twice, e.g. on a new demo length: 2-3 s less compiling
        here). Where the DTW runs in C (float32 of 1-4 dimensions on a CPU, README's
        "The DTW kernels in C") it takes no runs and this does nothing.
      length: optional valid length of demos padded to ``T`` samples (an int, may be
        traced: one compile serves every length up to ``T``): the result's first
        ``length`` samples are those of ``demos[:, :length]`` (tested equal) and NaN
        from there on; the padding may hold any values, NaN too.

    Returns:
      :class:`GeneralizeResult`.
    """
    demos = as_batch(demos, "demos", min_series=2, allow_nan=length is not None)
    length = check_padded(demos, length)
    check_positive(eps, "eps")
    smooth_window = check_window(smooth_window, "smooth_window")
    if smooth_window % 2 == 0:
        raise ValueError(f"smooth_window must be odd, got {smooth_window}")
    T = demos.shape[1]
    b, rows = _engine.band_args(band, T, T)
    eps = jnp.asarray(eps, demos.dtype)
    runs = _windowed.check_dp_runs(dp_runs)
    if length is not None:
        demos = _zero_past(demos, length)  # no NaN padding
    return _generalize_core(demos, b, eps, per_dim, smooth_window, rows, runs, length)
