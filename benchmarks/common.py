"""Timing helpers shared by the benchmarks: compile time apart, median of repeats."""

from __future__ import annotations

import contextlib
import os
import time

import jax
import numpy as np


def time_call(fn, *args, repeats: int = 7):
    """``(first_call_s, median_s)`` of ``fn(*args)``, blocking on JAX results."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def report(name: str, ours: float, peer: float, peer_name: str, compile_s: float, target=None):
    ratio = peer / ours
    verdict = "met" if target is not None and ratio >= target else "SHORT"
    tgt = "" if target is None else f"  (target {target:g}x: {verdict})"
    print(
        f"{name:<36} hrijax {ours * 1e3:9.2f} ms   {peer_name} {peer * 1e3:9.2f} ms   "
        f"speed-up {ratio:6.2f}x{tgt}   [compile {compile_s:.1f} s]"
    )
    return ratio


@contextlib.contextmanager
def native_threads(n: int):
    """Cap the C kernels' threads at ``n`` inside the block (``HRIJAX_NATIVE_THREADS``,
    read at every call; 1: the calling thread alone, as one core)."""
    old = os.environ.get("HRIJAX_NATIVE_THREADS")
    os.environ["HRIJAX_NATIVE_THREADS"] = str(n)
    try:
        yield
    finally:
        if old is None:
            del os.environ["HRIJAX_NATIVE_THREADS"]
        else:
            os.environ["HRIJAX_NATIVE_THREADS"] = old
