"""Eager ``jax.random`` draws at a few bucketed sizes (private).

Called outside ``jit``, ``jax.random.split(key, n)``, ``uniform(key, (n,))`` and
``normal(key, (n, ...))`` compile a program for every new ``n`` (0.2-0.4 s each on this
project's 2-core CPU: threefry's rounds are a few hundred ops), and the reproduction
draws keys and random subjects eagerly at many sizes. With partitionable threefry
(``jax_threefry_partitionable``, JAX's default) the bits of element ``i`` of a draw
depend only on the key and ``i``'s row-major index, so the first ``n`` rows of a draw of
``m >= n`` rows are the draw of ``n`` rows, bit for bit. These functions draw at the
next bucket (:func:`bucket`: 512, 4096, 32768, ...) and keep
the first ``n`` rows on the host: one compile per bucket instead of one per size, the
same numbers. Under a trace, for typed key arrays, or without partitionable threefry
they are the plain ``jax.random`` calls.
"""

from __future__ import annotations

import jax
import numpy as np

from hrijax._checks import is_concrete

__all__ = [
    "SMALLEST_BUCKET",
    "bucket",
    "draws_are_prefixes",
    "normal",
    "padded_length",
    "prefix",
    "split",
    "uniform",
]

#: the smallest bucket of leading sizes (every draw of up to 512 rows in one program)
SMALLEST_BUCKET = 512


def bucket(n: int) -> int:
    """The padded leading size a draw of ``n >= 1`` rows is made at: 512, 4096, 32768,
    ... (x8: a draw of a few thousand keys or numbers takes microseconds, its compile a
    few hundred milliseconds, so few buckets beat tight ones)."""
    size = SMALLEST_BUCKET
    while size < n:
        size *= 8
    return size


def draws_are_prefixes() -> bool:
    """Whether a draw's first ``n`` rows are the draw of ``n`` rows (partitionable
    threefry, JAX's default): what lets a program drawing at a padded size give the
    numbers of the unpadded one (these draws, the padded samplers and masks)."""
    return bool(jax.config.jax_threefry_partitionable)


def padded_length(n: int) -> int:
    """The padded length of a program whose random draws run along ``n >= 1`` samples
    (the gesture sampler's demos, ``missing_mask``'s placement): the smallest power of
    two ``>= n``, at least :data:`SMALLEST_BUCKET`. Their work grows with the length,
    so the buckets are tighter than :func:`bucket`'s."""
    return max(SMALLEST_BUCKET, 1 << (int(n) - 1).bit_length())


def _bucketed(key, n) -> bool:
    """Whether a draw of ``n`` rows with ``key`` may run at :func:`bucket` ``(n)``: an
    eager raw ``uint32[2]`` key, a concrete ``n >= 1``, partitionable threefry."""
    return (
        is_concrete(key)
        and isinstance(n, int | np.integer)
        and n >= 1
        and draws_are_prefixes()
        and getattr(key, "dtype", None) == np.uint32
        and getattr(key, "shape", None) == (2,)
    )


def prefix(x, n: int, axis: int = 0):
    """The first ``n`` entries of a padded result ``x`` along ``axis``: sliced on the
    host when ``x`` holds values (an eager slice compiles a program for every ``n``),
    a traced slice under a trace."""
    index = (slice(None),) * axis + (slice(0, n),)
    if not is_concrete(x):
        return x[index]
    return jax.device_put(np.asarray(x)[index])  # jnp.asarray would compile a copy


def split(key, num: int = 2):
    """``jax.random.split(key, num)``: ``(num, 2)`` keys, the same bits."""
    if not _bucketed(key, num):
        return jax.random.split(key, num)
    return prefix(jax.random.split(key, bucket(num)), num)


def uniform(key, shape, dtype=float, minval=0.0, maxval=1.0):
    """``jax.random.uniform(key, shape, dtype, minval, maxval)``, the same numbers."""
    shape = tuple(shape)
    if not shape or not _bucketed(key, shape[0]):
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    draw = jax.random.uniform(key, (bucket(shape[0]), *shape[1:]), dtype, minval, maxval)
    return prefix(draw, shape[0])


def normal(key, shape, dtype=float):
    """``jax.random.normal(key, shape, dtype)``, the same numbers."""
    shape = tuple(shape)
    if not shape or not _bucketed(key, shape[0]):
        return jax.random.normal(key, shape, dtype)
    return prefix(jax.random.normal(key, (bucket(shape[0]), *shape[1:]), dtype), shape[0])
