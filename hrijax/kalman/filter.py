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

from hrijax._checks import check_finite, check_positive

__all__ = [
    "KFResult",
    "KFState",
    "LinearGaussianModel",
    "constant_acceleration_model",
    "kf_filter",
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
    innovations ``(T, m)``: ``z_t - H x_{t|t-1}`` (NaN where ``z_t`` was missing).
    """

    means: jax.Array
    covs: jax.Array
    predictions: jax.Array
    pred_variances: jax.Array
    innovations: jax.Array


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


def kf_predict(model: LinearGaussianModel, state: KFState) -> KFState:
    """Time update: ``x = F x``, ``P = F P F^T + Q`` (symmetrized)."""
    mean = model.F @ state.mean
    cov = model.F @ state.cov @ model.F.T + model.Q
    return KFState(mean, 0.5 * (cov + cov.T))


def kf_update(model: LinearGaussianModel, state: KFState, z):
    """Measurement update in Joseph form; a NaN ``z`` leaves the state unchanged.

    Returns ``(state, innovation)``.
    """
    z = jnp.atleast_1d(jnp.asarray(z, model.F.dtype))
    H, R = model.H, model.R
    S = H @ state.cov @ H.T + R
    K = jnp.linalg.solve(S, H @ state.cov).T  # P H^T S^-1 (S and P symmetric)
    missing = jnp.any(jnp.isnan(z))
    nu = jnp.where(missing, 0.0, z - H @ state.mean)
    mean = state.mean + K @ nu
    A = jnp.eye(state.mean.shape[0], dtype=model.F.dtype) - K @ H
    cov = A @ state.cov @ A.T + K @ R @ K.T
    cov = 0.5 * (cov + cov.T)
    new = KFState(jnp.where(missing, state.mean, mean), jnp.where(missing, state.cov, cov))
    return new, jnp.where(missing, jnp.nan, nu)


def kf_step(model: LinearGaussianModel, state: KFState, z):
    """One step: update with ``z`` (the state was predicted for this step), then predict.

    Returns ``(predicted_state, (filtered_state, prediction, pred_variance, innovation))``
    where ``prediction = H x_{t+1|t}`` is eq. 4.7 and ``pred_variance = H P H^T``.
    """
    filtered, nu = kf_update(model, state, z)
    pred = kf_predict(model, filtered)
    H = model.H
    return pred, (filtered, H @ pred.mean, H @ pred.cov @ H.T, nu)


def kf_filter(model: LinearGaussianModel, zs, *, init: KFState | None = None) -> KFResult:
    """Filter a sequence ``zs (T,)`` or ``(T, m)`` (NaN = missing) in one ``lax.scan``.

    ``init`` is the state *predicted* for step 0 (default :func:`kf_init` at ``zs[0]``).
    """
    zs = jnp.asarray(zs, model.F.dtype)
    if zs.ndim == 1:
        zs = zs[:, None]
    if zs.ndim != 2 or zs.shape[1] != model.H.shape[0]:
        raise ValueError(f"zs must have shape (T,) or (T, {model.H.shape[0]}), got {zs.shape}")
    check_finite(zs, "zs", allow_nan=True)
    if init is None:
        init = kf_init(model, jnp.nan_to_num(zs[0]))

    def step(state, z):
        return kf_step(model, state, z)

    _, (filt, pred, var, nu) = lax.scan(step, init, zs)
    return KFResult(filt.mean, filt.cov, pred, var, nu)
