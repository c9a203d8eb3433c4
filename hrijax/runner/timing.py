"""Compile time, measured from JAX's own monitoring events.

JAX reports the duration of every trace, lowering and backend compile
(``/jax/core/compile/*``); :func:`compile_seconds` is their running sum in this
process, so the compile share of any stretch of work is a difference of two reads.
A compile served from the persistent cache reports no backend compile.
"""

from __future__ import annotations

import threading

__all__ = [
    "compile_profile",
    "compile_seconds",
    "cpu_seconds",
    "enable_compilation_cache",
    "top_compiles",
]

_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_total = [0.0]
_per_function: dict[str, list] = {}  # name -> [seconds, backend compiles]
_lock = threading.Lock()
_registered = [False]


def _listener(event: str, duration: float, fun_name: str | None = None, **_) -> None:
    if event in _EVENTS:
        with _lock:
            _total[0] += duration
            entry = _per_function.setdefault(fun_name or "?", [0.0, 0])
            entry[0] += duration
            entry[1] += event == _EVENTS[-1]


def compile_seconds() -> float:
    """Seconds this process has spent tracing, lowering and compiling so far (counted
    from the first call of this function)."""
    if not _registered[0]:
        import jax

        jax.monitoring.register_event_duration_secs_listener(_listener)
        _registered[0] = True
    return _total[0]


def cpu_seconds() -> float:
    """CPU seconds (user + system, every thread) this process and its finished child
    processes have used so far; subtract two reads for a stretch of work. Beside the
    wall time it shows how much of a stretch was work: an experiment in the background
    of ``hrijax reproduce`` (nice 19) waits for the cycles the others leave, and its
    compiles' wall seconds count the waiting too. Where the ``resource`` module is
    missing (Windows), this process's own CPU time only."""
    try:
        import resource
    except ImportError:
        import time

        return time.process_time()

    own, children = (
        resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def compile_profile() -> dict[str, tuple[float, int]]:
    """``{function name: (seconds tracing + lowering + compiling, backend compiles)}``
    so far (counted from the first :func:`compile_seconds` call); subtract two reads
    for a stretch of work. A name compiled many times is usually one recompiled per
    shape or per static argument."""
    compile_seconds()
    with _lock:
        return {k: (v[0], v[1]) for k, v in _per_function.items()}


def top_compiles(before: dict, after: dict, n: int = 5) -> list[tuple[str, float, int]]:
    """The ``n`` functions with the most compile time between two
    :func:`compile_profile` reads: ``[(name, seconds, compiles)]``."""
    diff = []
    for name, (sec, cnt) in after.items():
        s0, c0 = before.get(name, (0.0, 0))
        if sec - s0 > 0:
            diff.append((name, sec - s0, cnt - c0))
    return sorted(diff, key=lambda r: -r[1])[:n]


def enable_compilation_cache(path) -> None:
    """Use JAX's persistent compilation cache in ``path`` (created if missing): a rerun
    loads every executable compiled before instead of compiling it again."""
    from pathlib import Path

    import jax

    Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
