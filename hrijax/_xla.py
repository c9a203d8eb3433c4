"""XLA compile options: 512-bit vectors for the DTW kernels on AVX-512 CPUs, XLA:CPU's
fast-compile preset for the MJX programs, LLVM's lowest optimization level for the
programs that run once, and the small-loop threshold ``hrijax reproduce`` sets for its
processes.

XLA vectorizes CPU kernels for 256-bit registers by default, also on CPUs with
AVX-512. The DP loops of :mod:`hrijax.soft_dtw` are bound by the exponentials and
logarithms of each cell, which run on twice the lanes with 512-bit registers: on this
project's 2-core AVX-512 machine the soft-DTW forward of 20 pairs of 250 samples took
6.0 ms at 256 bits and 4.6 ms at 512, and a chapter 2 grid cell (4 methods, 80
problems) 5.5 -> 4.9 s, with bit-identical errors. Other programs gain nothing and
compile about 10 % slower (the cooking experiment: 18.6 -> 20.5 s of compiling), so
the option is set per program (:func:`wide_jit`, or ``compiler_options=`` with
:func:`wide_vector_options`), not for the whole process.

MJX's step is hundreds of small ops on arrays of a few elements per world. XLA:CPU's
default pipeline runs its algebraic simplifier on them, and the fusions that follow
recompute shared subexpressions in every consumer (the Nao arm's step: 2236
multiplies in its fusions against 955 with the ``CPU_OPT_PRESET_FAST_COMPILE``
preset, which skips that pipeline). With the preset the arm's step ran 2.8x faster
(batch 50: 800 -> 295 us a step, this project's 2-core Zen 2 CPU) and the table
lift's closed loop (50 trials x 120 periods x 20 physics steps) 816 -> 618 ms, its
compile 10 % shorter; the numbers move by float rounding (1.5e-8 rad in the arm's
joints after 100 steps, 2e-8 of the table lift's RMSEs). It is no rule for MJX
programs: the reaching task's (inverse kinematics, then a rollout) compiled and ran
slower with it (``task_gmr`` alone 56.2 -> 71.0 s), the DTW kernels ran the same and
the whole reproduction under it took as long, so it is set per program
(:func:`fast_compile_jit`, as ``hrijax.sim.mjx_jit``) where it was measured to pay.

A sampler is compiled for every new shape and then called once: its run is
milliseconds, its compile seconds, most of them in LLVM's optimization passes. With
``xla_backend_optimization_level=0`` (:func:`single_run_jit`) the chapter 2 gesture
sampler compiled in 2.1 instead of 4.4 s (250 and 500 samples, 7 demos; this
project's 2-core Zen 2 CPU) and ran in 20-34 instead of 6-8 ms; the angles moved by
float rounding (up to 8e-6 rad: no FMA contraction). Larger batches run longer at level
0 but still gain: 20 subjects x 50 demos of 250 samples compiled in 1.6 instead of 5.5
s and ran in 0.72 instead of 0.19 s (so from about 6000 demos of that length in one
call the default is faster: for sweeps of that size put
``--xla_backend_optimization_level=2`` in ``XLA_FLAGS``, which wins).
Programs that are called many times or run long stay at the default: the reaching
task's executor (inverse kinematics at every step, then MJX) compiled in half the time
at level 0 but ran 45 s longer; level 1 compiled only 20 % faster. The reaching task's
other programs run once (the calibration, the bias grasps, the learning, the start
plans, the sampler): at level 0 they compiled in 4.1 instead of 7.0 s (round 29, each
experiment alone) and ran no longer; their numbers move by float rounding, which EM
and the inverse kinematics amplify (the TP-GMM's spread of the reach error 0.173 ->
0.166 mm, the calibration's residual 1.44849 -> 1.44845 mm; ``docs/speed.md``).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

__all__ = [
    "fast_compile_jit",
    "fast_compile_options",
    "has_avx512",
    "set_small_loop_threshold",
    "single_run_jit",
    "single_run_options",
    "wide_jit",
    "wide_vector_options",
]

# XLA:CPU compiles a while loop whose body moves fewer bytes than this into one kernel
# (its SmallWhileLoopHoistingPass, the threshold an XLA backend option)
SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
SMALL_LOOP_BYTES = 1_000_000

_OPTION = "xla_cpu_prefer_vector_width"
PRESET_OPTION = "xla_cpu_opt_preset"
FAST_COMPILE = "CPU_OPT_PRESET_FAST_COMPILE"
OPT_LEVEL_OPTION = "xla_backend_optimization_level"


def has_avx512(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> bool:
    """Whether the CPU reports ``avx512f`` (False where ``cpuinfo`` cannot be read,
    e.g. on macOS or ARM)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return False
    return any(line.startswith("flags") and "avx512f" in line.split() for line in text.splitlines())


def _cpu_option(option: str, value, backend, environ) -> dict:
    """``{option: value}`` on a CPU backend unless the user's ``XLA_FLAGS`` sets
    ``option`` (theirs wins), else ``{}``. ``backend``: default
    ``jax.default_backend()`` (starts JAX's backends: call it when the program is
    built, not at import)."""
    environ = os.environ if environ is None else environ
    if option in environ.get("XLA_FLAGS", ""):
        return {}
    if backend is None:
        import jax

        backend = jax.default_backend()
    return {option: value} if backend == "cpu" else {}


def wide_vector_options(
    backend: str | None = None, environ=None, cpuinfo: str | os.PathLike = "/proc/cpuinfo"
) -> dict:
    """``compiler_options`` for ``jax.jit``: ``{"xla_cpu_prefer_vector_width": 512}``
    on an AVX-512 CPU backend, else ``{}``. A width the user put in ``XLA_FLAGS``
    wins (then ``{}``). ``backend`` as :func:`_cpu_option`."""
    if not has_avx512(cpuinfo):
        return {}
    return _cpu_option(_OPTION, 512, backend, environ)


def fast_compile_options(backend: str | None = None, environ=None) -> dict:
    """``compiler_options`` for ``jax.jit``: ``{"xla_cpu_opt_preset":
    "CPU_OPT_PRESET_FAST_COMPILE"}`` on a CPU backend, else ``{}`` (also where the
    user's ``XLA_FLAGS`` sets a preset: theirs wins). ``backend`` as
    :func:`_cpu_option`."""
    return _cpu_option(PRESET_OPTION, FAST_COMPILE, backend, environ)


def single_run_options(backend: str | None = None, environ=None) -> dict:
    """``compiler_options`` for ``jax.jit``: ``{"xla_backend_optimization_level": 0}``
    on a CPU backend, else ``{}`` (also where the user's ``XLA_FLAGS`` sets the level:
    theirs wins). ``backend`` as :func:`_cpu_option`."""
    return _cpu_option(OPT_LEVEL_OPTION, 0, backend, environ)


def _jit_with(options_fn, fun, jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` with ``compiler_options=options_fn()`` where it is
    called at the top level (JAX takes them only there: under another transformation,
    a tracer among the arguments, it is a plain ``jax.jit`` and the outer program's
    options apply). The options are decided at the first call, so importing a module
    that uses it does not start JAX. ``.lower(*args, **kwargs)`` lowers the program a
    top-level call runs, with its options (``.lower(...).compile().as_text()`` shows
    what XLA made of it)."""
    import jax

    from hrijax._checks import is_concrete_tree

    plain = jax.jit(fun, **jit_kwargs)
    chosen = []

    def own():
        if not chosen:
            options = options_fn()
            chosen.append(
                jax.jit(fun, compiler_options=options, **jit_kwargs) if options else plain
            )
        return chosen[0]

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if not is_concrete_tree((args, kwargs)):
            return plain(*args, **kwargs)
        return own()(*args, **kwargs)

    def cache_size():  # compiles so far, both programs
        extra = chosen[0]._cache_size() if chosen and chosen[0] is not plain else 0
        return plain._cache_size() + extra

    call._cache_size = cache_size
    call.lower = lambda *args, **kwargs: own().lower(*args, **kwargs)
    return call


def wide_jit(fun=None, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` with :func:`wide_vector_options` where it is
    called at the top level (see :func:`_jit_with`). Usable as ``@wide_jit`` or
    ``@wide_jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(wide_jit, **jit_kwargs)
    return _jit_with(wide_vector_options, fun, jit_kwargs)


def fast_compile_jit(fun=None, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` with :func:`fast_compile_options` where it is
    called at the top level (see :func:`_jit_with`; nested in another ``jit`` it is a
    plain ``jax.jit``), for programs that step MJX in long closed loops: the table
    lift's loop (50 trials x 120 periods x 20 physics steps of the Nao arm) ran 816 ->
    618 ms with it, the numbers the same up to float rounding. Measure yours both
    ways: the reaching task's programs (inverse kinematics, then a rollout) ran slower
    with it (this module's docstring). Public as ``hrijax.sim.mjx_jit``. Usable as
    ``@fast_compile_jit`` or ``@fast_compile_jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(fast_compile_jit, **jit_kwargs)
    return _jit_with(fast_compile_options, fun, jit_kwargs)


def single_run_jit(fun=None, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` with :func:`single_run_options` where it is called
    at the top level (see :func:`_jit_with`; nested in another ``jit`` it is a plain
    ``jax.jit``), for programs compiled for a shape and then called once or a few
    times, whose run is short against their compile (the samplers; this module's
    docstring): the numbers are the default program's up to float rounding. Usable as
    ``@single_run_jit`` or ``@single_run_jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(single_run_jit, **jit_kwargs)
    return _jit_with(single_run_options, fun, jit_kwargs)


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
