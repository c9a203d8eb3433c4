"""Prediction confidence with a forgetting factor (thesis 4.3, eqs. 4.8-4.9).

The likelihood of an observation ``z`` under the prediction ``z_hat`` made one step
earlier is the *unnormalized* Gaussian ``L = exp(-(z - z_hat)^2 / (2 rho^2))`` (4.8),
``rho`` the predicted standard deviation of the position (the thesis writes
"variance"; its square root is what scales the exponent). The confidence is the
forgetting-weighted mean ``C_t = sum_i phi^(t-i) L_i / sum_i phi^(t-i)`` (4.9),
computed recursively as two running sums ``N_t = phi N_{t-1} + L_t`` and
``D_t = phi D_{t-1} + 1``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax._checks import as_float, check_positive, is_concrete

__all__ = [
    "check_phi",
    "confidence",
    "confidence_step",
    "likelihood",
    "predictive_confidence",
]


def check_phi(phi) -> None:
    """Raise ``ValueError`` unless concrete ``phi`` lies in (0, 1]."""
    if not is_concrete(phi):
        return
    p = np.asarray(phi)
    if np.isnan(p).any() or (p <= 0).any() or (p > 1).any():
        raise ValueError(f"phi (the forgetting factor) must lie in (0, 1], got {phi!r}")


def likelihood(z, pred, var):
    """Eq. 4.8: ``exp(-(z - pred)^2 / (2 var))``; ``var = rho^2`` is the predicted variance.

    A NaN ``z`` (no observation) gives NaN, which :func:`confidence` skips.
    """
    z, pred, var = jnp.asarray(z), jnp.asarray(pred), jnp.asarray(var)
    return jnp.exp(-0.5 * (z - pred) ** 2 / var)


def predictive_confidence(z, pred, var, r):
    """Beyond the thesis: the two-sided p-value of the innovation under the proper
    predictive distribution ``N(pred, var + r)`` (state *and* measurement noise):
    ``2 (1 - Phi(|z - pred| / sqrt(var + r)))``, in [0, 1]; a calibrated drop-in for 4.8.
    """
    s = jnp.sqrt(jnp.asarray(var) + jnp.asarray(r))
    return jax.scipy.special.erfc(jnp.abs(jnp.asarray(z) - jnp.asarray(pred)) / (s * jnp.sqrt(2.0)))


def confidence_step(sums, lik, phi):
    """One step of eq. 4.9: ``(N, D) -> (phi N + L, phi D + 1)`` and ``C = N / D``.

    A NaN likelihood (no observation) decays both sums and adds nothing. Returns
    ``((N, D), C)``; start from ``(0, 0)``.
    """
    num, den = sums
    ok = ~jnp.isnan(lik)
    num = phi * num + jnp.where(ok, lik, 0.0)
    den = phi * den + ok.astype(num.dtype)
    return (num, den), num / jnp.maximum(den, jnp.finfo(num.dtype).tiny)


def confidence(likelihoods, phi):
    """Eq. 4.9 along the last axis of ``likelihoods (..., T)``, recursively.

    NaN likelihoods (missing observations) leave both running sums decayed but add
    nothing. ``phi`` in (0, 1] (may be traced; vmap over it for a sweep).

    Returns ``(..., T)`` confidences in [0, 1].
    """
    check_phi(phi)
    L = as_float(likelihoods, "likelihoods", (..., None), allow_nan=True)
    check_positive(L[~jnp.isnan(L)] if is_concrete(L) else 0.0, "likelihoods", allow_zero=True)
    L = jnp.moveaxis(L, -1, 0)
    phi = jnp.asarray(phi, L.dtype)

    zero = jnp.zeros(L.shape[1:], L.dtype)
    _, c = lax.scan(lambda sums, lik: confidence_step(sums, lik, phi), (zero, zero), L)
    return jnp.moveaxis(c, 0, -1)
