"""Batched linear Kalman filter and the constant-acceleration model (thesis 4.3, eqs. 4.2-4.7).

The human's end of the table is tracked in one dimension (height) with the state
``x = (position, velocity, acceleration)`` and the transition of eq. 4.5; only the
position is observed (4.6). Units: whatever the caller uses for positions (we use
mm, so the thesis' R = 0.7 cm^2 is 70 mm^2; see :func:`constant_acceleration_model`),
one time unit per step (dt = 1 step = 100 ms in the thesis).

Everything is a pure function of arrays: ``kf_filter`` is one ``lax.scan`` over
``kf_step``, so it vmaps over trials and over model parameters. The update uses the
Joseph form and symmetrizes the covariance. A NaN observation (a dropped frame)
skips the update (the prediction carries on).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from hrijax._checks import as_float, check_finite, check_positive
from hrijax.kalman.confidence import likelihood as _likelihood_4_8

__all__ = [
    "KFResult",
    "KFState",
    "KFStep",
    "LinearGaussianModel",
    "constant_acceleration_model",
    "kf_filter",
    "kf_filter_batch",
    "kf_init",
    "kf_predict",
    "kf_step",
    "kf_update",
]


class LinearGaussianModel(NamedTuple):
    """``x' = F x + w, w ~ N(0, Q)``; ``z = H x + v, v ~ N(0, R)``.

    F ``(n, n)``, H ``(m, n)``, Q ``(n, n)``, R ``(m, m)``.
    """

    F: jax.Array
    H: jax.Array
    Q: jax.Array
    R: jax.Array


class KFState(NamedTuple):
    """Filtered ``mean (n,)`` and ``cov (n, n)``."""

    mean: jax.Array
    cov: jax.Array


class KFResult(NamedTuple):
    """Per step ``t`` of ``kf_filter``:

    means ``(T, n)``, covs ``(T, n, n)``: filtered state after observation ``t``;
    predictions ``(T, m)``: the one-step prediction of observation ``t + 1`` (eq. 4.7);
    pred_variances ``(T, m, m)``: its variance ``H P_{t+1|t} H^T`` (state uncertainty
    only; add R for the variance of the next *measurement*);
    innovations ``(T, m)``: ``z_t - H x_{t|t-1}`` (NaN where ``z_t`` was missing);
    log_likelihoods ``(T,)``: ``log N(z_t; H x_{t|t-1}, H P_{t|t-1} H^T + R)``, the
    marginal log-likelihood of each observation (0 where ``z_t`` was missing; their
    sum is the sequence's log-likelihood, as dynamax's ``marginal_loglik``);
    likelihoods ``(T,)``: eq. 4.8 for ``z_t`` under the prediction made at step
    ``t - 1`` (``exp(-nu^T (H P_{t|t-1} H^T)^-1 nu / 2)``; NaN where missing), already
    aligned: ``confidence(result.likelihoods, phi)`` is eq. 4.9.
    """

    means: jax.Array
    covs: jax.Array
    predictions: jax.Array
    pred_variances: jax.Array
    innovations: jax.Array
    log_likelihoods: jax.Array
    likelihoods: jax.Array


class KFStep(NamedTuple):
    """What one :func:`kf_step` reports for its observation ``z_t``.

    filtered: :class:`KFState` after ``z_t``; prediction ``(m,)``: ``H x_{t+1|t}``
    (eq. 4.7); pred_variance ``(m, m)``: ``H P_{t+1|t} H^T``; innovation ``(m,)``;
    log_likelihood ``()`` and likelihood ``()`` of ``z_t`` (see :class:`KFResult`).
    """

    filtered: KFState
    prediction: jax.Array
    pred_variance: jax.Array
    innovation: jax.Array
    log_likelihood: jax.Array
    likelihood: jax.Array


def constant_acceleration_model(dt=1.0, q=1.0, r=70.0) -> LinearGaussianModel:
    """The constant-acceleration model of eqs. 4.2-4.6 for one coordinate.

    ``F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]``, ``H = [1, 0, 0]``,
    ``Q = q [[dt^4/4, dt^3/2, dt^2/2], [dt^3/2, dt^2, dt], [dt^2/2, dt, 1]]`` (a
    piecewise-constant white acceleration increment of variance ``q`` per step, as
    filterpy's ``Q_discrete_white_noise``; the thesis does not give Q), ``R = r``.

    Args:
      dt: step length (> 0; thesis 1 step = 100 ms). q: process noise variance
        (>= 0, position units^2 / step^4). r: measurement variance (> 0, position
        units^2; the thesis' 0.7 is read as cm^2, i.e. 70 mm^2, an 8 mm std).
    Parameters may be traced (vmap over them); checks run on concrete values.
    """
    check_positive(dt, "dt")
    check_positive(q, "q", allow_zero=True)
    check_positive(r, "r")
    return _constant_acceleration(dt, q, r)


@jax.jit  # one program, not a dozen eager ops (each compiles on its own)
def _constant_acceleration(dt, q, r) -> LinearGaussianModel:
    dt = jnp.asarray(dt, jnp.result_type(float))
    F = jnp.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dt.dtype)
    F = F.at[0, 1].set(dt).at[1, 2].set(dt).at[0, 2].set(0.5 * dt**2)
    g = jnp.stack([0.5 * dt**2, dt, jnp.ones_like(dt)])
    Q = jnp.asarray(q, dt.dtype) * jnp.outer(g, g)
    H = jnp.array([[1.0, 0.0, 0.0]], dt.dtype)
    R = jnp.reshape(jnp.asarray(r, dt.dtype), (1, 1))
    return LinearGaussianModel(F, H, Q, R)


def kf_init(model: LinearGaussianModel, z0, *, var0=None) -> KFState:
    """Start at the first observation: position ``z0``, zero velocity/acceleration.

    ``var0`` (default ``R`` for the position and ``100 R`` for the others) sets the
    diagonal initial covariance.
    """
    n = model.F.shape[0]
    z0 = jnp.atleast_1d(jnp.asarray(z0, model.F.dtype))
    mean = jnp.zeros(n, model.F.dtype).at[: z0.shape[0]].set(z0)
    r = model.R[0, 0]
    diag = jnp.full(n, 100.0, model.F.dtype) * r if var0 is None else jnp.broadcast_to(var0, (n,))
    diag = diag.at[0].set(r) if var0 is None else diag
    return KFState(mean, jnp.diag(diag))


def _mm(a, b):
    """``a @ b`` for tiny matrices as a broadcast multiply-sum: under ``vmap`` over many
    trials XLA CPU fuses it into one elementwise loop (batched tiny dots are slow)."""
    if b.ndim == 1:
        return jnp.sum(a * b[None, :], axis=1)
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def kf_predict(model: LinearGaussianModel, state: KFState) -> KFState:
    """Time update: ``x = F x``, ``P = F P F^T + Q`` (symmetrized)."""
    mean = _mm(model.F, state.mean)
    cov = _mm(_mm(model.F, state.cov), model.F.T) + model.Q
    return KFState(mean, 0.5 * (cov + cov.T))


def _gain(model: LinearGaussianModel, cov):
    """Kalman gain ``P H^T S^-1`` with ``S = H P H^T + R``: ``(n, m)``."""
    HP = _mm(model.H, cov)
    S = _mm(HP, model.H.T) + model.R
    if S.shape == (1, 1):  # one observed coordinate: no solve
        return HP.T / S[0, 0]
    return jnp.linalg.solve(S, HP).T  # S and P symmetric


def kf_update(model: LinearGaussianModel, state: KFState, z):
    """Measurement update in Joseph form; a NaN ``z`` leaves the state unchanged.

    Returns ``(state, innovation)``.
    """
    z = jnp.atleast_1d(jnp.asarray(z, model.F.dtype))
    H, R = model.H, model.R
    K = _gain(model, state.cov)
    missing = jnp.any(jnp.isnan(z))
    nu = jnp.where(missing, 0.0, z - _mm(H, state.mean))
    mean = state.mean + _mm(K, nu)
    A = jnp.eye(state.mean.shape[0], dtype=model.F.dtype) - _mm(K, H)
    cov = _mm(_mm(A, state.cov), A.T) + _mm(_mm(K, R), K.T)
    cov = 0.5 * (cov + cov.T)
    new = KFState(jnp.where(missing, state.mean, mean), jnp.where(missing, state.cov, cov))
    return new, jnp.where(missing, jnp.nan, nu)


def _observation_likelihoods(nu, prior_var, R):
    """Marginal log-likelihood (0 if missing) and eq. 4.8 (NaN if missing) of an
    innovation ``nu (m,)`` with prior observation variance ``prior_var (m, m)``."""
    missing = jnp.any(jnp.isnan(nu))
    nu0 = jnp.where(missing, 0.0, nu)
    S = prior_var + R
    m = nu.shape[0]
    if m == 1:  # one observed coordinate: no solve
        maha_s = nu0[0] ** 2 / S[0, 0]
        logdet = jnp.log(S[0, 0])
    else:
        maha_s = nu0 @ jnp.linalg.solve(S, nu0)
        logdet = jnp.linalg.slogdet(S)[1]
    loglik = -0.5 * (maha_s + logdet + m * jnp.log(2 * jnp.pi))
    if m == 1:
        lik = _likelihood_4_8(nu[0], 0.0, prior_var[0, 0])
    else:
        lik = jnp.exp(-0.5 * (nu0 @ jnp.linalg.solve(prior_var, nu0)))
    return jnp.where(missing, 0.0, loglik), jnp.where(missing, jnp.nan, lik)


def kf_step(model: LinearGaussianModel, state: KFState, z):
    """One step: update with ``z`` (the state was predicted for this step), then predict.

    Returns ``(predicted_state, KFStep)``: the state predicted for the next step and
    what this step reports (:class:`KFStep`: the filtered state, the one-step
    prediction of eq. 4.7 and its variance, the innovation, and the likelihoods of
    ``z`` under this step's prediction).
    """
    H = model.H
    prior_var = _mm(_mm(H, state.cov), H.T)
    filtered, nu = kf_update(model, state, z)
    pred = kf_predict(model, filtered)
    loglik, lik = _observation_likelihoods(nu, prior_var, model.R)
    return pred, KFStep(filtered, _mm(H, pred.mean), _mm(_mm(H, pred.cov), H.T), nu, loglik, lik)


def kf_filter(model: LinearGaussianModel, zs, *, init: KFState | None = None) -> KFResult:
    """Filter a sequence ``zs (T,)`` or ``(T, m)`` (NaN = missing) in one ``lax.scan``.

    ``init`` is the state *predicted* for step 0 (default :func:`kf_init` at ``zs[0]``).
    """
    zs = as_float(zs, "zs", allow_nan=True).astype(model.F.dtype)
    if zs.ndim == 1:
        zs = zs[:, None]
    if zs.ndim != 2 or zs.shape[1] != model.H.shape[0]:
        raise ValueError(f"zs must have shape (T,) or (T, {model.H.shape[0]}), got {zs.shape}")
    if init is None:
        init = kf_init(model, jnp.nan_to_num(zs[0]))

    def step(state, z):
        return kf_step(model, state, z)

    _, out = lax.scan(step, init, zs)
    return KFResult(
        out.filtered.mean,
        out.filtered.cov,
        out.prediction,
        out.pred_variance,
        out.innovation,
        out.log_likelihood,
        out.likelihood,
    )


def kf_filter_batch(model: LinearGaussianModel, zs, *, missing: bool = True) -> KFResult:
    """Filter many trials of one observed coordinate, ``zs (B, T)`` -> batch-first result.

    The same recursion as :func:`kf_filter` (Joseph form, started by :func:`kf_init` at
    each trial's first sample). Without missing samples the covariances and gains do
    not depend on the data: they are computed once for all trials (as a vmapped
    dynamax filter gets for free) and only the means are batched, with the trials in
    the minor dimension so the 3 x 3 algebra is an elementwise loop over ``B`` (about
    20x faster than ``vmap(kf_filter)`` for 10^4 trials). With missing samples every
    trial carries its own covariance and this is ``vmap(kf_filter)``.

    Args:
      model: a model with one observed coordinate (others go through ``vmap(kf_filter)``).
      zs: ``(B, T)`` observations. missing: ``True`` (the default: NaN frames skip the
        update, each trial its own covariance) or ``False`` (the fast path: no NaN
        allowed, one shared covariance; a concrete ``zs`` with NaN is an error, and
        inside ``jit`` a NaN would spread through its trial). The choice is the
        caller's, never made from the data, so it cannot switch silently under ``jit``.
    """
    zs = as_float(zs, "zs", (None, None), allow_nan=True).astype(model.F.dtype)
    if model.H.shape[0] != 1:
        return jax.vmap(lambda z: kf_filter(model, z))(zs)
    if not isinstance(missing, bool):
        raise TypeError(f"missing must be True or False, got {missing!r}")
    check_finite(zs, "zs", allow_nan=missing)
    if missing:  # each trial its own covariance: the plain filter, vmapped
        return jax.vmap(lambda z: kf_filter(model, z))(zs)
    return _batch_shared(model, zs)


def _batch_shared(model, zs):
    """No missing samples: one covariance/gain sequence, batched means."""
    F, H, Q, R = model
    B, T = zs.shape
    init = kf_init(model, jnp.zeros((), zs.dtype))
    h = H[0]

    def cov_step(P, _):
        new, _ = kf_update(model, KFState(jnp.zeros_like(init.mean), P), jnp.zeros(1, zs.dtype))
        pred = kf_predict(model, new)
        return pred.cov, (new.cov, pred.cov, _gain(model, P)[:, 0], h @ P @ h)

    _, (Pf, Pp, K, prior_var) = lax.scan(cov_step, init.cov, None, length=T)
    x0 = jnp.broadcast_to(init.mean[:, None], (init.mean.shape[0], B)).at[0].set(zs[:, 0])

    def mean_step(x, inp):
        z, k = inp
        nu = z - jnp.sum(h[:, None] * x, axis=0)
        xf = x + k[:, None] * nu[None]
        xp = jnp.sum(F[:, :, None] * xf[None], axis=1)
        return xp, (xf.T, jnp.sum(h[:, None] * xp, axis=0), nu)  # xf.T: (B, n) per step

    _, (xf, pred, nu) = lax.scan(mean_step, x0, (zs.T, K))
    pvar = jnp.einsum("i,tij,j->t", h, Pp, h)
    nu = nu.T  # (B, T)
    S = prior_var + R[0, 0]  # (T,)
    loglik = -0.5 * (nu**2 / S[None] + jnp.log(2 * jnp.pi * S)[None])
    return KFResult(
        jnp.swapaxes(xf, 0, 1),
        jnp.broadcast_to(Pf[None], (B, *Pf.shape)),
        pred.T[..., None],
        jnp.broadcast_to(pvar[None, :, None, None], (B, T, 1, 1)),
        nu[..., None],
        loglik,
        _likelihood_4_8(nu, 0.0, prior_var[None]),
    )
