"""Learning from demonstrations with missing data (thesis section 2.5).

Missing samples are ``NaN`` (the library's one convention). The gap tools
(:func:`~hrijax.series.remove_segments`, :func:`~hrijax.series.pchip_fill`) live in
:mod:`hrijax.series`; this module generalizes demos that have gaps.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hrijax._checks import as_batch, check_positive, is_concrete
from hrijax._xla import wide_jit
from hrijax.series import _moving_average, _pchip_column, _pchip_fill, check_window
from hrijax.soft_dtw import _engine, _windowed
from hrijax.soft_dtw.pipeline import (
    DEFAULT_EPS,
    GeneralizeResult,
    _average_result,
    _generalize_core,
    _weighted_average,
    align_blocks,
    nan_past,
    template_paths,
    warp_to,
)

__all__ = ["MissingResults", "generalize_interpolated", "generalize_mdtw", "generalize_missing"]


def _check_known(demos):
    """Every demo of concrete ``demos (N, T, d)`` has a known sample in each dimension."""
    if is_concrete(demos) and bool(jnp.isnan(demos).all(axis=1).any()):
        raise ValueError("a demo has a dimension with no known sample")


def _prepare(demos, band, eps, smooth_window, dp_runs, length):
    """The public functions' arguments, validated: ``(demos, band, eps, smooth_window,
    band_rows, dp_runs, length)`` as their jitted cores take them (``band_rows``: the
    band as a static int where it is concrete,
    :func:`~hrijax.soft_dtw._engine.static_band`; ``dp_runs`` an int,
    :func:`~hrijax.soft_dtw._windowed.check_dp_runs`; the samples from ``length`` on
    NaN, so they count as missing)."""
    demos = as_batch(demos, "demos", allow_nan=True, min_series=2)
    length = _engine.check_length(length, demos.shape[1])
    demos = nan_past(demos, length, 1)
    _check_known(demos)
    check_positive(eps, "eps")
    smooth_window = check_window(smooth_window, "smooth_window")
    T = demos.shape[1]
    b, rows = _engine.band_args(band, T, T)
    runs = _windowed.check_dp_runs(dp_runs)
    return demos, b, jnp.asarray(eps, demos.dtype), smooth_window, rows, runs, length


def generalize_interpolated(
    demos,
    *,
    per_dim: bool = True,
    band=None,
    eps: float = DEFAULT_EPS,
    smooth_window: int = 5,
    dp_runs: int | None = None,
    length=None,
) -> GeneralizeResult:
    """Interpolation approach (2.5.1, Fig. 2.9): PCHIP-fill each demo, then generalize.

    Args as :func:`hrijax.soft_dtw.generalize`; ``demos`` ``(N, T, d)`` may hold NaN.
    ``length``: as there (the samples from it on are not missing, only padding: the
    PCHIP fill before it is that of the unpadded demos).
    """
    demos, b, eps, smooth_window, rows, runs, length = _prepare(
        demos, band, eps, smooth_window, dp_runs, length
    )
    filled = jax.vmap(_pchip_fill)(demos)
    return _generalize_core(filled, b, eps, per_dim, smooth_window, rows, runs, length)


def _mdtw_warp(raw, filled, template, paths):
    """M-DTW's warp (2.5.2) of the raw demos ``(N, T, k)`` along the DTW paths of their
    PCHIP-filled copies to the template: ``(N, T, k)``, NaN where a demo has no data."""
    T = raw.shape[1]
    missing = jnp.isnan(raw).any(axis=2)  # (N, T) interpolated samples
    tmiss = missing[template]

    def warp_one(path, miss, x):
        i, j = path[:, 0], path[:, 1]
        ok = (i >= 0) & ~tmiss[jnp.clip(i, 0, T - 1)] & ~miss[jnp.clip(j, 0, T - 1)]
        seg = jnp.where(ok, i, T)
        jsum = jax.ops.segment_sum(jnp.where(ok, j, 0).astype(x.dtype), seg, T + 1)[:T]
        cnt = jax.ops.segment_sum(ok.astype(x.dtype), seg, T + 1)[:T]
        # the broken warping function j(i) (Fig. 2.11), re-interpolated by PCHIP (Fig. 2.12)
        j_of_i = jnp.where(cnt > 0, jsum / jnp.maximum(cnt, 1), jnp.nan)
        j_of_i = jnp.where(cnt.sum() > 0, _pchip_column(j_of_i), jnp.arange(T, dtype=x.dtype))
        jr = jnp.clip(jnp.round(j_of_i).astype(jnp.int32), 0, T - 1)
        # indices the kept path covers average their samples (as warp_to); the rest
        # take the raw sample at the re-interpolated j(i): NaN where the demo has none
        xj = jnp.where(ok[:, None], x[jnp.clip(j, 0, T - 1)], 0.0)
        kept = jax.ops.segment_sum(xj, seg, T + 1)[:T] / jnp.maximum(cnt, 1)[:, None]
        return jnp.where((cnt > 0)[:, None], kept, x[jr])

    return jax.vmap(warp_one)(paths, missing, raw)


def _mdtw_block(raw, band, band_rows=None, dp_runs=_windowed._HARD_BLOCKS, length=None):
    """M-DTW for one block of dims ``(N, T, k)`` (NaN = missing) -> aligned ``(N, T, k)``
    (``raw`` NaN from ``length`` on: the PCHIP fills and the warp's re-interpolation
    before it are those of the unpadded demos)."""
    filled = jax.vmap(_pchip_fill)(raw)
    template, paths = template_paths(filled, band, band_rows, dp_runs, length)
    return _mdtw_warp(raw, filled, template, paths), template


def _both_block(raw, band, band_rows=None, dp_runs=_windowed._HARD_BLOCKS, length=None):
    """Both approaches for one block of dims from one template and one set of paths:
    ``((interpolation's aligned, M-DTW's aligned), template)`` (``length`` as
    :func:`_mdtw_block`)."""
    filled = jax.vmap(_pchip_fill)(raw)
    template, paths = template_paths(filled, band, band_rows, dp_runs, length)
    interpolated = jax.vmap(warp_to, (None, 0, 0))(filled[template], filled, paths)
    return (interpolated, _mdtw_warp(raw, filled, template, paths)), template


def _mdtw_result(aligned, template, eps, smooth_window, length=None):
    # NaN where no demo has data, and from length on (the fill before it as unpadded)
    mean = nan_past(_weighted_average(aligned, eps), length)
    mean = jnp.where(jnp.isnan(mean).all(axis=0, keepdims=True), 0.0, mean)
    mean = _pchip_fill(mean)
    smooth = _moving_average(mean, smooth_window, length)
    return GeneralizeResult(
        nan_past(smooth, length), nan_past(mean, length), nan_past(aligned, length, 1), template
    )


_STATIC = ("per_dim", "smooth_window", "band_rows", "dp_runs")


@wide_jit(static_argnames=_STATIC)
def _mdtw_core(
    raw, band, eps, per_dim, smooth_window, band_rows=None, dp_runs=_windowed._HARD_BLOCKS,
    length=None,
):  # fmt: skip
    aligned, template = align_blocks(_mdtw_block, raw, band, per_dim, band_rows, dp_runs, length)
    return _mdtw_result(aligned, template, eps, smooth_window, length)


@wide_jit(static_argnames=_STATIC)
def _both_core(
    raw, band, eps, per_dim, smooth_window, band_rows=None, dp_runs=_windowed._HARD_BLOCKS,
    length=None,
):  # fmt: skip
    (interpolated, mdtw), template = align_blocks(
        _both_block, raw, band, per_dim, band_rows, dp_runs, length
    )
    return MissingResults(
        _average_result(interpolated, template, eps, smooth_window, length),
        _mdtw_result(mdtw, template, eps, smooth_window, length),
    )


def generalize_mdtw(
    demos,
    *,
    per_dim: bool = True,
    band=None,
    eps: float = DEFAULT_EPS,
    smooth_window: int = 5,
    dp_runs: int | None = None,
    length=None,
) -> GeneralizeResult:
    """Modified DTW approach (2.5.2, Figs. 2.10-2.12).

    Per dimension (by default): PCHIP-fill the demos only to build the cost
    matrices; pick the template and run DTW; delete the path points that touch an
    interpolated sample of either series; re-interpolate the broken warping function
    ``j(i)`` with PCHIP; warp the *raw* demo with it (indices the kept path covers
    average their samples as :func:`warp_to` does, so with no missing data this is
    :func:`generalize`; elsewhere the raw sample at ``j(i)``, missing stays missing);
    weighted-average the available samples (eq. 2.8); PCHIP-fill what no demo
    covers; low-pass filter.

    Args as :func:`generalize_interpolated` (``length`` too). ``aligned`` in the result
    holds NaN where a warped demo had no data.
    """
    demos, b, eps, smooth_window, rows, runs, length = _prepare(
        demos, band, eps, smooth_window, dp_runs, length
    )
    return _mdtw_core(demos, b, eps, per_dim, smooth_window, rows, runs, length)


class MissingResults(NamedTuple):
    """:func:`generalize_missing`'s two generalizations of the same demos."""

    interpolation: GeneralizeResult
    mdtw: GeneralizeResult


def generalize_missing(
    demos,
    *,
    per_dim: bool = True,
    band=None,
    eps: float = DEFAULT_EPS,
    smooth_window: int = 5,
    dp_runs: int | None = None,
    length=None,
) -> MissingResults:
    """The thesis' two approaches to missing data at once: :func:`generalize_interpolated`
    (2.5.1) and :func:`generalize_mdtw` (2.5.2) of the same demos.

    Both pick the template and align to it by DTW on the PCHIP-filled demos, so that
    part (most of the work) runs once here; the results are theirs up to float
    rounding. Args as :func:`generalize_interpolated` (``length`` too: one compile
    serves every demo length up to ``T``).
    """
    demos, b, eps, smooth_window, rows, runs, length = _prepare(
        demos, band, eps, smooth_window, dp_runs, length
    )
    return _both_core(demos, b, eps, per_dim, smooth_window, rows, runs, length)
