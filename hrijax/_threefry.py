"""``jax.random``'s Threefry hash as one C call on CPUs (private).

Every program that draws random numbers holds JAX's ``threefry2x32`` primitive, the
hash under the default PRNG (keys, ``split``, ``fold_in``, ``uniform``, ``normal``).
On a CPU, JAX lowers it to a loop of its 20 rounds of 32-bit adds, rotations and
xors, which XLA compiles anew in every program and at every draw's shape (on this
project's 2-core CPU, under load, a program drawing ``uniform`` compiled in 1.20 s,
0.14 s with this lowering; ``normal`` 1.35 -> 0.36 s, ``split`` 0.62 -> 0.08 s).
:func:`install` lowers the primitive on CPUs to one XLA FFI call of
``hrijax_threefry2x32`` in ``hrijax/_native.c`` (the project's C library, built
with the DTW kernels) instead. The hash is integer arithmetic, so the bits are JAX's
own, and every draw is the same bit for bit (tested against JAX's lowering, in a
process with the C kernels off). Where the C kernels are off (``HRIJAX_NATIVE=0``),
not built or not found, and in programs lowered for ``jax.export`` (which run where
the kernel is unknown), JAX's own lowering runs. ``hrijax`` installs it on import.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.extend.random import threefry2x32_p
from jax.interpreters import mlir

from hrijax import _native

__all__ = ["install"]


def _jax_cpu_rule():
    """JAX's own CPU lowering of the hash (None where this JAX has it elsewhere)."""
    try:
        from jax._src.random import threefry2x32 as jax_threefry
    except ImportError:
        return None
    return getattr(jax_threefry, "_threefry2x32_cpu_lowering_rule", None)


def _hash_in_c(k1, k2, x1, x2):
    """The hash of the broadcast ``k1, k2, x1, x2`` (uint32) by the C kernel."""
    shape = jnp.broadcast_shapes(*(jnp.shape(a) for a in (k1, k2, x1, x2)))
    args = [jnp.broadcast_to(a, shape) for a in (k1, k2, x1, x2)]
    out = jax.ShapeDtypeStruct(shape, jnp.uint32)
    return jax.ffi.ffi_call(_native.THREEFRY_TARGET, (out, out))(*args)


_c_rule = mlir.lower_fun(_hash_in_c, multiple_results=True)


def _rule(jax_rule):
    def lower(ctx, *args):
        empty = any(0 in a.shape for a in ctx.avals_out)
        # jax.export's programs run where this process' FFI targets are unknown
        exporting = getattr(ctx.module_context.lowering_parameters, "for_export", True)
        if empty or exporting or not _native._registered():
            return jax_rule(ctx, *args)
        return _c_rule(ctx, *args)

    return lower


@functools.cache
def install() -> bool:
    """Lower ``threefry2x32`` to the C kernel on CPUs (decided per program when it is
    lowered: JAX's lowering where the kernel is unavailable); once a process. False
    where this JAX's own CPU lowering is not found (it is then left alone)."""
    jax_rule = _jax_cpu_rule()
    if jax_rule is None:
        return False
    mlir.register_lowering(threefry2x32_p, _rule(jax_rule), platform="cpu")
    return True
