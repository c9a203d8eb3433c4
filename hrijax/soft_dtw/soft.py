"""Soft-DTW (Cuturi & Blondel 2017): a differentiable relaxation of eq. 2.7.

``R(i, j) = D(i, j) + softmin_gamma(R(i-1, j), R(i, j-1), R(i-1, j-1))`` with
``softmin_gamma(a) = -gamma log sum exp(-a / gamma)``; ``gamma -> 0`` recovers DTW.
The gradient with respect to the cost matrix is the expected alignment, computed
by the backward recursion of Cuturi & Blondel (Alg. 2) as a custom VJP: memory
``O(n m)`` and finite everywhere (no ``inf - inf``).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from hrijax._checks import as_float, check_positive
from hrijax._xla import wide_jit
from hrijax.soft_dtw import _engine
from hrijax.soft_dtw.dtw import prepare_pair

__all__ = ["batched_soft_dtw", "soft_dtw", "soft_dtw_divergence", "soft_dtw_from_cost"]


@partial(jax.custom_vjp, nondiff_argnums=())
def _soft_value(D, valid, gamma, ne, me):
    S, _ = _engine.skew(D, valid)
    R = _engine.soft_accumulate(S, gamma)
    return R[ne + me - 2, ne - 1]


def _soft_fwd(D, valid, gamma, ne, me):
    S, ok = _engine.skew(D, valid)
    R = _engine.soft_accumulate(S, gamma)
    value = R[ne + me - 2, ne - 1]
    return value, (S, R, ok, gamma, ne, me, D, valid, value)


def _gamma_gradient(value, E, D, valid, gamma):
    """d value / d gamma. Soft-DTW is ``-gamma log sum_A exp(-<A, D> / gamma)`` over all
    alignments A, so the derivative is ``(value - <E, D>) / gamma`` with ``E`` the
    expected alignment (= d value / d D)."""
    return (value - jnp.sum(jnp.where(valid, E * D, 0.0), axis=(-2, -1))) / gamma


def _soft_bwd(res, g):
    S, R, ok, gamma, ne, me, D, valid, value = res
    E = _engine.unskew(_engine.soft_backward(S, R, ok, gamma, ne + me - 2, ne - 1))
    dgamma = g * _gamma_gradient(value, E, D, valid, gamma)
    return g * E, None, jnp.reshape(dgamma, jnp.shape(gamma)).astype(gamma.dtype), None, None


_soft_value.defvjp(_soft_fwd, _soft_bwd)


@jax.custom_vjp
def _batched_values(D, gamma, n_eff, m_eff):
    return _batched_fwd(D, gamma, n_eff, m_eff)[0]


def _batched_fwd(D, gamma, n_eff, m_eff):
    S = _engine.skew_batched(D)
    R = _engine.soft_accumulate(S, gamma)
    k_t, i_t = n_eff + m_eff - 2, n_eff - 1
    values = R[k_t, jnp.arange(D.shape[0]), i_t]
    return values, (S, R, gamma, k_t, i_t, D, values)


def _batched_bwd(res, g):
    S, R, gamma, k_t, i_t, D, values = res
    E = _engine.unskew_batched(
        _engine.soft_backward(S, R, S < _engine.BIG, gamma, k_t, i_t), D.shape[2]
    )
    dgamma = jnp.sum(g * _gamma_gradient(values, E, D, E != 0, gamma))
    return (
        E * g[:, None, None],
        jnp.reshape(dgamma, jnp.shape(gamma)).astype(gamma.dtype),
        None,
        None,
    )


_batched_values.defvjp(_batched_fwd, _batched_bwd)


def batched_soft_dtw(xs, ys, gamma, n_eff, m_eff, band, metric: str = "sqeuclidean", y_weight=None):
    """Soft-DTW values of ``B`` pairs at once, ``(B,)``, differentiable in xs, ys and gamma.

    The batched fast path (pairs in the vector dimension) behind the barycenter and
    the all-pairs benchmark. ``xs (B, n, d)``, ``ys (B, m, d)``, ``n_eff``/``m_eff``
    ``(B,)`` int, ``band`` int scalar, ``gamma`` scalar; ``y_weight`` ``(B, m)`` scales
    the cost of each ``ys`` sample (0 for a missing one). Unvalidated: a building block;
    for one pair use :func:`soft_dtw`.
    """
    D = _engine.batched_costs(xs, ys, n_eff, m_eff, band, metric, layout="bnm", y_weight=y_weight)
    return _batched_values(D, gamma, n_eff, m_eff)


def soft_dtw_from_cost(D, gamma, *, band=None, lengths=None):
    """Soft-DTW value of a precomputed ``(n, m)`` cost matrix (differentiable in ``D``).

    Args:
      D: ``(n, m)`` local costs, finite.
      gamma: smoothing > 0 (same units as ``D``).
      band, lengths: as :func:`hrijax.soft_dtw.dtw`.
    """
    D = as_float(D, "D")
    if D.ndim != 2:
        raise ValueError(f"D must be a cost matrix of shape (n, m), got {D.shape}")
    check_positive(gamma, "gamma")
    n, m = D.shape
    ne, me = _engine.cast_lengths(D, D.T, lengths)
    b = _engine.band_value(band, n, m)
    gamma = jnp.asarray(gamma, D.dtype)
    return _soft_value(D, _engine.valid_mask(n, m, ne, me, b), gamma, ne, me)


@wide_jit(static_argnames="metric")
def _soft_dtw_core(x, y, gamma, band, ne, me, metric):
    n, m = x.shape[0], y.shape[0]
    D = _engine.pair_cost(x, y, metric)
    return _soft_value(D, _engine.valid_mask(n, m, ne, me, band), gamma, ne, me)


def _prepare(x, y, gamma, band, lengths, metric):
    check_positive(gamma, "gamma")
    x, y, b, ne, me = prepare_pair(x, y, band, lengths, metric)
    return x, y, jnp.asarray(gamma, x.dtype), b, ne, me


def soft_dtw(x, y, gamma, *, band=None, lengths=None, metric: str = "sqeuclidean"):
    """Soft-DTW value of one pair, differentiable in ``x``, ``y`` and ``gamma``.

    Args:
      x: ``(n, d)`` (or ``(n,)``) series, finite.
      y: ``(m, d)`` (or ``(m,)``) series, finite.
      gamma: smoothing, > 0, in the units of the local cost.
      band, lengths: as :func:`hrijax.soft_dtw.dtw`.
      metric: ``"sqeuclidean"`` (default: Cuturi & Blondel's and tslearn's cost) or
        ``"euclidean"`` (eq. 2.5; its gradient is taken as 0 where two samples coincide).

    Returns:
      ``()`` soft-DTW value (it can be negative: soft-min <= min).
    """
    x, y, g, b, ne, me = _prepare(x, y, gamma, band, lengths, metric)
    return _soft_dtw_core(x, y, g, b, ne, me, metric)


def soft_dtw_divergence(x, y, gamma, *, band=None, metric: str = "sqeuclidean"):
    """Soft-DTW divergence ``sdtw(x, y) - (sdtw(x, x) + sdtw(y, y)) / 2``.

    Non-negative and zero iff ``x == y`` (Blondel, Mensch & Vert 2021), unlike the
    soft-DTW value itself. Arguments as :func:`soft_dtw`.
    """
    x, y, g, bxy, _, _ = _prepare(x, y, gamma, band, None, metric)
    n, m = x.shape[0], y.shape[0]
    bxx = _engine.band_value(band, n, n)
    byy = _engine.band_value(band, m, m)
    xy = _soft_dtw_core(x, y, g, bxy, n, m, metric)
    xx = _soft_dtw_core(x, x, g, bxx, n, n, metric)
    yy = _soft_dtw_core(y, y, g, byy, m, m, metric)
    return xy - 0.5 * (xx + yy)
