"""Learning from demonstrations with missing data (thesis section 2.5).

Missing samples are ``NaN`` (the library's one convention). A mocap dropout loses
whole frames, so :func:`remove_segments` blanks all dimensions of a time step.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax._checks import as_batch, as_series, check_int, check_positive, is_concrete
from hrijax.soft_dtw import _engine
from hrijax.soft_dtw.pipeline import (
    DEFAULT_EPS,
    GeneralizeResult,
    _generalize_core,
    _moving_average,
    _weighted_average,
    align_blocks,
    template_paths,
)

__all__ = [
    "generalize_interpolated",
    "generalize_mdtw",
    "missing_mask",
    "pchip_fill",
    "remove_segments",
]


def missing_mask(key, n_samples: int, gap_length: int, fraction: float) -> jax.Array:
    """Random ``(n_samples,)`` bool mask of removed samples (section 2.5.3).

    Exactly ``round(fraction * n_samples)`` samples are removed in patches of
    ``gap_length`` (the last one shorter if the count does not divide), placed at
    random without touching each other, so the largest gap is exactly
    ``gap_length`` ("the length of missing data indicates the size of the biggest
    gap"). Patches may lie at either end.

    Raises:
      ValueError: if the patches cannot fit apart (too large a fraction for the gap).
    """
    n_samples = check_int(n_samples, "n_samples", minimum=1)
    gap_length = check_int(gap_length, "gap_length", minimum=1)
    if not 0.0 <= float(fraction) < 1.0:
        raise ValueError(f"fraction must lie in [0, 1), got {fraction!r}")
    n_miss = int(round(float(fraction) * n_samples))
    if n_miss == 0:
        return jnp.zeros((n_samples,), bool)
    n_patches = -(-n_miss // gap_length)
    n_keep = n_samples - n_miss
    if n_keep < n_patches - 1 or n_keep < 1:
        raise ValueError(
            f"cannot remove {n_miss} of {n_samples} samples in separate patches of "
            f"{gap_length}: lower fraction or raise gap_length"
        )
    lengths = np.full(n_patches, gap_length)
    lengths[-1] = n_miss - gap_length * (n_patches - 1)
    k_slots, k_order = jax.random.split(key)
    # Patch p goes after slots[p] kept samples; distinct sorted slots keep patches apart.
    slots = jnp.sort(jax.random.choice(k_slots, n_keep + 1, (n_patches,), replace=False))
    lens = jax.random.permutation(k_order, jnp.asarray(lengths))
    starts = slots + jnp.concatenate([jnp.zeros(1, lens.dtype), jnp.cumsum(lens)[:-1]])
    t = jnp.arange(n_samples)[None, :]
    return jnp.any((t >= starts[:, None]) & (t < (starts + lens)[:, None]), axis=0)


def remove_segments(key, x, gap_length: int, fraction: float) -> jax.Array:
    """Blank random patches of ``x`` with NaN until ``fraction`` is missing (2.5.3).

    Args:
      key: ``jax.random`` key.
      x: ``(T, d)`` (or ``(T,)``) complete series.
      gap_length: patch length in time steps (the largest gap).
      fraction: share of the time steps to remove, in [0, 1).

    Returns:
      ``x`` with the removed time steps set to NaN (all dimensions); see
      :func:`missing_mask` for the placement.
    """
    squeeze = jnp.ndim(x) == 1
    x = as_series(x, "x")
    mask = missing_mask(key, x.shape[0], gap_length, fraction)
    out = jnp.where(mask[:, None], jnp.nan, x)
    return out[:, 0] if squeeze else out


def _pchip_slopes(h0, h1, d0, d1):
    """Fritsch-Carlson interior slope (scipy's PchipInterpolator)."""
    w1 = 2 * h1 + h0
    w2 = h1 + 2 * h0
    same = (jnp.sign(d0) == jnp.sign(d1)) & (d0 != 0) & (d1 != 0)
    sd0 = jnp.where(same, d0, 1.0)
    sd1 = jnp.where(same, d1, 1.0)
    return jnp.where(same, (w1 + w2) / (w1 / sd0 + w2 / sd1), 0.0)


def _pchip_edge(h0, h1, d0, d1):
    """One-sided three-point end slope with scipy's shape-preserving limits."""
    d = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
    d = jnp.where(jnp.sign(d) != jnp.sign(d0), 0.0, d)
    return jnp.where((jnp.sign(d0) != jnp.sign(d1)) & (jnp.abs(d) > 3 * jnp.abs(d0)), 3 * d0, d)


def _pchip_column(y):
    """PCHIP-fill one ``(T,)`` column at integer times; ends held at nearest value."""
    T = y.shape[0]
    t = jnp.arange(T)
    known = ~jnp.isnan(y)
    n_known = known.sum()
    # previous / next known index at or before / after every t
    prev_at = lax.cummax(jnp.where(known, t, -1))
    next_at = lax.cummin(jnp.where(known, t, T), reverse=True)
    prev_strict = jnp.concatenate([jnp.array([-1]), prev_at[:-1]])
    next_strict = jnp.concatenate([next_at[1:], jnp.array([T])])
    yk = jnp.where(known, y, 0.0)

    def val(i):
        return yk[jnp.clip(i, 0, T - 1)]

    # slopes at every known knot k, from its known neighbours
    kp, kn = prev_strict, next_strict
    kpp = prev_strict[jnp.clip(kp, 0, T - 1)]
    knn = next_strict[jnp.clip(kn, 0, T - 1)]
    has_p, has_n = kp >= 0, kn < T
    hp = jnp.where(has_p, t - kp, 1).astype(y.dtype)
    hn = jnp.where(has_n, kn - t, 1).astype(y.dtype)
    dp = (yk - val(kp)) / hp
    dn = (val(kn) - yk) / hn
    interior = _pchip_slopes(hp, hn, dp, dn)
    # end knots: first known uses (k, kn, knn), last uses (kpp, kp, k)
    h_nn = jnp.where(knn < T, knn - kn, 1).astype(y.dtype)
    d_nn = (val(knn) - val(kn)) / h_nn
    first = jnp.where(knn < T, _pchip_edge(hn, h_nn, dn, d_nn), dn)
    h_pp = jnp.where(kpp >= 0, kp - kpp, 1).astype(y.dtype)
    d_pp = (val(kp) - val(kpp)) / h_pp
    last = jnp.where(kpp >= 0, _pchip_edge(hp, h_pp, dp, d_pp), dp)
    slope = jnp.where(has_p & has_n, interior, jnp.where(has_n, first, jnp.where(has_p, last, 0.0)))
    slope = jnp.where(n_known >= 2, slope, 0.0)
    # Hermite cubic between the surrounding knots for the missing samples
    a, b = prev_at, next_at
    inside = (a >= 0) & (b < T) & ~known
    h = jnp.where(inside, b - a, 1).astype(y.dtype)
    s = (t - a).astype(y.dtype) / h
    ma = slope[jnp.clip(a, 0, T - 1)]
    mb = slope[jnp.clip(b, 0, T - 1)]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s**2 * (3 - 2 * s)
    h11 = s**2 * (s - 1)
    cubic = h00 * val(a) + h10 * h * ma + h01 * val(b) + h11 * h * mb
    held = jnp.where(a >= 0, val(a), val(b))
    return jnp.where(known, y, jnp.where(inside, cubic, held))


@jax.jit
def _pchip_fill(x):
    return jax.vmap(_pchip_column, in_axes=1, out_axes=1)(x)


def pchip_fill(x) -> jax.Array:
    """Fill NaN gaps by shape-preserving PCHIP (Fritsch & Carlson 1980), per column.

    Interior gaps get the piecewise cubic Hermite interpolant through the known
    samples (at integer times), with scipy ``PchipInterpolator``'s slopes; leading
    and trailing gaps are held at the nearest known value. A column with a single
    known sample is constant.

    Args:
      x: ``(T, d)`` (or ``(T,)``) with NaN for missing samples; every column needs at
        least one known sample.

    Returns:
      Array of ``x``'s shape without NaN.
    """
    squeeze = jnp.ndim(x) == 1
    x = as_series(x, "x", allow_nan=True)
    if is_concrete(x) and bool(jnp.isnan(x).all(axis=0).any()):
        raise ValueError("x has a column with no known sample; pchip_fill needs at least one")
    out = _pchip_fill(x)
    return out[:, 0] if squeeze else out


def _check_demos(demos):
    demos = as_batch(demos, "demos", allow_nan=True, min_series=2)
    if is_concrete(demos) and bool(jnp.isnan(demos).all(axis=1).any()):
        raise ValueError("a demo has a dimension with no known sample")
    return demos


def generalize_interpolated(
    demos, *, per_dim: bool = True, band=None, eps: float = DEFAULT_EPS, smooth_window: int = 5
) -> GeneralizeResult:
    """Interpolation approach (2.5.1, Fig. 2.9): PCHIP-fill each demo, then generalize.

    Args as :func:`hrijax.soft_dtw.generalize`; ``demos`` ``(N, T, d)`` may hold NaN.
    """
    demos = _check_demos(demos)
    check_positive(eps, "eps")
    smooth_window = check_int(smooth_window, "smooth_window", minimum=1)
    filled = jax.vmap(_pchip_fill)(demos)
    b = _engine.band_value(band, demos.shape[1], demos.shape[1])
    return _generalize_core(filled, b, jnp.asarray(eps, demos.dtype), per_dim, smooth_window)


def _mdtw_block(raw, band):
    """M-DTW for one block of dims ``(N, T, k)`` (NaN = missing) -> aligned ``(N, T, k)``."""
    T = raw.shape[1]
    filled = jax.vmap(_pchip_fill)(raw)
    missing = jnp.isnan(raw).any(axis=2)  # (N, T) interpolated samples
    template, res = template_paths(filled, band)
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

    aligned = jax.vmap(warp_one)(res.path, missing, raw)
    return aligned, template


@partial(jax.jit, static_argnames=("per_dim", "smooth_window"))
def _mdtw_core(raw, band, eps, per_dim, smooth_window):
    aligned, template = align_blocks(_mdtw_block, raw, band, per_dim)
    mean = _weighted_average(aligned, eps)  # NaN where no demo has data
    mean = jnp.where(jnp.isnan(mean).all(axis=0, keepdims=True), 0.0, mean)
    mean = _pchip_fill(mean)
    return GeneralizeResult(_moving_average(mean, smooth_window), mean, aligned, template)


def generalize_mdtw(
    demos, *, per_dim: bool = True, band=None, eps: float = DEFAULT_EPS, smooth_window: int = 5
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

    Args as :func:`generalize_interpolated`. ``aligned`` in the result holds NaN
    where a warped demo had no data.
    """
    demos = _check_demos(demos)
    check_positive(eps, "eps")
    smooth_window = check_int(smooth_window, "smooth_window", minimum=1)
    b = _engine.band_value(band, demos.shape[1], demos.shape[1])
    return _mdtw_core(demos, b, jnp.asarray(eps, demos.dtype), per_dim, smooth_window)
