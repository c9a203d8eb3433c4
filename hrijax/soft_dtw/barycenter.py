"""Barycenters of time series beyond the thesis' template + weighted average.

* :func:`dba`: DTW barycenter averaging (Petitjean et al. 2011).
* :func:`soft_dtw_barycenter`: minimizes the weighted soft-DTW to the series
  (Cuturi & Blondel 2017) with optax's L-BFGS.

Both run a fixed number of iterations under ``lax.scan`` and report the objective's
history and ``converged`` instead of stopping in Python.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from hrijax._checks import as_batch, as_series, check_int, check_positive
from hrijax._parallel import check_devices, split_over
from hrijax._xla import wide_jit
from hrijax.soft_dtw import _engine
from hrijax.soft_dtw._windowed import dtw_paths_to_data, soft_dtw_to_data

__all__ = ["BarycenterResult", "dba", "soft_dtw_barycenter"]


class BarycenterResult(NamedTuple):
    """Attributes:
    barycenter: ``(T, d)``.
    losses: ``(n_iter,)`` objective before each iteration's update.
    converged: ``()`` bool, relative change of the last step below ``tol``.
    """

    barycenter: jax.Array
    losses: jax.Array
    converged: jax.Array


def _prepare(xs, weights, init, n_iter, allow_missing=False):
    xs = as_batch(xs, "xs", allow_nan=allow_missing)
    N, T, d = xs.shape
    if weights is None:
        weights = jnp.full((N,), 1.0 / N, xs.dtype)
    else:
        weights = jnp.asarray(weights, xs.dtype)
        if weights.shape != (N,):
            raise ValueError(f"weights must have shape ({N},), got {weights.shape}")
        check_positive(weights, "weights", allow_zero=True)
        check_positive(weights.sum(), "weights.sum()")
        weights = weights / weights.sum()
    if init is None and allow_missing:
        raise ValueError("init is required when xs has missing samples (allow_missing=True)")
    if init is None:
        init = xs[0] if N == 1 else _medoid(xs)
    else:
        init = as_series(init, "init")
        if init.shape[1] != d:
            raise ValueError(f"init must have d = {d} columns, got shape {init.shape}")
    n_iter = check_int(n_iter, "n_iter", minimum=1)
    return xs, weights, init.astype(xs.dtype), n_iter


def _medoid(xs):
    from hrijax.soft_dtw.pipeline import select_template

    return xs[select_template(xs)]


def _converged(losses, tol):
    last, prev = losses[-1], losses[-2] if losses.shape[0] > 1 else jnp.inf
    return jnp.abs(prev - last) <= tol * jnp.maximum(jnp.abs(last), 1e-12)


@wide_jit(static_argnames=("n_iter", "band_rows"))
def _dba_core(xs, weights, init, band, n_iter, tol, band_rows=None):
    L = init.shape[0]
    T = xs.shape[1]

    def step(z, _):
        zs = jnp.broadcast_to(z, (xs.shape[0], *z.shape))
        distance, path, _ = dtw_paths_to_data(zs, xs, band, "sqeuclidean", band_rows)
        ok = path[..., 0] >= 0  # (N, K)
        seg = jnp.where(ok, path[..., 0], L)
        vals = xs[jnp.arange(xs.shape[0])[:, None], jnp.clip(path[..., 1], 0, T - 1)]
        w = jnp.where(ok, weights[:, None], 0.0)
        sums = jax.ops.segment_sum(
            (w[..., None] * vals).reshape(-1, xs.shape[2]), seg.reshape(-1), num_segments=L + 1
        )[:L]
        counts = jax.ops.segment_sum(w.reshape(-1), seg.reshape(-1), num_segments=L + 1)[:L]
        new = sums / jnp.maximum(counts, 1e-30)[:, None]
        return new, jnp.sum(weights * distance)

    z, losses = jax.lax.scan(step, init, None, length=n_iter)
    return BarycenterResult(z, losses, _converged(losses, tol))


def dba(xs, *, weights=None, init=None, n_iter: int = 10, band=None, tol: float = 1e-6):
    """DTW barycenter averaging (Petitjean et al. 2011), optionally weighted.

    Alternates (1) DTW alignment of the barycenter to every series with the squared
    Euclidean local cost and (2) replacing each barycenter sample by the weighted
    mean of the samples aligned to it. Step (2) is the exact minimizer for fixed
    alignments, so the objective ``sum_s w_s DTW_sq(z, x_s)`` never increases.

    Args:
      xs: ``(N, T, d)`` finite series.
      weights: optional ``(N,)`` non-negative weights (normalized to sum 1).
      init: optional ``(L, d)`` starting barycenter; default the DTW medoid.
      n_iter: iterations. band: optional Sakoe-Chiba half-width.
      tol: relative change of the objective that counts as converged.

    Returns:
      :class:`BarycenterResult` (``losses`` in squared units of the data).
    """
    xs, weights, init, n_iter = _prepare(xs, weights, init, n_iter)
    # a band known when tracing: only its rows are swept
    b, rows = _engine.band_args(band, init.shape[0], xs.shape[1])
    return _dba_core(xs, weights, init, b, n_iter, jnp.asarray(tol, xs.dtype), rows)


@wide_jit(static_argnames=("n_iter", "metric", "optimizer", "devices"))
def _sdtw_bary_core(xs, weights, init, gamma, band, n_iter, tol, metric, optimizer, lr, devices):
    N = xs.shape[0]
    present = (~jnp.isnan(xs).any(axis=2)).astype(xs.dtype)  # (N, T): missing costs nothing
    xs = jnp.where(present[..., None] > 0, xs, 0.0)

    def values(zs, ys, w):
        return soft_dtw_to_data(zs, ys, gamma, band, metric, y_weight=w)

    def objective(z):
        zs = jnp.broadcast_to(z, (N, *z.shape))
        if devices is None:
            vals = values(zs, xs, present)
        else:  # each device aligns the barycenter to its share of the series
            vals = split_over(devices, values, zs, xs, present)
        return jnp.sum(weights * vals)

    if optimizer == "lbfgs":
        opt = optax.lbfgs()
        value_and_grad = optax.value_and_grad_from_state(objective)

        def step(carry, _):
            z, state = carry
            value, grad = value_and_grad(z, state=state)
            with jax.numpy_dtype_promotion("standard"):  # optax's line search promotes
                updates, state = opt.update(
                    grad, state, z, value=value, grad=grad, value_fn=objective
                )
            return (optax.apply_updates(z, updates), state), value
    else:  # adam: one value+grad per iteration, no line search (cheap under vmap)
        opt = optax.adam(lr)

        def step(carry, _):
            z, state = carry
            value, grad = jax.value_and_grad(objective)(z)
            with jax.numpy_dtype_promotion("standard"):  # optax's bias correction promotes
                updates, state = opt.update(grad, state, z)
            return (optax.apply_updates(z, updates), state), value

    (z, _), losses = jax.lax.scan(step, (init, opt.init(init)), None, length=n_iter)
    return BarycenterResult(z, losses, _converged(losses, tol))


def soft_dtw_barycenter(
    xs,
    gamma: float,
    *,
    weights=None,
    init=None,
    n_iter: int = 30,
    band=None,
    tol: float = 1e-6,
    metric: str = "sqeuclidean",
    allow_missing: bool = False,
    optimizer: str = "lbfgs",
    learning_rate: float = 0.01,
    devices=None,
):
    """Soft-DTW barycenter: ``argmin_z sum_s w_s sdtw_gamma(z, x_s)`` by L-BFGS (optax).

    Args:
      xs: ``(N, T, d)`` finite series.
      gamma: soft-DTW smoothing > 0.
      weights, init, band, tol: as :func:`dba`.
      n_iter: L-BFGS iterations (each with a zoom line search).
      metric: local cost, as :func:`soft_dtw`.
      optimizer: ``"lbfgs"`` (optax L-BFGS with a zoom line search, default) or
        ``"adam"`` (fixed ``learning_rate``, one gradient per iteration: much cheaper
        under ``vmap``, where a line search runs as long as its slowest member).
      learning_rate: Adam's step size (units of the data).
      allow_missing: accept NaN samples in ``xs``: a missing sample costs nothing
        wherever it is aligned, so only observed samples shape the barycenter (beyond
        the thesis' 2.5; ``init`` is then required, e.g. the interpolation approach's
        result).
      devices: optional sequence of devices to split the series over at every
        objective evaluation, e.g. ``jax.devices()`` (on a CPU, one host device per
        core: ``jax.config.update("jax_num_cpu_devices", n)`` before JAX starts). The
        objective is the same up to float rounding; over many L-BFGS iterations the
        rounding can move the iterate a little (1e-3 of the data's scale measured).

    Returns:
      :class:`BarycenterResult`.

    On a CPU with float32 series of at most 4 dimensions the objective's soft-DTW runs
    in C (built on first use with the system's compiler and cached; README, "The
    DTW kernels in C"), else in XLA's loops: the same result up to
    float rounding. ``HRIJAX_NATIVE=0`` forces the XLA loops.
    """
    xs, weights, init, n_iter = _prepare(xs, weights, init, n_iter, allow_missing)
    check_positive(gamma, "gamma")
    if metric not in ("euclidean", "sqeuclidean"):
        raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")
    if optimizer not in ("lbfgs", "adam"):
        raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    check_positive(learning_rate, "learning_rate")
    b = _engine.band_value(band, init.shape[0], xs.shape[1])
    gamma = jnp.asarray(gamma, xs.dtype)
    tol = jnp.asarray(tol, xs.dtype)
    lr = jnp.asarray(learning_rate, xs.dtype)
    devices = check_devices(devices)
    return _sdtw_bary_core(xs, weights, init, gamma, b, n_iter, tol, metric, optimizer, lr, devices)
