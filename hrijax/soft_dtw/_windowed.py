"""Soft-DTW and DTW of B pairs with the local costs computed inside the DP (no cost matrix).

The fast path behind :func:`~hrijax.soft_dtw.soft_dtw_barycenter`, whose objective is
the soft-DTW from one moving series ``z`` to fixed data. The anti-diagonal
recursion is :mod:`hrijax.soft_dtw._engine`'s, but the costs of diagonal ``k`` are
computed in the loop from a contiguous window of the data: with ``y`` reversed
and padded, ``y[k - i]`` for ``i = 0..n-1`` is the slice starting at
``n - 1 + m - 1 - k``. So there is no ``(B, n, m)`` cost array, no skewed copy of it
and no unskewing of the gradient: the backward recursion (Cuturi & Blondel 2017,
Alg. 2) accumulates ``d value / d z`` and ``<E, D>`` (for ``d value / d gamma``)
as it goes, from each cell's softmin shares of its predecessors that the forward
pass stored (two floats a cell instead of the accumulated cost; no exps in the
backward, and in float32 a gradient within 1e-6 of the float64 one where
recomputing ``exp((R_s - D_s - R) / gamma)`` from accumulated costs was off by up to
2e-3 on random walks). The diagonals run in blocks, each on only the rows its cells occupy
(:func:`~hrijax.soft_dtw._engine.blocks`), which skips most of the empty half of
the skewed layout. A value and its gradient at 20 pairs of 250 x 1 samples took
44 ms with :func:`~hrijax.soft_dtw.soft.batched_soft_dtw` and about 15 ms here (this
2-core CPU, float32; ``benchmarks/bench_dtw.py`` times the barycenter).

The data side ``ys``, ``y_weight`` is constant: its gradient is not computed (the
public wrapper stops it).

The hard DTW (:func:`dtw_to_data`, :func:`dtw_paths_to_data`) runs the same blocked
sweep with the min-plus recursion of eq. 2.7; for paths it keeps one int8 move per
cell (the cheapest predecessor) instead of the accumulated costs. Under ``vmap``
(generalization runs it per dimension and per problem) the rows stay in the vector
dimension: generalize's template selection and paths at 4 problems x 4 joints x 5
demos of 250 samples took 93-119 ms with the cost-matrix kernels and 31 ms here
(22 ms with 8 runs, which compile about 2 s longer per program).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from hrijax import _native
from hrijax.soft_dtw import _engine

__all__ = ["soft_dtw_to_data"]

# runs of anti-diagonals, each on the rows it touches: about 60 % of the cells of the
# full (K, n) layout at n = m with 8; more runs, more (small) loops to compile. A
# chapter 2 grid cell's soft barycenters (80 problems, 512-bit vectors) took 4.15 s
# with 8, 3.74 s with 10 (the same compile time) and 3.70 s with 12 (0.6 s more)
_N_BLOCKS = 10
# the hard DTW's runs: each costs about 0.5 s of compile per program; 4 ran a
# generalization at 7.6 ms per problem (8: 6.5 ms, 1: 10.3 ms) and compiled 1.9 s faster
_HARD_BLOCKS = 4


def check_dp_runs(dp_runs) -> int:
    """The public ``dp_runs`` argument (None: the default, 4) as the static int the
    cores take: the runs of anti-diagonals the hard DTW sweeps in XLA's loops, each on
    only the rows its cells occupy. The values are the same for any count; more runs
    sweep fewer cells (faster to run) and compile longer (each run is a loop of its
    own). The C kernel (:mod:`hrijax._native`) takes no runs."""
    if dp_runs is None:
        return _HARD_BLOCKS
    if isinstance(dp_runs, bool) or not isinstance(dp_runs, int) or dp_runs < 1:
        raise ValueError(f"dp_runs must be None or an int >= 1, got {dp_runs!r}")
    return dp_runs


def _runs_native(native: bool, zs, *data) -> bool:
    """Whether a kernel here runs in C (:mod:`hrijax._native`): asked for, and
    ``zs (B, n, d)`` and the data arrays all of one dtype the C takes."""
    same = all(jnp.dtype(a.dtype) == jnp.dtype(zs.dtype) for a in data)
    return native and same and _native.available(zs.dtype, zs.shape[-1])


def _reversed_windows(ys, y_weight, n):
    """``ys (B, m, d)``, ``y_weight (B, m)`` or None -> reversed, zero-padded by
    ``n - 1`` on both sides: ``(d, B, m + 2n - 2)`` and ``(B, m + 2n - 2)`` or None."""
    pad = n - 1
    yr = jnp.pad(jnp.flip(jnp.transpose(ys, (2, 0, 1)), -1), ((0, 0), (0, 0), (pad, pad)))
    if y_weight is None:
        return yr, None
    wr = jnp.pad(jnp.flip(_vmapped_axes_first(y_weight), -1), ((0, 0), (pad, pad)))
    return yr, wr


def _vmapped_axes_first(x):
    """``x`` with any axes that ``vmap`` added moved to the front (the values are
    unchanged): transpose's batching rule puts the batch axis first, and the two
    reversals cancel in an unbatched program. ``ys`` and ``zs`` get this from their
    own transposes. Without it, weights vmapped over a minor axis (the barycenter per
    dimension of ``(N, T, d)`` demos) were transposed window by window inside the DP
    loop: 151 -> 120 ms per chapter 2 barycenter problem with it."""
    rev = tuple(range(x.ndim))[::-1]
    return lax.transpose(lax.transpose(x, rev), rev)


def _sum_leading(x):
    """``x.sum(axis=0)`` over the data dimensions ``x (d, B, w)``: a chain of adds,
    materialized once (``optimization_barrier``) when ``d > 1``. As a reduce XLA:CPU
    ran it through a YNNPACK call of its own every anti-diagonal; as bare adds it fused
    them into each of the several loops that read the costs, recomputing the squares in
    each (190 pairs of 200 x 4: the forward 3.4x slower). Materialized, the soft-DTW of
    20 pairs of 200 x 4 took 4.8 instead of 6.7 ns a cell (value and gradient 9.2
    instead of 11.6), of 190 pairs 5.4 instead of 9.7 (13.5 instead of 17.1). One
    dimension: ``x[0]``, as before."""
    total = x[0]
    for part in x[1:]:
        total = total + part
    return lax.optimization_barrier(total) if x.shape[0] > 1 else total


class _Diagonal:
    """The local costs of anti-diagonal ``k`` on rows ``lo .. lo + w - 1``: ``(B, w)``,
    ``BIG`` outside the matrix and the band, with what the gradient needs
    (``diff = z_i - y_{k-i}``, the sample weights, the squared distance)."""

    def __init__(self, k, lo, zt, yr, wr, n, m, band, metric):
        w = zt.shape[-1]
        rows = lo + jnp.arange(w)
        off = n - 1 + m - 1 - k + lo
        yw = lax.dynamic_slice_in_dim(yr, off, w, axis=-1)  # (d, B, w): y[k - i]
        # (B, w) sample weights; None: every sample costs in full (hard DTW)
        self.weight = None if wr is None else lax.dynamic_slice_in_dim(wr, off, w, axis=-1)
        j = k - rows
        self.rows = rows
        self.ok = (j >= 0) & _engine._allowed(rows, j, n, m, band)  # the matrix and band
        self.diff = zt - yw
        self.sq = _sum_leading(self.diff * self.diff)
        self.metric = metric
        if metric == "sqeuclidean":
            local = self.sq
        else:
            self.pos = self.sq > 0
            self.root = jnp.sqrt(jnp.where(self.pos, self.sq, 1.0))
            local = jnp.where(self.pos, self.root, 0.0)
        if self.weight is not None:
            local = self.weight * local
        self.cost = jnp.where(self.ok, local, _engine.BIG)

    def cost_gradient(self, e_k):
        """``e_k * d cost / d z`` on the diagonal's rows, ``(d, B, w)``."""
        if self.metric == "sqeuclidean":
            scale = 2.0 * e_k * self.weight
        else:  # d sqrt(sq) / d z = diff / sqrt(sq), 0 where the samples coincide
            scale = jnp.where(self.pos, e_k * self.weight / self.root, 0.0)
        return jnp.where(self.ok, scale, 0.0)[None] * self.diff


def _setup(zs, ys, y_weight):
    n, m = zs.shape[1], ys.shape[1]
    yr, wr = _reversed_windows(ys, y_weight, n)
    return n, m, yr, wr, jnp.transpose(zs, (2, 0, 1))  # zt: (d, B, n)


def _sweep(zs, ys, y_weight, band, metric, update, n_blocks, band_rows=None):
    """Run the anti-diagonals in blocks: ``update(cost, q1, q2) -> (new, out)`` gives
    each diagonal's values from its local costs ``(B, w)`` and the two previous
    diagonals (padded first: index ``r + 1`` is row ``r``). Returns the values at the
    last cell ``(B,)`` and ``[(lo, hi, outs (k1 - k0, B, w))]`` per block.
    ``band_rows``: ``band``'s value as a static int (or None), so each block sweeps only
    the rows inside the band (:func:`~hrijax.soft_dtw._engine.blocks`)."""
    n, m, yr, wr, zt = _setup(zs, ys, y_weight)
    p1, p2 = _engine._initial(n, zs.dtype, (zs.shape[0],))
    outs = []
    for k0, k1, lo, hi in _engine.blocks(n, m, n_blocks, band_rows):
        zb = zt[:, :, lo:hi]

        def body(carry, k, lo=lo, zb=zb):
            q1, q2 = carry
            new, out = update(_Diagonal(k, lo, zb, yr, wr, n, m, band, metric).cost, q1, q2)
            return (q1.at[:, 1:].set(new), q1), out

        sl = slice(lo, hi + 1)
        (q1, q2), out = lax.scan(body, (p1[:, sl], p2[:, sl]), jnp.arange(k0, k1))
        p1, p2 = p1.at[:, sl].set(q1), p2.at[:, sl].set(q2)
        outs.append((lo, hi, out))
    return p1[:, n], outs  # the last diagonal's last row: cell (n - 1, m - 1)


def _softmin3_weights(a, b, c, gamma):
    """:func:`~hrijax.soft_dtw._engine._softmin3` of three predecessors and the shares
    of the first two in it, ``(value, (w_a, w_b))`` (``w_c = 1 - w_a - w_b``): the
    weights the backward recursion needs, computed here once instead of again there.
    Two of the three are stored: the backward is bound by memory traffic (a chapter 2
    grid cell's soft barycenters, runs interleaved: 3.3-3.9 s storing three, 2.9-3.5 s
    storing two, the same gradients to 1e-6 of their largest entry)."""
    lo = jnp.minimum(jnp.minimum(a, b), c)
    inv = 1.0 / gamma
    ea, eb, ec = (jnp.exp((lo - x) * inv) for x in (a, b, c))  # one of them is exp(0)
    total = ea + eb + ec  # >= 1
    share = 1.0 / total
    return lo - gamma * jnp.log(total), (ea * share, eb * share)


def _forward(zs, ys, y_weight, gamma, band, metric, keep=True):
    """Values ``(B,)`` and, with ``keep``, each block's softmin shares of every cell's
    up and left predecessors, ``[2 x (k1 - k0, B, w)]``: the backward's input (the
    diagonal one's is the rest of 1). Without it the loops store nothing and the
    softmin takes two exps."""

    def update(s, q1, q2):
        up, left, diag = q1[:, :-1], q1[:, 1:], q2[:, :-1]
        if keep:
            best, shares = _softmin3_weights(up, left, diag, gamma)
        else:
            best, shares = _engine._softmin3(up, left, diag, gamma), None
        # materialized once: left to itself XLA fuses it into the carry's update
        # and runs ~1.8x slower when the loop stores nothing
        new = lax.optimization_barrier(jnp.minimum(s + best, _engine.BIG))
        return new, shares

    values, outs = _sweep(zs, ys, y_weight, band, metric, update, _N_BLOCKS)
    return values, [shares for _, _, shares in outs]


@partial(jax.custom_vjp, nondiff_argnums=(5,))
def _values(zs, ys, y_weight, gamma, band, metric):
    return _forward(zs, ys, y_weight, gamma, band, metric, keep=False)[0]


def _values_fwd(zs, ys, y_weight, gamma, band, metric):
    values, shares = _forward(zs, ys, y_weight, gamma, band, metric)
    return values, (zs, ys, y_weight, gamma, band, shares, values)


def _values_bwd(metric, res, g):
    """Cuturi & Blondel 2017, Alg. 2 with the forward's shares: ``E`` of a cell is the
    sum over its successors of the successor's ``E`` times the cell's share in the
    successor's soft minimum, so the sweep carries those products (no exps here)."""
    zs, ys, y_weight, gamma, band, shares, values = res
    n, m, yr, wr, zt = _setup(zs, ys, y_weight)
    B, K = zs.shape[0], n + m - 1
    # E times each share, of diagonals k+1 (up, left, diagonal) and k+2 (diagonal);
    # padded last: index r is row r, n the pad
    zero = jnp.zeros((B, n + 1), zs.dtype)
    up1, left1, diag1, diag2 = zero, zero, zero, zero
    dz = jnp.zeros_like(zt)
    e_dot_d = jnp.zeros((B,), zs.dtype)
    runs = list(zip(_engine.blocks(n, m, _N_BLOCKS), shares, strict=True))
    for (k0, k1, lo, hi), share in reversed(runs):
        zb = zt[:, :, lo:hi]

        def body(carry, xs, lo=lo, zb=zb):
            u1, l1, d1, d2, dzb, ed = carry
            k, (w_up, w_left) = xs
            w_diag = jnp.maximum(1.0 - w_up - w_left, 0.0)  # >= 0 despite rounding
            diag = _Diagonal(k, lo, zb, yr, wr, n, m, band, metric)
            # successors (i + 1, j), (i, j + 1), (i + 1, j + 1) of row i = lo + r
            e_k = u1[:, 1:] + l1[:, :-1] + d2[:, 1:]
            e_k = jnp.where((k == K - 1) & (diag.rows == n - 1), 1.0, e_k)
            e_k = lax.optimization_barrier(jnp.where(diag.ok, e_k, 0.0))
            dzb = dzb + diag.cost_gradient(e_k)
            ed = ed + jnp.where(diag.ok, e_k * diag.cost, 0.0)
            new = (u1.at[:, :-1].set(e_k * w_up), l1.at[:, :-1].set(e_k * w_left))
            return (*new, d1.at[:, :-1].set(e_k * w_diag), d1, dzb, ed), None

        sl = slice(lo, hi + 1)
        init = (
            *(a[:, sl] for a in (up1, left1, diag1, diag2)),
            jnp.zeros_like(zb),
            jnp.zeros_like(share[0][0]),
        )
        (u1, l1, d1, d2, dzb, ed), _ = lax.scan(
            body, init, (jnp.arange(k0, k1), share), reverse=True
        )
        up1, left1, diag1, diag2 = (
            a.at[:, sl].set(b) for a, b in ((up1, u1), (left1, l1), (diag1, d1), (diag2, d2))
        )
        dz = dz.at[:, :, lo:hi].add(dzb)
        e_dot_d = e_dot_d + ed.sum(-1)
    # d value / d gamma = (value - <E, D>) / gamma (see soft._gamma_gradient)
    dgamma = jnp.sum(g * (values - e_dot_d) / gamma)
    return (
        jnp.transpose(dz, (1, 2, 0)) * g[:, None, None],
        jnp.zeros_like(ys),
        jnp.zeros_like(y_weight),
        jnp.reshape(dgamma, jnp.shape(gamma)).astype(gamma.dtype),
        None,
    )


_values.defvjp(_values_fwd, _values_bwd)


def soft_dtw_to_data(
    zs, ys, gamma, band, metric: str = "sqeuclidean", y_weight=None, native: bool = True
):
    """Soft-DTW values ``(B,)`` from ``zs (B, n, d)`` to the data ``ys (B, m, d)``.

    Full lengths; ``band`` an int scalar (``n + m``: no band), as
    :func:`~hrijax.soft_dtw.soft.batched_soft_dtw`, whose values and ``zs``/``gamma``
    gradients these equal up to float rounding. ``y_weight (B, m)`` scales each data
    sample's cost (0: missing). Differentiable in ``zs`` and ``gamma``; ``ys`` and
    ``y_weight`` are treated as constants (``lax.stop_gradient``). Unvalidated: a
    building block.

    float32 on a CPU runs the C kernel of :mod:`hrijax._native` where it
    could be built (the same values to float rounding, differentiable once);
    ``native=False`` forces the XLA loops here.
    """
    if metric not in ("sqeuclidean", "euclidean"):
        raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")
    if y_weight is None:
        y_weight = jnp.ones(ys.shape[:2], ys.dtype)
    ys, y_weight = lax.stop_gradient(ys), lax.stop_gradient(y_weight)
    if _runs_native(native, zs, ys, y_weight):
        return _native.soft_dtw_values(zs, ys, y_weight, gamma, jnp.asarray(band), metric)
    return _values(zs, ys, y_weight, gamma, jnp.asarray(band), metric)


def _hard_forward(zs, ys, band, metric, keep_moves, n_blocks=_HARD_BLOCKS, band_rows=None):
    """Hard DTW (eq. 2.7) from ``zs (B, n, d)`` to ``ys (B, m, d)``: values ``(B,)`` and,
    with ``keep_moves``, each cell's cheapest predecessor ``(K, B, n)`` int8 (0 the
    diagonal, 1 up, 2 left; ties in that order, as :func:`_engine.backtrack`).
    ``band_rows``: as :func:`_sweep`."""

    def update(s, q1, q2):
        up, left, diag = q1[:, :-1], q1[:, 1:], q2[:, :-1]
        up_left = jnp.minimum(up, left)
        new = jnp.minimum(s + jnp.minimum(up_left, diag), _engine.BIG)
        if not keep_moves:
            return new, None
        move = jnp.where(diag <= up_left, 0, jnp.where(up <= left, 1, 2))
        return new, move.astype(jnp.int8)

    values, outs = _sweep(zs, ys, None, band, metric, update, n_blocks, band_rows)
    if not keep_moves:
        return values, None
    n = zs.shape[1]  # back to the full row range (rows outside a run are never read)
    moves = [jnp.pad(mv, ((0, 0), (0, 0), (lo, n - hi))) for lo, hi, mv in outs]
    return values, jnp.concatenate(moves)


def dtw_to_data(
    zs,
    ys,
    band,
    metric: str = "euclidean",
    n_blocks: int = _HARD_BLOCKS,
    band_rows=None,
    native: bool = True,
):
    """Hard DTW values ``(B,)`` of the pairs ``zs (B, n, d)``, ``ys (B, m, d)``.

    Full lengths, ``band`` an int scalar (``n + m``: no band); the values of
    :func:`~hrijax.soft_dtw.dtw.dtw` up to float rounding. ``n_blocks``: runs of
    anti-diagonals (more: fewer cells, longer compile). ``band_rows``: ``band``'s value
    as a static int (:func:`~hrijax.soft_dtw._engine.static_band`), so only the rows
    inside the band are swept; None sweeps every row. Unvalidated: a building block.

    float32 on a CPU runs the C kernel of :mod:`hrijax._native` where it
    could be built (the same values to float rounding; ``n_blocks`` and ``band_rows``
    do not apply there, it masks the band); ``native=False`` forces the XLA loops.
    Derivatives come from the XLA loops either way.
    """

    def reference(z, y, b):
        return _hard_forward(z, y, b, metric, False, n_blocks, band_rows)[0]

    band = jnp.asarray(band)
    if _runs_native(native, zs, ys):
        return _native.dtw_values(zs, ys, band, metric, reference)
    return reference(zs, ys, band)


def dtw_paths_to_data(
    zs,
    ys,
    band,
    metric: str = "euclidean",
    band_rows=None,
    n_blocks: int = _HARD_BLOCKS,
    native: bool = True,
):
    """As :func:`dtw_to_data`, with the optimal paths: ``(values (B,), paths (B, K, 2),
    lengths (B,))`` in :func:`~hrijax.soft_dtw.dtw.dtw`'s format (rows from ``(0, 0)``,
    ``-1`` after ``lengths``), ``K = n + m - 1``. The DP keeps one int8 move per cell
    instead of the accumulated costs, so the backtrack reads a quarter of the memory.
    The C kernel runs where :func:`dtw_to_data`'s does (the paths found in C too).
    """
    if _runs_native(native, zs, ys):
        return _native.dtw_paths(zs, ys, jnp.asarray(band), metric)
    n, m = zs.shape[1], ys.shape[1]
    values, moves = _hard_forward(zs, ys, jnp.asarray(band), metric, True, n_blocks, band_rows)
    walk = jax.vmap(_engine.backtrack_moves, (1, None, None))
    paths, lengths = walk(moves, jnp.asarray(n), jnp.asarray(m))
    return values, paths, lengths
