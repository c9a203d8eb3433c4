"""Eager input validation at the public boundary.

Every check runs only on concrete values: inside ``jit``/``vmap`` the arguments are
tracers and the checks are skipped, so the jitted core stays branch-free. Callers
that want validation call the public function eagerly once (or validate before
jitting); wrong *shapes* are still caught under tracing because shapes are static.
"""

from __future__ import annotations

import jax
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds values (not a tracer), so value checks can run."""
    return not isinstance(x, jax.core.Tracer)


def is_concrete_tree(tree) -> bool:
    """True when no leaf of the pytree ``tree`` is a tracer: a call on values, not
    under a trace (a jitted function then runs compiled, where under a trace it would
    nest a program of its own)."""
    return all(map(is_concrete, jax.tree.leaves(tree)))


def real_float(x, name: str):
    """``x`` as a real floating JAX array: integers and half precision become the
    default float; complex, bool and non-numeric input is a ``TypeError`` naming ``name``."""
    try:
        x = jax.numpy.asarray(x)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a real numeric array, got {type(x).__name__}") from err
    kind = x.dtype.kind
    if kind == "c":
        raise TypeError(f"{name} must be real, got complex dtype {x.dtype}")
    if kind not in "iuf":
        raise TypeError(f"{name} must be a real numeric array, got dtype {x.dtype}")
    if kind != "f" or x.dtype.itemsize < 4:
        x = x.astype(jax.numpy.result_type(float))
    return x


def as_float(x, name: str, shape=None, *, allow_nan: bool = False, allow_empty: bool = False):
    """Validate an array at the public boundary; returns it as a real float array.

    ``shape``: a tuple of sizes, ``None`` for any size, and an optional leading
    ``...`` for any batch dimensions (``(..., 3, 3)``). Raises ``ValueError`` naming
    ``name`` on a wrong shape, an empty array (unless ``allow_empty``), NaN (unless
    ``allow_nan``) or inf, and ``TypeError`` on complex, bool or non-numeric input.
    """
    x = real_float(x, name)
    if shape is not None:
        batch = bool(shape) and shape[0] is Ellipsis
        core = tuple(shape[1:]) if batch else tuple(shape)
        rank_ok = x.ndim >= len(core) if batch else x.ndim == len(core)
        tail = x.shape[x.ndim - len(core) :] if rank_ok else ()
        if not rank_ok or any(s is not None and s != t for s, t in zip(core, tail, strict=True)):
            form = ", ".join(
                "..." if s is Ellipsis else ("n" if s is None else str(s)) for s in shape
            )
            raise ValueError(f"{name} must have shape ({form}), got {x.shape}")
    if x.size == 0 and not allow_empty:
        raise ValueError(f"{name} is empty (shape {x.shape})")
    check_finite(x, name, allow_nan=allow_nan)
    return x


def _as_float_array(x, name, ndim, form, allow_nan, minimum, what):
    x = real_float(x, name)
    if x.ndim == ndim - 1:
        x = x[..., None]
    if x.ndim != ndim:
        raise ValueError(f"{name} must be {form}, got shape {x.shape}")
    if x.shape[0] < minimum:
        raise ValueError(f"{name} must hold at least {minimum} {what}, got {x.shape[0]}")
    if x.size == 0:
        raise ValueError(f"{name} is empty (shape {x.shape})")
    check_finite(x, name, allow_nan=allow_nan)
    return x


def as_series(x, name: str, *, allow_nan: bool = False, min_length: int = 1):
    """Validate a time series and return it as a ``(T, d)`` float array.

    A ``(T,)`` input is promoted to ``(T, 1)``. Raises ``ValueError`` naming
    ``name`` on a wrong rank, an empty series, or NaN/inf (NaN allowed only when
    ``allow_nan``; inf is never allowed).
    """
    form = "a time series of shape (T, d) or (T,)"
    return _as_float_array(x, name, 2, form, allow_nan, min_length, "samples")


def as_batch(xs, name: str, *, allow_nan: bool = False, min_series: int = 1):
    """Validate a batch of equal-length series ``(N, T, d)`` (``(N, T)`` promoted)."""
    form = "a batch of time series of shape (N, T, d) or (N, T)"
    return _as_float_array(xs, name, 3, form, allow_nan, min_series, "series")


def check_finite(x, name: str, *, allow_nan: bool = False) -> None:
    """Raise ``ValueError`` if concrete ``x`` holds NaN (unless allowed) or inf."""
    if not is_concrete(x):
        return
    a = np.asarray(x)
    if np.isinf(a).any():
        raise ValueError(f"{name} contains inf; expected finite values")
    if not allow_nan and np.isnan(a).any():
        raise ValueError(
            f"{name} contains NaN; this function does not accept missing samples "
            "(use the missing-data functions: pchip_fill, generalize_interpolated, "
            "generalize_mdtw)"
        )


def check_positive(value, name: str, *, allow_zero: bool = False) -> None:
    """Raise ``ValueError`` if concrete scalar ``value`` is not > 0 (or >= 0)."""
    if not is_concrete(value):
        return
    v = np.asarray(value)
    bad = (v < 0) if allow_zero else (v <= 0)
    if np.isnan(v).any() or bad.any():
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {rel}, got {value!r}")


def check_int(value, name: str, *, minimum: int | None = None) -> int:
    """Return ``value`` as a Python int, or raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)
