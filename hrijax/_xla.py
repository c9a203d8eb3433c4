"""XLA compile options for the DTW kernels: 512-bit vectors on AVX-512 CPUs.

XLA vectorizes CPU kernels for 256-bit registers by default, also on CPUs with
AVX-512. The DP loops of :mod:`hrijax.soft_dtw` are bound by the exponentials and
logarithms of each cell, which run on twice the lanes with 512-bit registers: on this
project's 2-core AVX-512 machine the soft-DTW forward of 20 pairs of 250 samples took
6.0 ms at 256 bits and 4.6 ms at 512, and a chapter 2 grid cell (4 methods, 80
problems) 5.5 -> 4.9 s, with bit-identical errors. Other programs gain nothing and
compile about 10 % slower (the cooking experiment: 18.6 -> 20.5 s of compiling), so
the option is set per program (:func:`wide_jit`, or ``compiler_options=`` with
:func:`wide_vector_options`), not for the whole process.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

__all__ = ["has_avx512", "wide_jit", "wide_vector_options"]

_OPTION = "xla_cpu_prefer_vector_width"


def has_avx512(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> bool:
    """Whether the CPU reports ``avx512f`` (False where ``cpuinfo`` cannot be read,
    e.g. on macOS or ARM)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return False
    return any(line.startswith("flags") and "avx512f" in line.split() for line in text.splitlines())


def wide_vector_options(
    backend: str | None = None, environ=None, cpuinfo: str | os.PathLike = "/proc/cpuinfo"
) -> dict:
    """``compiler_options`` for ``jax.jit``: ``{"xla_cpu_prefer_vector_width": 512}``
    on an AVX-512 CPU backend, else ``{}``. A width the user put in ``XLA_FLAGS``
    wins (then ``{}``). ``backend``: default ``jax.default_backend()`` (starts JAX's
    backends: call it when the program is built, not at import)."""
    environ = os.environ if environ is None else environ
    if _OPTION in environ.get("XLA_FLAGS", "") or not has_avx512(cpuinfo):
        return {}
    if backend is None:
        import jax

        backend = jax.default_backend()
    return {_OPTION: 512} if backend == "cpu" else {}


def wide_jit(fun=None, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` with :func:`wide_vector_options` where it is
    called at the top level. JAX takes ``compiler_options`` only there: called
    under another transformation (a tracer among the arguments) it is a plain
    ``jax.jit`` and the outer program's options apply. The options are decided at the
    first call (importing a module that uses it does not start JAX). Usable as
    ``@wide_jit`` or ``@wide_jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(wide_jit, **jit_kwargs)
    import jax

    plain = jax.jit(fun, **jit_kwargs)
    wide = []

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs))):
            return plain(*args, **kwargs)
        if not wide:
            options = wide_vector_options()
            wide.append(jax.jit(fun, compiler_options=options, **jit_kwargs) if options else plain)
        return wide[0](*args, **kwargs)

    def cache_size():  # compiles so far, both programs
        extra = wide[0]._cache_size() if wide and wide[0] is not plain else 0
        return plain._cache_size() + extra

    call._cache_size = cache_size
    return call
