"""Gaussian mixture regression (thesis 3.3, eqs. 3.5-3.9).

Conditioning a joint GMM over ``(input, output)`` dimensions on the inputs gives, per
component, the conditional mean ``mu_k(x) = mu_k^o + S_k^oi (S_k^ii)^-1 (x - mu_k^i)``
(3.6) and covariance ``S_k^oo - S_k^oi (S_k^ii)^-1 S_k^io`` (3.7), mixed with the
responsibilities ``beta_k(x) ~ pi_k N(x | mu_k^i, S_k^ii)`` (3.5). The mean is
``sum_k beta_k mu_k(x)`` (3.8). Two covariances:

- ``"thesis"``: eq. 3.9, ``sum_k beta_k^2 S_k`` (the covariance of a linear
  combination of independent Gaussians; it narrows where components overlap);
- ``"total"``: the law of total covariance, ``sum_k beta_k (S_k + mu_k mu_k^T) -
  mu mu^T``, the exact covariance of the conditional mixture (what ``gmr`` and most
  libraries report).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._checks import check_finite, real_float
from hrijax.gmm.em import GMM, _log_probs_kn

__all__ = ["GMRResult", "gmr"]

COVARIANCES = ("total", "thesis")


class GMRResult(NamedTuple):
    """``mean (Q, d_out)``, ``covariance (Q, d_out, d_out)``, ``beta (Q, K)`` (eq. 3.5)."""

    mean: jax.Array
    covariance: jax.Array
    beta: jax.Array


def _dims(dims, d, name):
    idx = np.atleast_1d(np.asarray(dims))
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"{name} must be a non-empty sequence of dimension indices, got {dims!r}")
    if idx.min() < 0 or idx.max() >= d or len(set(idx.tolist())) != idx.size:
        raise ValueError(f"{name} must hold distinct indices in [0, {d}), got {dims!r}")
    return idx


def gmr(gmm: GMM, query, in_dims, out_dims, *, covariance: str = "total") -> GMRResult:
    """Condition ``gmm`` on ``query`` values of ``in_dims``; predict ``out_dims``.

    Args:
      gmm: a :class:`GMM` over ``d`` dimensions (e.g. ``(t, x, y, z)``).
      query: ``(Q, len(in_dims))`` or ``(Q,)`` (one input dimension) input values.
      in_dims, out_dims: disjoint dimension indices (static).
      covariance: ``"total"`` (law of total covariance) or ``"thesis"`` (eq. 3.9).

    Returns:
      :class:`GMRResult`.
    """
    d = gmm.means.shape[-1]
    i = _dims(in_dims, d, "in_dims")
    o = _dims(out_dims, d, "out_dims")
    if set(i.tolist()) & set(o.tolist()):
        raise ValueError(f"in_dims {in_dims!r} and out_dims {out_dims!r} must be disjoint")
    if covariance not in COVARIANCES:
        raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
    q = real_float(query, "query")
    if q.ndim == 1 and i.size == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[1] != i.size:
        raise ValueError(f"query must have shape (Q, {i.size}), got {q.shape}")
    q = q.astype(gmm.means.dtype)
    check_finite(q, "query")
    return _gmr_core(gmm, q, tuple(i.tolist()), tuple(o.tolist()), covariance)


@partial(jax.jit, static_argnames=("i", "o", "covariance"))
def _gmr_core(gmm: GMM, q, i, o, covariance):
    """:func:`gmr` after validation, one program (``i``, ``o``: index tuples)."""
    i, o = np.asarray(i), np.asarray(o)
    mu_i, mu_o = gmm.means[:, i], gmm.means[:, o]
    S = gmm.covariances
    S_ii, S_oi, S_oo = S[:, i][:, :, i], S[:, o][:, :, i], S[:, o][:, :, o]
    # gain S_oi S_ii^-1 per component, via a solve: (K, d_o, d_i)
    gain = jnp.swapaxes(jnp.linalg.solve(S_ii, jnp.swapaxes(S_oi, 1, 2)), 1, 2)
    cond_cov = S_oo - gain @ jnp.swapaxes(S_oi, 1, 2)  # eq. 3.7, (K, d_o, d_o)
    marginal = GMM(gmm.weights, mu_i, S_ii)  # the mixture over the inputs
    beta = jax.nn.softmax(_log_probs_kn(marginal, q.T), axis=0).T  # eq. 3.5, (Q, K)
    diff = q[:, None, :] - mu_i[None]  # (Q, K, d_i)
    mu_k = mu_o[None] + jnp.einsum("koi,qki->qko", gain, diff)  # eq. 3.6, (Q, K, d_o)
    mean = jnp.einsum("qk,qko->qo", beta, mu_k)  # eq. 3.8
    if covariance == "thesis":
        cov = jnp.einsum("qk,kab->qab", beta**2, cond_cov)  # eq. 3.9
    else:
        second = cond_cov[None] + mu_k[..., :, None] * mu_k[..., None, :]
        cov = jnp.einsum("qk,qkab->qab", beta, second) - mean[:, :, None] * mean[:, None, :]
    return GMRResult(mean, cov, beta)
