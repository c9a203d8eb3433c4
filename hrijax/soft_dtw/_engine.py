"""Anti-diagonal dynamic programming shared by DTW and soft-DTW.

The accumulated cost of eq. 2.7 is computed one anti-diagonal ``k = i + j`` at a
time, so each loop step is a vector operation over the rows ``i`` (and, under
``vmap``, over pairs). Costs are laid out "skewed": ``S[k, i] = D[i, k - i]``,
``(K, n)`` with ``K = n + m - 1``, cells outside the matrix, the band or the
lengths set to ``BIG``. Diagonals are carried padded with one leading ``BIG`` so the
three predecessors are plain slices (see PERF_NOTES.md):

* up   ``(i-1, j)``   -> ``prev1[:-1]``
* left ``(i, j-1)``   -> ``prev1[1:]``
* diag ``(i-1, j-1)`` -> ``prev2[:-1]``
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

BIG = 1e30  # stands for +inf: finite, so sums and where() stay NaN-free


def valid_mask(n: int, m: int, n_eff, m_eff, band):
    """``(n, m)`` cells allowed by the lengths and the Sakoe-Chiba band.

    A cell ``(i, j)`` is allowed when ``i < n_eff``, ``j < m_eff`` and
    ``i - j <= max(0, n_eff - m_eff) + band``, ``j - i <= max(0, m_eff - n_eff) + band``
    (the band widened by the length difference so a path always exists; the
    convention of dtaidistance's ``window = band + 1``). ``band`` may be traced.
    """
    i = jnp.arange(n)[:, None]
    j = jnp.arange(m)[None, :]
    inside = (i < n_eff) & (j < m_eff)
    up = jnp.maximum(0, n_eff - m_eff) + band
    right = jnp.maximum(0, m_eff - n_eff) + band
    return inside & (i - j <= up) & (j - i <= right)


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


def _initial(n, dtype):
    prev1 = jnp.full((n + 1,), BIG, dtype)
    prev2 = prev1.at[0].set(0.0)  # the virtual cell (-1, -1) that starts every path
    return prev1, prev2


def _hard_step(s_k, prev1, prev2):
    best = jnp.minimum(jnp.minimum(prev1[:-1], prev1[1:]), prev2[:-1])
    new = jnp.minimum(s_k + best, BIG)
    return prev1.at[1:].set(new)


def hard_accumulate(S):
    """Accumulated DTW cost for every skewed cell, ``(K, n)`` (eq. 2.7)."""
    K, n = S.shape
    prev1, prev2 = _initial(n, S.dtype)

    def body(carry, s_k):
        p1, p2 = carry
        new = _hard_step(s_k, p1, p2)
        return (new, p1), new[1:]

    _, acc = lax.scan(body, (prev1, prev2), S)
    return acc


def hard_value(S, k_target, i_target):
    """Accumulated DTW cost at one cell, without storing the matrix (fast path)."""
    K, n = S.shape
    prev1, prev2 = _initial(n, S.dtype)

    def body(k, carry):
        p1, p2, out = carry
        new = _hard_step(S[k], p1, p2)
        out = jnp.where(k == k_target, new[1 + i_target], out)
        return new, p1, out

    _, _, out = lax.fori_loop(0, K, body, (prev1, prev2, jnp.asarray(BIG, S.dtype)))
    return out


def _softmin3(a, b, c, gamma):
    lo = jnp.minimum(jnp.minimum(a, b), c)
    z = jnp.exp(-(a - lo) / gamma) + jnp.exp(-(b - lo) / gamma) + jnp.exp(-(c - lo) / gamma)
    return lo - gamma * jnp.log(z)


def soft_accumulate(S, gamma):
    """Soft-DTW accumulated costs ``R`` (Cuturi & Blondel 2017, Alg. 1), ``(K, n)``."""
    K, n = S.shape
    prev1, prev2 = _initial(n, S.dtype)

    def body(carry, s_k):
        p1, p2 = carry
        best = _softmin3(p1[:-1], p1[1:], p2[:-1], gamma)
        new = p1.at[1:].set(jnp.where(s_k >= BIG, BIG, jnp.minimum(s_k + best, BIG)))
        return (new, p1), new[1:]

    _, R = lax.scan(body, (prev1, prev2), S)
    return R


def soft_backward(S, R, valid, gamma, k_target, i_target):
    """``dR[target] / dD`` in skewed layout (Cuturi & Blondel 2017, Alg. 2).

    ``E[i, j] = sum_s E[s] exp((R[s] - D[s] - R[i, j]) / gamma)`` over the successors
    ``s`` in ``{(i+1, j), (i, j+1), (i+1, j+1)}``; the exponent is the weight of
    ``(i, j)`` in ``s``'s soft minimum, so it is <= 0 and the recursion is stable.
    """
    K, n = S.shape
    G = jnp.where(valid, R - S, -BIG)  # soft minimum of each cell's predecessors
    zeros = jnp.zeros((n + 1,), S.dtype)
    fill = jnp.full((n + 1,), -BIG, S.dtype)
    no = jnp.zeros((n + 1,), bool)

    def body(carry, xs):
        e1, g1, v1, e2, g2, v2 = carry  # diagonals k+1 and k+2, padded at the end
        k, r_k, g_k, v_k = xs

        def w(e, g, v):
            expo = jnp.where(v, (g - r_k) / gamma, -jnp.inf)
            return e * jnp.exp(jnp.minimum(expo, 0.0))

        e_k = w(e1[1:], g1[1:], v1[1:]) + w(e1[:-1], g1[:-1], v1[:-1]) + w(e2[1:], g2[1:], v2[1:])
        rows = jnp.arange(n)
        e_k = jnp.where((k == k_target) & (rows == i_target), 1.0, e_k)
        e_k = jnp.where(v_k, e_k, 0.0)
        pad = lambda a, c: jnp.concatenate([a, jnp.asarray([c], a.dtype)])  # noqa: E731
        new = (pad(e_k, 0.0), pad(g_k, -BIG), pad(v_k, False))
        return (*new, e1, g1, v1), e_k

    ks = jnp.arange(K)
    _, E = lax.scan(body, (zeros, fill, no, zeros, fill, no), (ks, R, G, valid), reverse=True)
    return E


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

    def body(carry, _):
        i, j, done = carry
        point = jnp.where(done, -1, jnp.stack([i, j]))
        cand = jnp.stack([at(i - 1, j - 1), at(i - 1, j), at(i, j - 1)])
        move = jnp.argmin(cand)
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


def pair_cost(x, y, metric: str):
    """Local costs ``(n, m)`` between the samples of ``x (n, d)`` and ``y (m, d)``.

    ``"euclidean"`` is eq. 2.5, ``||a_i - b_j||`` (gradient 0 where a_i = b_j);
    ``"sqeuclidean"`` its square (the soft-DTW literature's and tslearn's choice).
    """
    diff = x[:, None, :] - y[None, :, :]
    sq = jnp.sum(diff * diff, axis=-1)
    if metric == "sqeuclidean":
        return sq
    if metric == "euclidean":
        pos = sq > 0
        return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
    raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")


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
