"""Anti-diagonal dynamic programming shared by DTW and soft-DTW.

The accumulated cost of eq. 2.7 is computed one anti-diagonal ``k = i + j`` at a
time, so each loop step is a vector operation over the rows ``i`` (and, under
``vmap``, over pairs). Costs are laid out "skewed": ``S[k, i] = D[i, k - i]``,
``(K, n)`` with ``K = n + m - 1``, cells outside the matrix, the band or the
lengths set to ``BIG``. Diagonals are carried padded with one leading ``BIG`` so the
three predecessors are plain slices (no concatenate inside the loop, which measured
2-4x slower on XLA CPU; ``benchmarks/bench_dtw.py`` times the kernel):

* up   ``(i-1, j)``   -> ``prev1[:-1]``
* left ``(i, j-1)``   -> ``prev1[1:]``
* diag ``(i-1, j-1)`` -> ``prev2[:-1]``
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax

BIG = 1e30  # stands for +inf: finite, so sums and where() stay NaN-free


def _allowed(i, j, n_eff, m_eff, band):
    inside = (i < n_eff) & (j < m_eff)
    up = jnp.maximum(0, n_eff - m_eff) + band
    right = jnp.maximum(0, m_eff - n_eff) + band
    return inside & (i - j <= up) & (j - i <= right)


def valid_mask(n: int, m: int, n_eff, m_eff, band):
    """``(n, m)`` cells allowed by the lengths and the Sakoe-Chiba band.

    A cell ``(i, j)`` is allowed when ``i < n_eff``, ``j < m_eff`` and
    ``i - j <= max(0, n_eff - m_eff) + band``, ``j - i <= max(0, m_eff - n_eff) + band``
    (the band widened by the length difference so a path always exists; the
    convention of dtaidistance's ``window = band + 1``). ``band`` may be traced.
    """
    return _allowed(jnp.arange(n)[:, None], jnp.arange(m)[None, :], n_eff, m_eff, band)


def skew(D, valid):
    """``(n, m)`` costs and mask -> ``(K, n)`` skewed costs with ``BIG`` outside."""
    n, m = D.shape
    k = jnp.arange(n + m - 1)[:, None]
    i = jnp.arange(n)[None, :]
    j = k - i
    inside = (j >= 0) & (j < m)
    jc = jnp.clip(j, 0, m - 1)
    ok = inside & valid[i, jc]
    return jnp.where(ok, D[i, jc], BIG), ok


def unskew(A):
    """``(K, n)`` skewed values -> ``(n, m)`` with ``m = K - n + 1``."""
    K, n = A.shape
    m = K - n + 1
    i = jnp.arange(n)[:, None]
    j = jnp.arange(m)[None, :]
    return A[i + j, i]


def _initial(n, dtype, batch=()):
    prev1 = jnp.full((*batch, n + 1), BIG, dtype)
    prev2 = prev1.at[..., 0].set(0.0)  # the virtual cell (-1, -1) that starts every path
    return prev1, prev2


def _hard_step(s_k, prev1, prev2):
    best = jnp.minimum(jnp.minimum(prev1[..., :-1], prev1[..., 1:]), prev2[..., :-1])
    new = jnp.minimum(s_k + best, BIG)
    return prev1.at[..., 1:].set(new)


def hard_accumulate(S):
    """Accumulated DTW cost for every skewed cell, ``(K, *b, n)`` (eq. 2.7)."""
    n = S.shape[-1]
    prev1, prev2 = _initial(n, S.dtype, S.shape[1:-1])

    def body(carry, s_k):
        p1, p2 = carry
        new = _hard_step(s_k, p1, p2)
        return (new, p1), new[..., 1:]

    _, acc = lax.scan(body, (prev1, prev2), S)
    return acc


def _frechet_step(s_k, prev1, prev2):
    """The discrete Frechet recursion: ``max(D(i, j), min(up, left, diag))``."""
    best = jnp.minimum(jnp.minimum(prev1[..., :-1], prev1[..., 1:]), prev2[..., :-1])
    new = jnp.minimum(jnp.maximum(s_k, best), BIG)
    return prev1.at[..., 1:].set(new)


def hard_value(S, k_target, i_target, step=_hard_step):
    """Accumulated cost at one cell, without storing the matrix (fast path).

    ``step``: the recursion, DTW's sum (default) or :func:`_frechet_step`'s max.
    """
    K, n = S.shape
    prev1, prev2 = _initial(n, S.dtype)

    def body(k, carry):
        p1, p2, out = carry
        new = step(S[k], p1, p2)
        out = jnp.where(k == k_target, new[1 + i_target], out)
        return new, p1, out

    _, _, out = lax.fori_loop(0, K, body, (prev1, prev2, jnp.asarray(BIG, S.dtype)))
    return out


def _softmin3(a, b, c, gamma):
    """``-gamma log(e^{-a/gamma} + e^{-b/gamma} + e^{-c/gamma})`` with two exps.

    Sorted so the smallest term is ``exp(0) = 1``: ``lo - gamma log1p(e1 + e2)``.
    """
    ab_lo, ab_hi = jnp.minimum(a, b), jnp.maximum(a, b)
    lo = jnp.minimum(ab_lo, c)
    hi = jnp.maximum(ab_hi, c)
    mid = jnp.maximum(ab_lo, jnp.minimum(ab_hi, c))  # median of three, no cancellation
    inv = 1.0 / gamma  # one scalar division: per-cell divides are several times a multiply
    return lo - gamma * jnp.log1p(jnp.exp((lo - mid) * inv) + jnp.exp((lo - hi) * inv))


def soft_accumulate(S, gamma):
    """Soft-DTW accumulated costs ``R`` (Cuturi & Blondel 2017, Alg. 1), ``(K, *b, n)``.

    ``S`` is ``(K, n)`` for one pair or ``(K, B, n)`` for B pairs (``gamma`` scalar).
    """
    n = S.shape[-1]
    prev1, prev2 = _initial(n, S.dtype, S.shape[1:-1])

    def body(carry, s_k):
        p1, p2 = carry
        best = _softmin3(p1[..., :-1], p1[..., 1:], p2[..., :-1], gamma)
        new = p1.at[..., 1:].set(jnp.minimum(s_k + best, BIG))
        return (new, p1), new[..., 1:]

    _, R = lax.scan(body, (prev1, prev2), S)
    return R


def soft_weight(e, g, r, gamma):
    """A successor's share ``e * exp((G - R) / gamma)`` of a cell's ``E`` (Alg. 2):
    ``G`` is the successor's soft minimum of its predecessors, ``R`` the cell's value;
    the exponent is <= 0 (clamped against rounding)."""
    return e * jnp.exp(jnp.minimum((g - r) * (1.0 / gamma), 0.0))


def soft_backward(S, R, valid, gamma, k_target, i_target):
    """``dR[target] / dD`` in skewed layout (Cuturi & Blondel 2017, Alg. 2).

    ``E[i, j] = sum_s E[s] exp((R[s] - D[s] - R[i, j]) / gamma)`` over the successors
    ``s`` in ``{(i+1, j), (i, j+1), (i+1, j+1)}``; the exponent is the weight of
    ``(i, j)`` in ``s``'s soft minimum, so it is <= 0 and the recursion is stable.
    Excluded cells carry ``G = -BIG`` (successor side) and ``R = BIG`` (own side), so
    their weights underflow to exactly 0 without masks in the loop.
    Arrays are ``(K, *b, n)``; ``k_target``, ``i_target`` have shape ``b``.
    """
    K, n = S.shape[0], S.shape[-1]
    batch = S.shape[1:-1]
    G = jnp.where(valid, R - S, -BIG)  # soft minimum of each cell's predecessors
    R = jnp.where(valid, R, BIG)
    e0 = jnp.zeros((*batch, n + 1), S.dtype)  # padded at the end: the last entry stays the pad
    g0 = jnp.full((*batch, n + 1), -BIG, S.dtype)
    is_target_row = jnp.arange(n).reshape((1,) * len(batch) + (n,)) == jnp.reshape(
        i_target, (*batch, 1)
    )
    k_target = jnp.reshape(k_target, (*batch, 1))

    def body(carry, xs):
        e1, g1, e2, g2 = carry  # diagonals k+1 and k+2
        k, r_k, g_k = xs
        e_k = (
            soft_weight(e1[..., 1:], g1[..., 1:], r_k, gamma)
            + soft_weight(e1[..., :-1], g1[..., :-1], r_k, gamma)
            + soft_weight(e2[..., 1:], g2[..., 1:], r_k, gamma)
        )
        e_k = jnp.where((k == k_target) & is_target_row, 1.0, e_k)
        return (e1.at[..., :-1].set(e_k), g1.at[..., :-1].set(g_k), e1, g1), e_k

    ks = jnp.arange(K)
    _, E = lax.scan(body, (e0, g0, e0, g0), (ks, R, G), reverse=True)
    return E


def skew_batched(D):
    """``(B, n, m)`` costs (``BIG`` outside) -> ``(K, B, n)`` skewed, by a gather."""
    B, n, m = D.shape
    k = jnp.arange(n + m - 1)[:, None]
    i = jnp.arange(n)[None, :]
    j = k - i
    inside = (j >= 0) & (j < m)
    S = D[:, i, jnp.clip(j, 0, m - 1)]  # (B, K, n)
    return jnp.where(inside[:, None, :], jnp.swapaxes(S, 0, 1), BIG)


def unskew_batched(A, m: int):
    """``(K, B, n)`` skewed -> ``(B, n, m)``."""
    n = A.shape[2]
    i = jnp.arange(n)[:, None]
    j = jnp.arange(m)[None, :]
    return jnp.moveaxis(A[i + j, :, i], 2, 0)


def backtrack(acc, n_eff, m_eff):
    """Optimal warping path from skewed accumulated costs.

    Starts at ``(n_eff - 1, m_eff - 1)`` and steps to the cheapest of the diagonal,
    up and left predecessors (ties in that order, as tslearn). Returns a ``(K, 2)``
    int array whose first ``length`` rows are the path from ``(0, 0)``, the rest
    ``-1``, and ``length``.
    """
    K, n = acc.shape
    m = K - n + 1

    def at(i, j):
        ok = (i >= 0) & (j >= 0) & (i < n) & (j < m)
        return jnp.where(ok, acc[jnp.clip(i + j, 0, K - 1), jnp.clip(i, 0, n - 1)], 2 * BIG)

    def cheapest(i, j):
        return jnp.argmin(jnp.stack([at(i - 1, j - 1), at(i - 1, j), at(i, j - 1)]))

    return _walk(cheapest, K, n_eff, m_eff)


def backtrack_moves(moves, n_eff, m_eff):
    """:func:`backtrack` from the moves the DP kept: ``moves`` ``(K, n)`` skewed int,
    each cell's cheapest predecessor (0 the diagonal, 1 up, 2 left)."""
    K, n = moves.shape

    def stored(i, j):
        return moves[jnp.clip(i + j, 0, K - 1), jnp.clip(i, 0, n - 1)]

    return _walk(stored, K, n_eff, m_eff)


def _walk(move_at, K, n_eff, m_eff):
    """Follow ``move_at(i, j)`` (0 diagonal, 1 up, 2 left) from the last cell to
    ``(0, 0)``; the ``(K, 2)`` path from ``(0, 0)`` padded with ``-1``, and its length."""

    def body(carry, _):
        i, j, done = carry
        point = jnp.where(done, -1, jnp.stack([i, j]))
        move = move_at(i, j)
        di = jnp.where(move == 2, 0, 1)
        dj = jnp.where(move == 1, 0, 1)
        finished = done | ((i == 0) & (j == 0))
        ni = jnp.where(finished, i, i - di)
        nj = jnp.where(finished, j, j - dj)
        return (ni, nj, finished), point

    start = (jnp.asarray(n_eff - 1), jnp.asarray(m_eff - 1), jnp.asarray(False))
    _, rev = lax.scan(body, start, None, length=K)
    length = jnp.sum(rev[:, 0] >= 0)
    idx = length - 1 - jnp.arange(K)
    path = jnp.where((idx >= 0)[:, None], rev[jnp.clip(idx, 0, K - 1)], -1)
    return path.astype(jnp.int32), length.astype(jnp.int32)


def _from_squared(sq, metric: str, safe: bool = True):
    """Squared distances -> the local cost; with ``safe`` the sqrt has gradient 0 at
    coincidence (twice the cost: the hard-DTW kernel, never differentiated, skips it)."""
    if metric == "sqeuclidean":
        return sq
    if metric == "euclidean" and not safe:
        return jnp.sqrt(sq)
    if metric == "euclidean":
        pos = sq > 0
        return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
    raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")


def pair_cost(x, y, metric: str):
    """Local costs ``(n, m)`` between the samples of ``x (n, d)`` and ``y (m, d)``.

    ``"euclidean"`` is eq. 2.5, ``||a_i - b_j||`` (gradient 0 where a_i = b_j);
    ``"sqeuclidean"`` its square (the soft-DTW literature's and tslearn's choice).
    """
    diff = x[:, None, :] - y[None, :, :]
    return _from_squared(jnp.sum(diff * diff, axis=-1), metric)


def cast_lengths(x, y, lengths):
    """``lengths`` (None or a pair) -> two int scalars, validated when concrete."""
    from hrijax._checks import is_concrete

    n, m = x.shape[0], y.shape[0]
    if lengths is None:
        return jnp.asarray(n), jnp.asarray(m)
    if len(lengths) != 2:
        raise ValueError(f"lengths must be a pair (len_x, len_y), got {lengths!r}")
    ne, me = (jnp.asarray(v) for v in lengths)
    for v, name, cap in ((ne, "lengths[0]", n), (me, "lengths[1]", m)):
        if v.ndim != 0 or not jnp.issubdtype(v.dtype, jnp.integer):
            raise ValueError(f"{name} must be an integer scalar, got {v!r}")
        if is_concrete(v) and not 1 <= int(v) <= cap:
            raise ValueError(f"{name} must lie in [1, {cap}], got {int(v)}")
    return ne, me


def check_length(length, T: int, name: str = "length"):
    """``None`` or an integer scalar (may be traced) in ``[1, T]`` (checked when
    concrete): the valid length of series padded to ``T`` samples."""
    from hrijax._checks import is_concrete

    if length is None:
        return None
    v = jnp.asarray(length)
    if v.ndim != 0 or not jnp.issubdtype(v.dtype, jnp.integer):
        raise ValueError(f"{name} must be None or an integer scalar, got {length!r}")
    if is_concrete(v) and not 1 <= int(v) <= T:
        raise ValueError(f"{name} must lie in [1, {T}] (the padded length), got {int(v)}")
    return v


def past(T: int, length):
    """``(T,)`` bool: the samples from ``length`` on (a padded series' padding)."""
    return jnp.arange(T) >= length


def pad_past(series, n_plus_m: int):
    """``[(xs (..., T, d), length)]`` -> each ``xs`` with its samples from ``length`` on
    (a traced int; NaN there is allowed) set to one value for all, ``P = 4 (M + 1)(n +
    m) d + 1`` with ``M`` the largest ``|x|`` before the lengths and ``n + m`` the
    longest pair's summed length: every cost between a sample and the padding then
    exceeds the cost of any warping path through the samples (``n + m`` cells of at
    most ``d (2M)^2``, squared, or ``sqrt(d) 2M``, Euclidean), while two padding samples
    cost exactly 0 (P's square stays finite in float32 up to ``M`` of about 1e12).

    Two series so padded, both with at least one padding sample (or both with none),
    have the DTW distance of their first ``n_e``, ``m_e`` samples, exactly: the optimal
    path runs through the samples to ``(n_e - 1, m_e - 1)``, then to the last cell
    through padding alone, at cost 0, and leaves the first block only there (every
    other way crosses a sample-padding cell, dearer than any path through the
    samples); its rows up to ``(n_e - 1, m_e - 1)`` are those of the unpadded pair,
    ties broken alike. So the fast full-length kernels serve padded series of traced
    lengths."""
    masked = [(xs, past(xs.shape[-2], length)[:, None]) for xs, length in series]
    top = jnp.max(jnp.stack([jnp.max(jnp.where(m, 0.0, jnp.abs(xs))) for xs, m in masked]))
    level = lax.stop_gradient(4.0 * (top + 1.0) * n_plus_m * series[0][0].shape[-1] + 1.0)
    return [jnp.where(m, level.astype(xs.dtype), xs) for xs, m in masked]


def band_value(band, n, m):
    """``None`` -> no constraint; else a non-negative int (may be traced)."""
    from hrijax._checks import is_concrete

    if band is None:
        return jnp.asarray(n + m)
    b = jnp.asarray(band)
    if b.ndim != 0 or not jnp.issubdtype(b.dtype, jnp.integer):
        raise ValueError(f"band must be None or a non-negative integer, got {band!r}")
    if is_concrete(b) and int(b) < 0:
        raise ValueError(f"band must be None or a non-negative integer, got {int(b)}")
    return b


def band_args(band, n, m):
    """``(band_value(band, n, m), static_band(band, n, m))``: the band as the jitted
    cores take it, traced value and static row bound together."""
    return band_value(band, n, m), static_band(band, n, m)


def batched_costs(
    xs, ys, n_eff, m_eff, band, metric: str = "euclidean", layout: str = "nmb", y_weight=None
):
    """Local costs (``metric`` as :func:`pair_cost`) of B pairs, ``BIG`` outside.

    ``xs (B, n, d)``, ``ys (B, m, d)``; ``n_eff``, ``m_eff`` ``(B,)``; ``band`` scalar.
    ``layout="nmb"`` gives ``(n, m, B)`` (pairs minor: every anti-diagonal cell of all
    pairs is one contiguous ``B``-vector, for :func:`batched_hard_values`);
    ``"bnm"`` gives ``(B, n, m)`` (for :func:`skew_batched`, differentiable with a safe
    sqrt; ``"nmb"`` uses the plain sqrt). Differences are taken
    with d leading, so the reduction over d vectorizes along the minor axis.
    ``y_weight`` ``(B, m)`` optionally scales each sample's cost (0: the sample is
    missing and costs nothing).
    """
    if layout == "nmb":
        xt, yt = jnp.transpose(xs, (2, 1, 0)), jnp.transpose(ys, (2, 1, 0))  # (d, n, B)
        sq = jnp.sum((xt[:, :, None, :] - yt[:, None, :, :]) ** 2, axis=0)
        i, j = jnp.arange(sq.shape[0])[:, None, None], jnp.arange(sq.shape[1])[None, :, None]
        ne, me = n_eff[None, None, :], m_eff[None, None, :]
    elif layout == "bnm":
        xt, yt = jnp.transpose(xs, (2, 0, 1)), jnp.transpose(ys, (2, 0, 1))  # (d, B, n)
        sq = jnp.sum((xt[:, :, :, None] - yt[:, :, None, :]) ** 2, axis=0)
        i, j = jnp.arange(sq.shape[1])[None, :, None], jnp.arange(sq.shape[2])[None, None, :]
        ne, me = n_eff[:, None, None], m_eff[:, None, None]
    else:
        raise ValueError(f"layout must be 'nmb' or 'bnm', got {layout!r}")
    cost = _from_squared(sq, metric, safe=layout == "bnm")
    if y_weight is not None:
        cost = cost * (y_weight.T[None] if layout == "nmb" else y_weight[:, None, :])
    return jnp.where(_allowed(i, j, ne, me, band), cost, BIG)


def blocks(n, m, n_blocks, band=None):
    """Split the ``K = n + m - 1`` anti-diagonals into runs ``[k0, k1)``, each with the
    static row range ``[lo, hi)`` that holds its cells plus one row on either side
    (rows ``i`` with ``0 <= k - i < m``; the extra rows are outside the matrix within
    the run, so a stale pad entry next to them never reaches a real cell).

    ``band``: the Sakoe-Chiba half-width as a static int (``None``: no band), which
    narrows each run to the rows its diagonals have inside the band (``(k - right) / 2
    <= i <= (k + up) / 2``, :func:`_allowed`'s widened band), plus one row on either
    side that lies outside the band within the run: the same cells, the same values,
    and the cost of a banded DTW shrinks with the band (about ``K (band + run / 2)``
    cells instead of ``K n``).
    """
    K = n + m - 1
    edges = [round(b * K / n_blocks) for b in range(n_blocks + 1)]
    out = []
    for k0, k1 in zip(edges[:-1], edges[1:], strict=True):
        if k1 <= k0:
            continue
        lo, hi = max(0, k0 - m), min(n, k1 + 1)
        if band is not None:
            up, right = max(0, n - m) + band, max(0, m - n) + band
            lo = max(lo, -((right - k0) // 2) - 1)  # ceil((k0 - right) / 2) - 1
            hi = min(hi, (k1 - 1 + up) // 2 + 2)
        out.append((k0, k1, lo, hi))
    return out


def static_band(band, n, m):
    """A band as the user gave it (``None``, an int, or an integer array) as a Python
    int for :func:`blocks`' row ranges when its value is known without tracing (a
    Python or NumPy int, or a concrete array) and narrower than the matrix, else
    ``None`` (then every row is swept: the same values)."""
    from hrijax._checks import is_concrete

    if band is None or not is_concrete(band) or np.ndim(band) != 0:
        return None
    value = int(band)
    return value if 0 <= value < n + m - 1 else None


def batched_hard_values(D, n_eff, m_eff, n_blocks: int = 8):
    """DTW values of B pairs from ``(n, m, B)`` costs (eq. 2.7), ``(B,)``.

    Anti-diagonal DP over all pairs at once; each step gathers the diagonal's
    contiguous ``B``-vectors from the flat ``(n m, B)`` costs (flat index
    ``k + i (m - 1)``), so no skewed copy of the costs is ever made. The diagonals run
    in ``n_blocks`` runs (:func:`blocks`), each on only the rows it touches: at
    ``n = m`` about 60 % of the cells of the full ``(K, n)`` sweep with 8 runs (more
    runs, fewer cells but more loops to compile).
    """
    n, m, B = D.shape
    # materialize the costs once: without the barrier XLA may fuse their computation
    # into the loop's gather and recompute them at every step
    flat = lax.optimization_barrier(D).reshape(n * m, B)
    k_target = n_eff + m_eff - 2
    i_target = n_eff - 1
    p1 = jnp.full((n + 1, B), BIG, D.dtype)
    p2 = p1.at[0].set(0.0)
    out = jnp.full((B,), BIG, D.dtype)
    for k0, k1, lo, hi in blocks(n, m, n_blocks):
        rows = lo + jnp.arange(hi - lo)
        row_target = jnp.clip(i_target - lo, 0, hi - lo - 1)[None, :]
        target_here = (i_target >= lo) & (i_target < hi)

        def body(k, carry, rows=rows, row_target=row_target, target_here=target_here):
            q1, q2, out = carry
            j = k - rows
            inside = (j >= 0) & (j < m)
            s = flat[jnp.clip(k + rows * (m - 1), 0, n * m - 1)]
            s = jnp.where(inside[:, None], s, BIG)
            best = jnp.minimum(jnp.minimum(q1[:-1], q1[1:]), q2[:-1])
            new = jnp.minimum(s + best, BIG)
            got = jnp.take_along_axis(new, row_target, axis=0)[0]
            out = jnp.where((k == k_target) & target_here, got, out)
            return q1.at[1:].set(new), q1, out

        sl = slice(lo, hi + 1)  # the rows' entries and the pad before them
        q1, q2, out = lax.fori_loop(k0, k1, body, (p1[sl], p2[sl], out))
        p1, p2 = p1.at[sl].set(q1), p2.at[sl].set(q2)
    return out
