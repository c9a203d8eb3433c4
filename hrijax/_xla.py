"""XLA compile options: 512-bit vectors for the DTW kernels on AVX-512 CPUs, and the
small-loop threshold ``hrijax reproduce`` sets for its processes.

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

__all__ = ["has_avx512", "set_small_loop_threshold", "wide_jit", "wide_vector_options"]

# XLA:CPU compiles a while loop whose body moves fewer bytes than this into one kernel
# (its SmallWhileLoopHoistingPass, the threshold an XLA backend option)
SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
SMALL_LOOP_BYTES = 1_000_000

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


def set_small_loop_threshold(nbytes: int = SMALL_LOOP_BYTES, environ=None) -> bool:
    """Add ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=nbytes``
    to ``XLA_FLAGS`` (in ``environ``, default ``os.environ``, so child processes get
    it too); returns whether it did. Only before JAX starts its backends (they read
    the flags once), and not where the user's ``XLA_FLAGS`` sets backend options.

    XLA:CPU emits a while loop whose body moves fewer bytes than the threshold as one
    kernel instead of one call per op. Its default also took whole ``lax.map`` loops
    over chapter 2 problems into one kernel when their data had one or two dimensions
    (LASA), and LLVM then compiled the missing-data soft barycenter program in 7.7-9.4 s
    instead of 3.8 s; at 1 MB the DP loops inside stay single kernels (the program
    ran 4.7-5.0 s a grid cell, 4.8-6.3 s by default; the same errors, bitwise)."""
    if not isinstance(nbytes, int) or nbytes < 0:
        raise ValueError(f"nbytes must be an int >= 0, got {nbytes!r}")
    environ = os.environ if environ is None else environ
    flags = environ.get("XLA_FLAGS", "")
    if "xla_backend_extra_options" in flags:
        return False
    option = f"--xla_backend_extra_options={SMALL_LOOP_OPTION}={nbytes}"
    environ["XLA_FLAGS"] = f"{flags} {option}".strip()
    return True
