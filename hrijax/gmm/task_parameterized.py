"""Task-parameterized GMM and GMR (TP-GMM; Calinon 2016, beyond the thesis).

The thesis learns a task in one frame (the table's, chapter 3). A TP-GMM learns it in
``P`` frames at once (e.g. the table and the hand's start): every demonstration is
expressed in each frame's coordinates, ``X^(p) = A_p^-1 (x - b_p)``, and one mixture
with shared weights and responsibilities holds a Gaussian per frame and component,
``N(mu_k^(p), S_k^(p))``. EM is that of a GMM on the stacked ``(P * d)`` vector with
block-diagonal covariances (Calinon 2016, eqs. 2-4). For new frames ``(A_p, b_p)``
each frame's Gaussian is mapped to the world, ``A_p mu + b_p`` and ``A_p S A_p^T``,
and the frames are fused by the product of Gaussians (eqs. 5-6)::

    S_k = (sum_p (A_p S_k^(p) A_p^T)^-1)^-1
    mu_k = S_k sum_p (A_p S_k^(p) A_p^T)^-1 (A_p mu_k^(p) + b_p)

which is a plain :class:`~hrijax.gmm.GMM` (:func:`tp_product`). To regress on time,
:func:`tp_gmr` conditions each frame's mixture first and fuses the frames'
predictions, as Calinon's TP-GMR does. Input dimensions such as time are carried by
every frame unchanged (``A`` has an identity block there and ``b`` a zero:
:func:`task_frames`).

Reference: S. Calinon (2016), "A tutorial on task-parameterized movement learning and
retrieval", Intelligent Service Robotics 9(1), 1-29.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._checks import as_float, check_int, check_positive
from hrijax.gmm.em import (
    GMM,
    EMInfo,
    _active,
    _log_probs_kn,
    _m_step,
    _no_active_with_given_init,
    _validate,
    check_active,
    initialize,
    run_em,
)
from hrijax.gmm.regression import GMRResult, gmr

__all__ = [
    "TPGMM",
    "express_in_frames",
    "fit_tpgmm",
    "task_frames",
    "tp_gmr",
    "tp_log_likelihood",
    "tp_product",
]


class TPGMM(NamedTuple):
    """A task-parameterized mixture: ``weights (K,)`` (sum 1) shared by the frames,
    local ``means (P, K, d)`` and ``covariances (P, K, d, d)`` in each frame's
    coordinates."""

    weights: jax.Array
    means: jax.Array
    covariances: jax.Array

    @property
    def n_components(self) -> int:
        return self.weights.shape[-1]

    @property
    def n_frames(self) -> int:
        return self.means.shape[0]


def _check_frames(A, b, P, d, dtype):
    A, b = as_float(A, "A").astype(dtype), as_float(b, "b").astype(dtype)
    if A.shape != (P, d, d) or b.shape != (P, d):
        raise ValueError(
            f"frames must be A {(P, d, d)} and b {(P, d)} (one per frame of the model), "
            f"got A {A.shape} and b {b.shape}"
        )
    return A, b


def task_frames(rotations, origins, *, n_inputs: int = 1):
    """Frames ``(A (P, n_inputs + k, n_inputs + k), b (P, n_inputs + k))`` from poses.

    Args:
      rotations: ``(P, k, k)`` each frame's orientation (columns: its axes in the world).
      origins: ``(P, k)`` each frame's origin in the world (the data's units).
      n_inputs: leading input dimensions (time) every frame leaves unchanged.
    """
    R, p = as_float(rotations, "rotations"), as_float(origins, "origins")
    if R.ndim != 3 or R.shape[1] != R.shape[2] or p.shape != R.shape[:2]:
        raise ValueError(
            f"rotations must be (P, k, k) and origins (P, k), got {R.shape} and {p.shape}"
        )
    n_inputs = check_int(n_inputs, "n_inputs", minimum=0)
    P, k = p.shape
    A = jnp.zeros((P, n_inputs + k, n_inputs + k), R.dtype)
    A = A.at[:, :n_inputs, :n_inputs].set(jnp.eye(n_inputs, dtype=R.dtype))
    A = A.at[:, n_inputs:, n_inputs:].set(R)
    b = jnp.concatenate([jnp.zeros((P, n_inputs), p.dtype), p], axis=1)
    return A, b


def express_in_frames(data, A, b):
    """``(P, N, d)``: world samples ``data (N, d)`` in each frame, ``A_p^-1 (x - b_p)``.

    ``A (P, d, d)`` and ``b (P, d)`` as from :func:`task_frames`; or per sample,
    ``A (P, N, d, d)`` and ``b (P, N, d)`` (every demonstration has its own frames).
    """
    x = as_float(data, "data", allow_nan=True)  # a missing sample stays missing
    A, b = as_float(A, "A").astype(x.dtype), as_float(b, "b").astype(x.dtype)
    if x.ndim != 2 or A.ndim not in (3, 4) or A.shape[-2:] != (x.shape[1], x.shape[1]):
        raise ValueError(
            f"data must be (N, d) with A (P, d, d) or (P, N, d, d); got {x.shape} and {A.shape}"
        )
    if A.ndim == 3:
        A, b = A[:, None], b[:, None]
    if A.shape[1] not in (1, x.shape[0]) or b.shape[-1] != x.shape[1]:
        raise ValueError(f"A {A.shape} and b {b.shape} do not match data {x.shape}")
    diff = x[None] - b  # (P, N, d)
    return jnp.linalg.solve(A, diff[..., None])[..., 0]


def _validate_tp(data, n_components, sample_weight, reg, tol):
    x = as_float(data, "data")
    if x.ndim != 3:
        raise ValueError(f"data must have shape (P, N, d) (frames, samples, dims), got {x.shape}")
    P, N, d = x.shape
    flat, K, w = _validate(
        jnp.moveaxis(x, 0, 1).reshape(N, P * d), n_components, sample_weight, reg, tol
    )
    return jnp.moveaxis(flat.reshape(N, P, d), 1, 0), K, w


def _split(stacked: GMM, P: int) -> TPGMM:
    """A GMM on the stacked ``(P * d)`` vector -> its block-diagonal TP-GMM."""
    K, Pd = stacked.means.shape
    d = Pd // P
    means = jnp.moveaxis(stacked.means.reshape(K, P, d), 1, 0)
    blocks = stacked.covariances.reshape(K, P, d, P, d)
    covs = jnp.moveaxis(jnp.diagonal(blocks, axis1=1, axis2=3), -1, 0)  # (P, K, d, d)
    return TPGMM(stacked.weights, means, covs)


def _tp_log_probs_kn(tp: TPGMM, xt):
    """``(K, N)``: ``log pi_k + sum_p log N(x_n^(p) | mu_k^(p), S_k^(p))``; ``xt (P, d, N)``."""
    unit = jnp.ones_like(tp.weights)
    per_frame = jax.vmap(lambda m, c, x: _log_probs_kn(GMM(unit, m, c), x))(
        tp.means, tp.covariances, xt
    )
    return jnp.sum(per_frame, axis=0) + jnp.log(tp.weights)[:, None]


def tp_log_likelihood(tp: TPGMM, data, sample_weight=None):
    """Mean log-likelihood per sample of ``data (P, N, d)`` (the samples in each frame)."""
    P, d = tp.means.shape[0], tp.means.shape[-1]
    x = as_float(data, "data", (P, None, d))
    if sample_weight is None:
        w = jnp.ones(x.shape[1], x.dtype)
    else:
        w = as_float(sample_weight, "sample_weight", (x.shape[1],))
        check_positive(w, "sample_weight", allow_zero=True)
    norm = jax.nn.logsumexp(_tp_log_probs_kn(tp, jnp.swapaxes(x, 1, 2)), axis=0)
    return jnp.sum(w * norm) / jnp.sum(w)


def fit_tpgmm(
    key,
    data,
    n_components: int,
    *,
    sample_weight=None,
    init: str | TPGMM = "kmeans++",
    reg: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-3,
    time_dim: int = 0,
    n_active=None,
) -> tuple[TPGMM, EMInfo]:
    """Fit a TP-GMM by EM: one set of responsibilities shared by the frames.

    Args:
      key: ``jax.random`` key (k-means++ / random initialization).
      data: ``(P, N, d)`` the same ``N`` samples expressed in each of ``P`` frames
        (:func:`express_in_frames`), e.g. columns ``(t, x, y)``.
      n_components: ``K`` (static). sample_weight: optional ``(N,)``, 0 for padding.
      init: ``"kmeans++"``, ``"time"``, ``"random"`` (as :func:`~hrijax.gmm.fit_gmm`,
        on the stacked samples) or a :class:`TPGMM` to start from.
      reg, max_iter, tol, time_dim: as :func:`~hrijax.gmm.fit_gmm` (``reg`` is added
        to every frame's covariance diagonals; ``time_dim`` indexes frame 0).
      n_active: optional int (may be traced): only the first ``n_active`` components
        are fitted, the rest keep weight 0 (as :func:`~hrijax.gmm.fit_gmm`), so one
        compiled fit sweeps the model size.

    Returns:
      ``(tpgmm, info)``: the model after the last M-step and its :class:`EMInfo`
      (mean log-likelihood per sample, non-decreasing).
    """
    x, K, w = _validate_tp(data, n_components, sample_weight, reg, tol)
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    n_active = check_active(n_active, K)
    P, N, d = x.shape
    w = jnp.ones(N, x.dtype) if w is None else w
    if isinstance(init, TPGMM):
        _no_active_with_given_init(n_active)
        tp0 = TPGMM(*(jnp.asarray(a, x.dtype) for a in init))
        if tp0.means.shape != (P, K, d) or tp0.covariances.shape != (P, K, d, d):
            raise ValueError(
                f"init must have means {(P, K, d)} and covariances {(P, K, d, d)}, got "
                f"{tp0.means.shape} and {tp0.covariances.shape}"
            )
    else:
        stacked = jnp.moveaxis(x, 0, 1).reshape(N, P * d)
        gmm0 = initialize(
            key, stacked, K, sample_weight=w, init=init, reg=reg, time_dim=time_dim,
            n_active=n_active,
        )  # fmt: skip
        tp0 = _split(gmm0, P)
    return _tp_em(x, w, tp0, reg, tol, max_iter, _active(K, n_active))


def _tp_em(x, w, tp0, reg, tol, max_iter, active=None):
    xt = jnp.swapaxes(x, 1, 2)  # (P, d, N)
    m_step = jax.vmap(_m_step, in_axes=(0, None, None, None, None))

    def e_step(tp):
        wlp = _tp_log_probs_kn(tp, xt)
        norm = jax.nn.logsumexp(wlp, axis=0)
        return wlp - norm[None], norm

    def m(resp):
        per_frame = m_step(xt, w, resp, reg, active)
        return TPGMM(per_frame.weights[0], per_frame.means, per_frame.covariances)

    return run_em(e_step, m, tp0, w, tol, max_iter)


def tp_product(tp: TPGMM, A, b) -> GMM:
    """The world mixture for new frames: each frame's Gaussians mapped by ``(A_p, b_p)``
    and fused by the product of Gaussians (Calinon 2016, eqs. 5-6).

    Args:
      tp: a :class:`TPGMM` with ``P`` frames over ``d`` dims.
      A: ``(P, d, d)`` and b: ``(P, d)`` the new frames (:func:`task_frames`).
    """
    P, K, d = tp.means.shape
    A, b = _check_frames(A, b, P, d, tp.means.dtype)
    mean_k, cov_k = _fuse(A, b, tp.means, tp.covariances)  # (K, d), (K, d, d)
    return GMM(tp.weights, mean_k, cov_k)


def _fuse(A, b, means, covs):
    """Product over frames of ``N(A_p m + b_p, A_p C A_p^T)`` (eqs. 5-6): ``means (P,
    n, d)`` and ``covs (P, n, d, d)`` in local coordinates -> ``(n, d)``, ``(n, d, d)``."""
    mu = jnp.einsum("pij,pnj->pni", A, means) + b[:, None]
    cov = jnp.einsum("pij,pnjl,pml->pnim", A, covs, A)
    prec = jnp.linalg.inv(cov)
    fused = jnp.linalg.inv(jnp.sum(prec, axis=0))
    fused = 0.5 * (fused + jnp.swapaxes(fused, -1, -2))
    return jnp.einsum("nij,nj->ni", fused, jnp.einsum("pnij,pnj->ni", prec, mu)), fused


def tp_gmr(tp: TPGMM, A, b, query, in_dims, out_dims, *, covariance: str = "total") -> GMRResult:
    """TP-GMR: GMR in every frame, then the product of the frames' predictions.

    As Calinon (2016, section 4) and pbdlib's ``demo_TPGMR01`` do: in each frame ``p``
    GMR (eqs. 3.5-3.9) gives ``N(m_p(x), C_p(x))`` of the outputs in local
    coordinates; mapped to the world by the output block of ``(A_p, b_p)`` and fused,
    ``C = (sum_p (A C_p A^T)^-1)^-1``, ``m = C sum_p (A C_p A^T)^-1 (A m_p + b)``.
    (The product of the joint Gaussians first, :func:`tp_product`, would count the
    input, e.g. time, once per frame and narrow every component in time by
    ``sqrt(P)``: its GMR then steps from component to component.)

    Args:
      tp: a :class:`TPGMM` with ``P`` frames over ``d`` dims.
      A: ``(P, d, d)`` and b: ``(P, d)`` the new frames (:func:`task_frames`); only
        their output block is used: inputs such as time are the same in every frame.
      query: ``(Q, len(in_dims))`` (or ``(Q,)``) input values.
      in_dims, out_dims, covariance: as :func:`~hrijax.gmm.gmr`.

    Returns:
      :class:`~hrijax.gmm.GMRResult` in the world's coordinates (``beta``: frame 0's
      responsibilities, the same in every frame when the inputs are).
    """
    P, K, d = tp.means.shape
    A, b = _check_frames(A, b, P, d, tp.means.dtype)
    per_frame = jax.vmap(
        lambda m, c: gmr(GMM(tp.weights, m, c), query, in_dims, out_dims, covariance=covariance)
    )(tp.means, tp.covariances)  # every frame's GMR at once: (P, Q, ...)
    o = np.atleast_1d(np.asarray(out_dims))
    fused_mean, fused = _fuse(A[:, o][:, :, o], b[:, o], per_frame.mean, per_frame.covariance)
    return GMRResult(fused_mean, fused, per_frame.beta[0])
