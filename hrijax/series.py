"""Series utilities shared across hrijax: resampling, smoothing, missing data.

Time series are ``(T, d)`` arrays (``(T,)`` is accepted and returned as such);
missing samples are ``NaN``, the library's one missing-data convention. A mocap
dropout loses whole frames, so :func:`remove_segments` blanks all dimensions of a
time step (thesis 2.5.3). These functions know nothing of DTW: ``hrijax.sim`` and
``hrijax.gmm`` use them without importing ``hrijax.soft_dtw`` (which re-exports them).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax import _native, _random
from hrijax._checks import as_series, check_int, is_concrete

__all__ = [
    "missing_mask",
    "moving_average",
    "pchip_fill",
    "remove_segments",
    "time_normalize",
]


def check_window(window, name: str = "window") -> int:
    """``window`` as an odd int >= 1 (a centred moving average), else ``ValueError``."""
    window = check_int(window, name, minimum=1)
    if window % 2 == 0:
        raise ValueError(f"{name} must be odd so the average is centred, got {window}")
    return window


def moving_average(x, window: int) -> jax.Array:
    """Centred moving average (the thesis' "low pass" / "averaging" filter).

    Each sample becomes the mean of the ``window`` samples centred on it; near the
    ends the window shrinks to the samples that exist, so the ends are not pulled
    towards zero.

    Args:
      x: ``(T, d)`` (or ``(T,)``) finite series.
      window: odd int >= 1 (1 is the identity).

    Returns:
      Array of ``x``'s shape.
    """
    window = check_window(window, "window")
    squeeze = jnp.ndim(x) == 1
    x = as_series(x, "x")
    out = _moving_average(x, window)
    return out[:, 0] if squeeze else out


def _moving_average(x, window: int, length=None):
    """:func:`moving_average` of ``(T, d)``; with ``length`` (may be traced) that of
    the first ``length`` samples of a padded ``x``, the same numbers, padded (its
    samples from ``length`` on are not an average)."""
    h = window // 2
    T = x.shape[0]
    n = T if length is None else length
    c = jnp.concatenate([jnp.zeros((1, x.shape[1]), x.dtype), jnp.cumsum(x, axis=0)])
    t = jnp.arange(T)
    lo = jnp.clip(t - h, 0, n)
    hi = jnp.clip(t + h + 1, 0, n)
    count = hi - lo if length is None else jnp.maximum(hi - lo, 1)  # padding: no 0 / 0
    return (c[hi] - c[lo]) / count[:, None].astype(x.dtype)


def time_normalize(x, n_steps: int, *, length=None) -> jax.Array:
    """Resample a series to ``n_steps`` equally spaced samples (linear interpolation).

    Args:
      x: ``(T, d)`` (or ``(T,)``) series. n_steps: >= 2.
      length: optional valid length of a padded ``x`` (may be traced).

    Returns:
      ``(n_steps, d)`` (or ``(n_steps,)``).
    """
    n_steps = check_int(n_steps, "n_steps", minimum=2)
    squeeze = jnp.ndim(x) == 1
    x = as_series(x, "x")
    T = x.shape[0]
    L = T if length is None else jnp.asarray(length)
    s = jnp.linspace(0.0, 1.0, n_steps) * (L - 1)
    lo = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, T - 1)
    hi = jnp.clip(lo + 1, 0, L - 1)
    f = (s - lo.astype(s.dtype))[:, None].astype(x.dtype)
    out = (1 - f) * x[lo] + f * x[hi]
    return out[:, 0] if squeeze else out


def missing_mask(key, n_samples: int, gap_length: int, fraction: float) -> jax.Array:
    """Random ``(n_samples,)`` bool mask of removed samples (section 2.5.3).

    Exactly ``round(fraction * n_samples)`` samples are removed in patches of
    ``gap_length`` (the last one shorter if the count does not divide), placed at
    random without touching each other, so the largest gap is exactly
    ``gap_length`` ("the length of missing data indicates the size of the biggest
    gap"). Patches may lie at either end.

    Raises:
      ValueError: if the patches cannot fit apart (too large a fraction for the gap),
        or if ``0 < round(fraction * n_samples) < gap_length``: then no patch could be
        ``gap_length`` long and the largest gap would not be the one asked for.
    """
    n_samples, n_miss, gap_length = _mask_counts(n_samples, gap_length, fraction)
    if n_miss == 0:
        return jnp.zeros((n_samples,), bool)
    if not _padded_masks_apply(n_samples):
        return _mask_static(key, n_samples, n_miss, gap_length)
    return _padded_mask(key, n_samples, n_miss, gap_length)[:n_samples]


def _missing_masks_on_host(keys, n_samples: int, gap_length: int, fraction: float):
    """:func:`missing_mask` for each of ``keys (K, 2)``: ``(K, n_samples)`` NumPy bool,
    the same masks. Eager only: the padded masks are sliced on the host, where a
    ``vmap`` of :func:`missing_mask` compiles its slice for every ``n_samples``."""
    n_samples, n_miss, gap_length = _mask_counts(n_samples, gap_length, fraction)
    if n_miss == 0 or not _padded_masks_apply(n_samples):
        mask = jax.vmap(lambda k: missing_mask(k, n_samples, gap_length, fraction))(keys)
        return np.asarray(mask)
    padded = jax.vmap(lambda k: _padded_mask(k, n_samples, n_miss, gap_length))(keys)
    return np.asarray(padded)[:, :n_samples]


def _padded_masks_apply(n_samples: int) -> bool:
    """Whether :func:`_padded_mask` draws :func:`_mask_static`'s numbers: one sorting
    round of ``jax.random.permutation`` and partitionable threefry (else its draws at
    the padded length are not the short draws' prefixes)."""
    return n_samples + 1 <= _ONE_ROUND and _random.draws_are_prefixes()


def _padded_mask(key, n_samples: int, n_miss: int, gap_length: int):
    """:func:`_mask_core` at the padded length of ``n_samples``: its first
    ``n_samples`` entries are the mask."""
    size = _random.padded_length(n_samples + 1)  # 512 for every length up to 511
    args = (jnp.asarray(n_samples), jnp.asarray(n_miss), jnp.asarray(gap_length))
    return _mask_core(key, size, *args)


def _mask_counts(n_samples, gap_length, fraction):
    """:func:`missing_mask`'s arguments checked: ``(n_samples, n_miss, gap_length)``."""
    n_samples = check_int(n_samples, "n_samples", minimum=1)
    gap_length = check_int(gap_length, "gap_length", minimum=1)
    if gap_length > n_samples:
        raise ValueError(f"gap_length={gap_length} is longer than the series ({n_samples} samples)")
    if not 0.0 <= float(fraction) < 1.0:
        raise ValueError(f"fraction must lie in [0, 1), got {fraction!r}")
    n_miss = int(round(float(fraction) * n_samples))
    if n_miss == 0:
        return n_samples, 0, gap_length
    if n_miss < gap_length:
        raise ValueError(
            f"fraction={fraction!r} of {n_samples} samples removes {n_miss}, fewer than one "
            f"gap of gap_length={gap_length}: the largest gap could not equal gap_length. "
            f"Use at least {-(-gap_length * 100 // max(round(100 * float(fraction)), 1))} "
            "samples or a shorter gap_length"
        )
    n_patches = -(-n_miss // gap_length)
    n_keep = n_samples - n_miss
    if n_keep < n_patches - 1 or n_keep < 1:
        raise ValueError(
            f"cannot remove {n_miss} of {n_samples} samples in separate patches of "
            f"{gap_length}: lower fraction or raise gap_length"
        )
    return n_samples, n_miss, gap_length


def _mask_static(key, n_samples: int, n_miss: int, gap_length: int):
    """The placement with static counts (one compile per cell): ``n_patches`` patches
    of ``gap_length`` (the last one the rest) in random order, patch ``p`` after
    ``slots[p]`` kept samples, the slots distinct and sorted so patches stay apart."""
    n_patches, n_keep = -(-n_miss // gap_length), n_samples - n_miss
    lengths = np.full(n_patches, gap_length)
    lengths[-1] = n_miss - gap_length * (n_patches - 1)
    k_slots, k_order = jax.random.split(key)
    slots = jnp.sort(jax.random.choice(k_slots, n_keep + 1, (n_patches,), replace=False))
    lens = jax.random.permutation(k_order, jnp.asarray(lengths))
    starts = slots + jnp.concatenate([jnp.zeros(1, lens.dtype), jnp.cumsum(lens)[:-1]])
    t = jnp.arange(n_samples)[None, :]
    return jnp.any((t >= starts[:, None]) & (t < (starts + lens)[:, None]), axis=0)


# _mask_core's lengths padded to hrijax._random.padded_length: every length up to 511
# (chapter 2's demo lengths and its sensitivity's, 100-500) in one program (its three
# buckets 128, 256 and 512 compiled 3 x 0.7 s on this project's 2-core CPU; a mask takes
# microseconds)
# jax.random.permutation(key, n) sorts once by 32 random bits per element while
# 3 log(n) / log(2^32 - 1) <= 1, i.e. n <= 1625 (its shuffle's round count)
_ONE_ROUND = 1625


def _permutation_prefix(key, n, size: int):
    """``jax.random.permutation(key, n)`` for a traced ``n <= size <= 1625``, padded to a
    static ``(size,)``: its first ``n`` entries are the permutation, the rest ``n .. size-1``.

    The same numbers: JAX's shuffle sorts ``arange(n)`` by ``random.bits(subkey, (n,))``
    (one round at these sizes), and with partitionable threefry those bits are the
    first ``n`` of ``random.bits(subkey, (size,))``; the padding sorts last. Ties of two
    32-bit keys (probability ~ n^2 / 2^33) are broken by index here. The test suite
    checks the equality against ``jax.random.permutation`` itself.
    """
    sub = jax.random.split(key)[1]
    bits = jax.random.bits(sub, (size,), jnp.uint32)
    idx = jnp.arange(size)
    pad = idx >= n
    keys = jnp.where(pad, jnp.uint32(np.iinfo(np.uint32).max), bits)
    return lax.sort((keys, pad.astype(jnp.uint32), idx), num_keys=3)[2]


@partial(jax.jit, static_argnums=1)
def _mask_core(key, size: int, n_samples, n_miss, gap_length):
    """:func:`missing_mask` with the length and counts traced, padded to a static
    ``size >= n_samples + 1``: one compile per bucket of lengths (and batch shape). The
    ``(size,)`` mask is False from ``n_samples`` on; its first ``n_samples`` are the
    numbers of any other ``size`` (:func:`_permutation_prefix`)."""
    n_patches = (n_miss + gap_length - 1) // gap_length
    n_keep = n_samples - n_miss
    k_slots, k_order = jax.random.split(key)
    p = jnp.arange(size)
    # slots: choice(k_slots, n_keep + 1, (n_patches,), replace=False), sorted, padded
    slots = _permutation_prefix(k_slots, n_keep + 1, size)
    slots = jnp.sort(jnp.where(p < n_patches, slots, size))
    # lengths: gap_length each, the last one the rest, in random order; 0 beyond
    order = _permutation_prefix(k_order, n_patches, size)
    last = n_miss - gap_length * (n_patches - 1)
    lens = jnp.where(order == n_patches - 1, last, gap_length)
    lens = jnp.where(p < n_patches, lens, 0)
    starts = slots + jnp.cumsum(lens) - lens
    # +1 where a patch starts, -1 where it ends: the running sum is 1 inside a patch
    edges = jnp.zeros(size, jnp.int32)
    edges = edges.at[starts].add(1, mode="drop").at[starts + lens].add(-1, mode="drop")
    return jnp.cumsum(edges) > 0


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
    """PCHIP-fill ``(..., T)``, each row at integer times; ends held at nearest value:
    in C where the DTW kernels run (float32 on a CPU, :mod:`hrijax._native`;
    one custom call where this XLA version compiles into dozens of kernels: a chapter
    2 grid program 2-3 s less to compile), else in XLA."""
    if _native.available(y.dtype):
        return _native.pchip_rows(y, _pchip_rows_xla)
    return _pchip_rows_xla(y)


def _pchip_rows_xla(y):
    """:func:`_pchip_column` in XLA's operations, over any leading axes."""
    fill = _pchip_column_xla
    for _ in range(y.ndim - 1):
        fill = jax.vmap(fill)
    return fill(y)


def _pchip_column_xla(y):
    """One ``(T,)`` row of :func:`_pchip_column` in XLA's operations."""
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
    """:func:`pchip_fill` of ``(T, d)``, each column (one C call for all of them)."""
    return _pchip_column(x.T).T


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
