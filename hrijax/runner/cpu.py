"""XLA's CPU backend settings that the reproduction and the benchmarks use.

XLA vectorizes CPU kernels for 256-bit registers by default, also on CPUs with
AVX-512. The DP loops of :mod:`hrijax.soft_dtw` are bound by the exponentials and
logarithms of each cell, which run on twice the lanes with 512-bit registers: on this
project's 2-core AVX-512 machine the soft-DTW forward of 20 pairs of 250 samples took
7.1 ms at 256 bits and 5.2 ms at 512 (value and gradient 12.1 -> 10.4 ms), and a
chapter 2 grid cell (4 methods, 80 problems) 5.5 -> 4.9 s, with bit-identical errors.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["has_avx512", "prefer_wide_vectors"]

_FLAG = "--xla_cpu_prefer_vector_width"


def has_avx512(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> bool:
    """Whether the CPU reports ``avx512f`` (False where ``cpuinfo`` cannot be read,
    e.g. on macOS or ARM)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return False
    return any(line.startswith("flags") and "avx512f" in line.split() for line in text.splitlines())


def prefer_wide_vectors(environ=None, cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> bool:
    """Ask XLA for 512-bit vectors on an AVX-512 CPU by adding
    ``--xla_cpu_prefer_vector_width=512`` to ``XLA_FLAGS``.

    Takes effect only if called before JAX starts its backends (its first
    computation or device query). A vector width already in ``XLA_FLAGS`` wins.
    ``environ``: the mapping to edit (default ``os.environ``). Returns whether the
    flag was added.
    """
    environ = os.environ if environ is None else environ
    flags = environ.get("XLA_FLAGS", "")
    if _FLAG in flags or not has_avx512(cpuinfo):
        return False
    environ["XLA_FLAGS"] = f"{flags} {_FLAG}=512".strip()
    return True
