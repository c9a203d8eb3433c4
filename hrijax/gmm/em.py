"""Gaussian mixture models fitted by EM (thesis 3.3, eqs. 3.3-3.4), vmappable.

A :class:`GMM` holds ``weights (K,)``, ``means (K, d)`` and full ``covariances
(K, d, d)``. :func:`fit_gmm` runs EM inside one ``lax.while_loop`` (stops at
convergence, a fixed-size log-likelihood history), with log-sum-exp
responsibilities and ``reg`` added to every covariance diagonal (as scikit-learn's
``reg_covar``). Per-sample ``sample_weight`` (0 for padding) lets one compiled fit
vmap over data sets of different sizes.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax._checks import as_float, check_finite, check_int, check_positive, is_concrete

__all__ = [
    "GMM",
    "EMInfo",
    "fit_gmm",
    "gaussian_log_pdf",
    "initialize",
    "log_likelihood",
    "responsibilities",
]

INITS = ("kmeans++", "time", "random")


class GMM(NamedTuple):
    """A Gaussian mixture: ``weights (K,)`` (sum 1), ``means (K, d)``, ``covariances (K, d, d)``."""

    weights: jax.Array
    means: jax.Array
    covariances: jax.Array

    @property
    def n_components(self) -> int:
        return self.weights.shape[-1]


class EMInfo(NamedTuple):
    """Attributes:
    log_likelihood: ``(max_iter,)`` mean log-likelihood per (weighted) sample after each
      E-step; entries after the last iteration repeat the final value.
    n_iter: iterations run. converged: the last change was below ``tol``.
    """

    log_likelihood: jax.Array
    n_iter: jax.Array
    converged: jax.Array


def _precision_cholesky(cov):
    """``(P, log det P)`` with ``P = L^-T`` for ``cov = L L^T`` (batched over leading axes)."""
    d = cov.shape[-1]
    L = jnp.linalg.cholesky(cov)
    eye = jnp.broadcast_to(jnp.eye(d, dtype=cov.dtype), cov.shape)
    P = jnp.swapaxes(jax.scipy.linalg.solve_triangular(L, eye, lower=True), -1, -2)
    return P, -jnp.sum(jnp.log(jnp.diagonal(L, axis1=-2, axis2=-1)), -1)


def gaussian_log_pdf(x, mean, cov):
    """``log N(x | mean, cov)`` for ``x (N, d)`` (or ``(d,)``), one Gaussian: ``(N,)``
    (or ``()``) by Cholesky. ``cov`` must be symmetric positive definite."""
    mean = as_float(mean, "mean", (None,))
    d = mean.shape[0]
    cov = as_float(cov, "cov", (d, d))
    single = jnp.ndim(x) == 1
    x = as_float(x, "x", (d,) if single else (None, d))
    if is_concrete(cov) and not np.all(np.linalg.eigvalsh(np.asarray(cov, np.float64)) > 0):
        raise ValueError("cov must be symmetric positive definite")
    one = GMM(jnp.ones(1, mean.dtype), mean[None], cov[None])
    out = _log_probs_kn(one, jnp.atleast_2d(x).T)[0]
    return out[0] if single else out


def _samples(gmm: GMM, x, name: str = "x"):
    """``x (N, d)`` validated against the mixture's dimension."""
    return as_float(x, name, (None, gmm.means.shape[-1]))


def _log_probs_kn(gmm: GMM, xt):
    """``(K, N)``: ``log pi_k + log N(x_n | mu_k, Sigma_k)`` for samples ``xt (d, N)``.

    Samples sit in the minor dimension and the small ``d`` is summed term by term, so
    under ``vmap`` over data sets XLA CPU runs wide elementwise loops over N (about
    2x faster than batched tiny matrix products).
    """
    d = xt.shape[0]
    P, log_det_p = _precision_cholesky(gmm.covariances)  # (K, d, d), (K,)
    shift = jnp.einsum("kd,kde->ke", gmm.means, P)
    z = sum(P[:, i, :, None] * xt[None, i, None, :] for i in range(d)) - shift[:, :, None]
    logp = -0.5 * (jnp.sum(z**2, axis=1) + d * jnp.log(2 * jnp.pi)) + log_det_p[:, None]
    return logp + jnp.log(gmm.weights)[:, None]


def _e_step(gmm: GMM, xt):
    """``(log_resp (K, N), log p(x_n) (N,))`` by log-sum-exp (eq. 3.4)."""
    wlp = _log_probs_kn(gmm, xt)
    norm = jax.nn.logsumexp(wlp, axis=0)
    return wlp - norm[None], norm


def responsibilities(gmm: GMM, x):
    """E-step: ``(log_resp (N, K), log p(x_n) (N,))`` by log-sum-exp (eq. 3.4)."""
    log_resp, norm = _e_step(gmm, _samples(gmm, x).T)
    return log_resp.T, norm


def log_likelihood(gmm: GMM, x, sample_weight=None):
    """Mean log-likelihood per sample, ``sum_n w_n log p(x_n) / sum_n w_n``."""
    x = _samples(gmm, x)
    if sample_weight is None:
        w = jnp.ones(x.shape[0], x.dtype)
    else:
        w = as_float(sample_weight, "sample_weight", (x.shape[0],))
        check_positive(w, "sample_weight", allow_zero=True)
    return _mean_log_likelihood(gmm, x, w)


@jax.jit
def _mean_log_likelihood(gmm: GMM, x, w):
    _, norm = _e_step(gmm, x.T)
    return jnp.sum(w * norm) / jnp.sum(w)


def _m_step(xt, w, resp, reg, active=None):
    """M-step from responsibilities ``(K, N)``, samples ``xt (d, N)``, weights ``(N,)``.

    ``active (K,)`` bool or None (all): a switched-off component gets weight exactly 0,
    mean 0 and the identity covariance, so it stays off (``log 0`` in every E-step)
    and never makes a NaN.
    """
    r = resp * w[None]
    nk = jnp.sum(r, axis=1) + 10 * jnp.finfo(xt.dtype).eps  # as scikit-learn
    means = jnp.einsum("kn,dn->kd", r, xt) / nk[:, None]
    diff = xt[None] - means[:, :, None]  # (K, d, N)
    covs = jnp.einsum("kin,kjn->kij", r[:, None, :] * diff, diff) / nk[:, None, None]
    eye = jnp.eye(xt.shape[0], dtype=xt.dtype)[None]
    covs = covs + reg * eye
    if active is not None:
        nk = jnp.where(active, nk, 0.0)
        means = jnp.where(active[:, None], means, 0.0)
        covs = jnp.where(active[:, None, None], covs, eye)
    return GMM(nk / jnp.sum(nk), means, covs)


def _active(K: int, n_active):
    """``(K,)`` bool, the first ``n_active`` components on (None: all)."""
    return None if n_active is None else jnp.arange(K, dtype=jnp.int32) < n_active


def _kmeans_pp(key, x, w, K, n_active=None):
    """k-means++ seeding (D^2 sampling, weighted): ``(K, d)`` centres (only the first
    ``n_active`` picked; the rest stay 0)."""
    k0, key = jax.random.split(key)
    first = jax.random.categorical(k0, jnp.log(w))
    centres = jnp.zeros((K, x.shape[1]), x.dtype).at[0].set(x[first])

    def pick(i, carry):
        centres, key = carry
        key, sub = jax.random.split(key)
        d2 = _sq_dists(x, centres)  # (N, K)
        d2 = jnp.where(jnp.arange(K, dtype=jnp.int32)[None] < i, d2, jnp.inf).min(axis=1)
        logits = jnp.log(jnp.maximum(w * d2, 1e-300))
        return centres.at[i].set(x[jax.random.categorical(sub, logits)]), key

    upper = jnp.asarray(K if n_active is None else n_active, jnp.int32)
    centres, _ = lax.fori_loop(jnp.int32(1), upper, pick, (centres, key))
    return centres


def _sq_dists(x, centres):
    """``(N, K)`` squared distances, summed coordinate by coordinate (d is small and
    static): one fused elementwise loop, several times faster under vmap than the
    ``(N, K, d)`` broadcast and reduce."""
    return sum((x[:, None, i] - centres[None, :, i]) ** 2 for i in range(x.shape[1]))


def _hard_resp(x, centres, active=None):
    d2 = _sq_dists(x, centres)
    if active is not None:
        d2 = jnp.where(active[None], d2, jnp.inf)
    return jax.nn.one_hot(jnp.argmin(d2, axis=1), centres.shape[0], dtype=x.dtype)


def initialize(
    key,
    x,
    n_components: int,
    *,
    sample_weight=None,
    init="kmeans++",
    reg=1e-6,
    kmeans_iter: int = 10,
    time_dim: int = 0,
    n_active=None,
) -> GMM:
    """Initial mixture from hard assignments.

    ``"kmeans++"``: k-means++ seeding then ``kmeans_iter`` Lloyd steps (scikit-learn's
    default initialization is k-means too). ``"time"``: the samples split into
    ``K`` equal slices of ``x[:, time_dim]`` (the trajectory initialization of
    Calinon et al. used by the thesis). ``"random"``: random responsibilities.
    ``n_active``: as :func:`fit_gmm` (the first ``n_active`` components are
    initialized as a ``K = n_active`` mixture would be, the rest switched off).
    """
    w = jnp.ones(x.shape[0], x.dtype) if sample_weight is None else sample_weight
    K = n_components
    active = _active(K, n_active)
    k_on = K if n_active is None else n_active  # the components in use (maybe traced)
    if init == "kmeans++":
        centres = _kmeans_pp(key, x, w, K, n_active)

        def lloyd(_, c):
            r = _hard_resp(x, c, active) * w[:, None]
            n = jnp.sum(r, 0)
            return jnp.where(n[:, None] > 0, (r.T @ x) / jnp.maximum(n, 1e-12)[:, None], c)

        centres = lax.fori_loop(0, kmeans_iter, lloyd, centres)
        resp = _hard_resp(x, centres, active)
    elif init == "time":
        t = x[:, time_dim]
        big = jnp.finfo(x.dtype).max
        lo = jnp.min(jnp.where(w > 0, t, big))
        hi = jnp.max(jnp.where(w > 0, t, -big))
        s = (t - lo) / jnp.maximum(hi - lo, 1e-12)
        idx = jnp.clip(jnp.floor(s * jnp.asarray(k_on, x.dtype)).astype(jnp.int32), 0, k_on - 1)
        resp = jax.nn.one_hot(idx, K, dtype=x.dtype)
    elif init == "random":
        resp = jax.random.uniform(key, (x.shape[0], K), x.dtype)
        if active is not None:
            resp = jnp.where(active[None], resp, 0.0)
        resp = resp / jnp.sum(resp, 1, keepdims=True)
    else:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    return _m_step(x.T, w, resp.T, reg, active)


def _validate(data, n_components, sample_weight, reg, tol):
    x = as_float(data, "data", (None, None))
    K = check_int(n_components, "n_components", minimum=1)
    w = None
    if sample_weight is not None:
        w = jnp.asarray(sample_weight, x.dtype)
        if w.shape != (x.shape[0],):
            raise ValueError(f"sample_weight must have shape ({x.shape[0]},), got {w.shape}")
        check_finite(w, "sample_weight")
        check_positive(w, "sample_weight", allow_zero=True)
    n_valid = x.shape[0] if w is None else (jnp.sum(w > 0) if is_concrete(w) else None)
    if n_valid is not None and K > int(n_valid):
        raise ValueError(
            f"n_components={K} is larger than the number of (non-zero-weight) samples "
            f"{int(n_valid)}; use at most {int(n_valid)} components"
        )
    check_positive(reg, "reg", allow_zero=True)
    check_positive(tol, "tol", allow_zero=True)
    return x, K, w


def fit_gmm(
    key,
    data,
    n_components: int,
    *,
    sample_weight=None,
    init: str | GMM = "kmeans++",
    reg: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-3,
    time_dim: int = 0,
    n_active=None,
) -> tuple[GMM, EMInfo]:
    """Fit a full-covariance GMM by EM.

    Args:
      key: ``jax.random`` key (k-means++ / random initialization).
      data: ``(N, d)`` samples (for trajectories, columns ``(t, x, y, z)``).
      n_components: ``K`` (static), at most the number of samples.
      sample_weight: optional ``(N,)`` non-negative weights; 0 marks padding, so
        data sets of different sizes vmap when padded to one ``N``.
      init: ``"kmeans++"``, ``"time"`` (equal slices of ``data[:, time_dim]``),
        ``"random"``, or a :class:`GMM` to start from.
      reg: added to covariance diagonals (data units squared) after every M-step.
      max_iter: EM iterations at most (static). tol: stop when the mean
        log-likelihood per sample changes by less than ``tol`` (scikit-learn's rule).
      n_active: optional int (may be traced) in ``1..n_components``: only the first
        ``n_active`` components are fitted; the others keep weight exactly 0 (mean 0,
        identity covariance), so GMR, likelihoods and sampling ignore them. The fit
        equals the ``n_components = n_active`` fit up to float rounding (for the
        ``"time"`` and ``"kmeans++"`` initializations; ``"random"`` draws all
        ``n_components`` columns), so one compiled program sweeps the model size.
        Not with a given starting :class:`GMM` (``ValueError``).

    Returns:
      ``(gmm, info)``: the mixture after the last M-step and :class:`EMInfo`.
    """
    x, K, w = _validate(data, n_components, sample_weight, reg, tol)
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    n_active = check_active(n_active, K)
    w = jnp.ones(x.shape[0], x.dtype) if w is None else w
    if isinstance(init, GMM):
        _no_active_with_given_init(n_active)
        gmm0 = GMM(*(jnp.asarray(a, x.dtype) for a in init))
        if gmm0.means.shape != (K, x.shape[1]):
            raise ValueError(
                f"init means must have shape {(K, x.shape[1])}, got {gmm0.means.shape}"
            )
        return _em(x, w, gmm0, reg, tol, max_iter)
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    reg, tol = jnp.asarray(reg, x.dtype), jnp.asarray(tol, x.dtype)
    return _fit_core(key, x, w, reg, tol, K, init, max_iter, time_dim, n_active)


def check_active(n_active, K: int):
    """``n_active`` (None, or an int in ``1..K``; a traced value passes unchecked) as
    an int32 array or None."""
    if n_active is None:
        return None
    if is_concrete(n_active):
        value = np.asarray(n_active)
        if value.shape != () or not np.issubdtype(value.dtype, np.integer):
            raise TypeError(f"n_active must be an int, got {n_active!r}")
        if not 1 <= int(value) <= K:
            raise ValueError(f"n_active must lie in 1..n_components = {K}, got {int(value)}")
    return jnp.asarray(n_active, jnp.int32)


def _no_active_with_given_init(n_active):
    """A given starting model has its own components: ``n_active`` would switch them
    off only after the first E-step, so the two are refused together."""
    if n_active is not None:
        raise ValueError(
            "n_active needs init 'kmeans++', 'time' or 'random'; a given starting model "
            "sets its own components (give the switched-off ones weight 0 instead)"
        )


@partial(jax.jit, static_argnames=("K", "init", "max_iter", "time_dim"))
def _fit_core(key, x, w, reg, tol, K, init, max_iter, time_dim, n_active=None):
    """Initialization and EM as one program (eagerly, the initialization alone
    dispatched and compiled dozens of small ops per shape)."""
    gmm0 = initialize(
        key, x, K, sample_weight=w, init=init, reg=reg, time_dim=time_dim, n_active=n_active
    )
    return _em(x, w, gmm0, reg, tol, max_iter, _active(K, n_active))


def _em(x, w, gmm0, reg, tol, max_iter, active=None):
    xt = x.T
    return run_em(
        lambda g: _e_step(g, xt),
        lambda r: _m_step(xt, w, r, reg, active),
        gmm0,
        w,
        tol,
        max_iter,
    )


def run_em(e_step, m_step, params0, w, tol, max_iter: int):
    """EM inside one ``lax.while_loop`` (shared by the GMM and the TP-GMM).

    ``e_step(params) -> (log_resp (K, N), log p(x_n) (N,))``; ``m_step(resp (K, N)) ->
    params``; ``w (N,)`` sample weights. Stops after ``max_iter`` iterations or when the
    mean log-likelihood per (weighted) sample changes by less than ``tol``.
    Returns ``(params, EMInfo)``.
    """
    total = jnp.sum(w)
    steps = jnp.arange(max_iter)

    def cond(state):
        _, _, it, _, change = state
        return (it < max_iter) & (change >= tol)

    def body(state):
        params, hist, it, prev, _ = state
        log_resp, norm = e_step(params)
        ll = jnp.sum(w * norm) / total
        params = m_step(jnp.exp(log_resp))
        hist = jnp.where(steps >= it, ll, hist)
        return params, hist, it + 1, ll, jnp.abs(ll - prev)

    hist = jnp.full((max_iter,), -jnp.inf, w.dtype)
    inf = jnp.asarray(jnp.inf, w.dtype)
    init = (params0, hist, jnp.asarray(0), -inf, inf)
    params, hist, it, _, change = lax.while_loop(cond, body, init)
    return params, EMInfo(hist, it, change < tol)
