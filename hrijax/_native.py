"""The project's C library (private): compiled on first use, called as XLA FFI targets.

``_native.c`` holds the kernels that run in C instead of their XLA loops when the
arrays are float32 on a CPU (the DTW kernels with 1-4 dimensions) and a C compiler
is found:

* :func:`~hrijax.soft_dtw._windowed.soft_dtw_to_data` (the soft-DTW barycenter's
  objective), as :func:`soft_dtw_values`: the same recursion (Cuturi & Blondel 2017,
  Alg. 1 and 2 with the stored softmin shares), costs, weights and band, swept by
  anti-diagonals in the same order, one pair at a time on each thread. XLA's loops take 8.1-9.3 ns a
  cell for a value and gradient on this project's 2-core Zen 2 CPU, the C 4.5-5.7
  (``benchmarks/bench_native.py``: 1.65-2.0x).
* :func:`~hrijax.soft_dtw._windowed.dtw_to_data` and ``dtw_paths_to_data`` (eq. 2.7),
  as :func:`dtw_values` and :func:`dtw_paths`: the min-plus recursion on the same sweep,
  each cell's cheapest predecessor kept (ties: the diagonal, up, left) and the path
  walked back in C.
* :func:`hrijax.series._pchip_column` (the PCHIP fill of the missing-data pipeline and
  of :func:`hrijax.series.pchip_fill`), as :func:`pchip_rows`: the same operations in
  the same order, bit for bit the XLA version (tested); one custom call where the XLA
  version's gathers compiled into dozens of kernels at every call site (the chapter 2
  grid's hard program 3.5-4.7 -> 1.2-1.6 s to compile).
* ``jax.random``'s Threefry-2x32 hash, ``hrijax_threefry2x32`` (:data:`THREEFRY_TARGET`):
  :mod:`hrijax._threefry` lowers JAX's ``threefry2x32`` primitive to it on CPUs,
  integer arithmetic, so every draw's bits are JAX's own (tested).

Values, gradients and paths agree with the XLA kernels to float rounding (the tests
state the tolerances). The data dimensions are unrolled at compile time for d = 1, 2
and 4; d = 3 is padded with a zero dimension and d > 4 runs on XLA.

How it is built: the system's C compiler (``$CC``, else ``cc`` or ``gcc``) at ``-O2
-ftree-vectorize -march=native`` (the soft-DTW half with ``-ffast-math``, the hard DTW
half without it, see ``_PART_FLAGS``) against the XLA FFI C header that jaxlib ships
(``jax.ffi.include_dir()``), linked without ``-ffast-math`` (its ``crtfastmath`` would
turn on flush-to-zero in the whole process), into a cache directory
(``$HRIJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/hrijax`` or ``~/.cache/hrijax``; a
temporary one when that is not writable) under a name keyed by the source, the
FFI header, the compiler's version and the CPU, so a binary is never run on a CPU it
was not built for. Its two halves (the soft-DTW, the hard DTW) compile in parallel,
about 3-5 s, once per machine (a lock file keeps two processes from building it at
once). Without a compiler, or when the
build fails (a warning says why), the XLA kernels run, with the same results to float
rounding. ``HRIJAX_NATIVE=0`` turns the C kernels off.

It is called with ``jax.ffi.ffi_call`` (no Python at run time; ``jax.pure_callback``
cost about 0.6-0.9 ms a call in conversions) with ``vmap_method="broadcast_all"``, so
a ``vmap`` of problems is one call over all of their pairs; inside ``shard_map`` each
device calls it on its share. The soft-DTW differentiates once (``jax.custom_vjp``):
the forward sweep keeps the gradient, the backward only scales it. The hard DTW's
derivatives come from the XLA loops (``jax.custom_jvp``).

A call's pairs are shared out over XLA's intra-op thread pool (the one XLA:CPU runs
its own compute on, one thread a core), both DTW kernels: the calling thread and the
pool's claim pairs one at a time, so every pair is computed as alone, the same bits
with any number of threads (tested); calls of fewer than 32768 cells run on the caller
alone. The soft-DTW barycenter of ``benchmarks/bench_dtw.py`` (20 series x 200 x 4, 30
L-BFGS iterations) on one device took 88-97 ms instead of 175-232 ms on this project's
2-core CPU, the chapter 2 grid (``missing_data`` alone) 104 s instead of 153 s.
``HRIJAX_NATIVE_THREADS=N`` caps the threads (read at every call; 1: the caller
alone).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings

try:
    import fcntl
except ImportError:  # not POSIX: builds are not serialized between processes
    fcntl = None
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["available", "dtw_paths", "dtw_values", "pchip_rows", "soft_dtw_values"]

SOURCE = Path(__file__).with_name("_native.c")
ENV_SWITCH = "HRIJAX_NATIVE"
METRICS = ("sqeuclidean", "euclidean")
# -O2 with the vectorizer compiled in about 2.5 s where -O3 took 3.5 (this project's
# 2-core CPU) and ran the kernels as fast. The soft-DTW half (HRIJAX_PART 1) with
# -ffast-math (vectorized expf/logf); the hard DTW half (2) without it: a correctly
# rounded sqrt, and FMA contraction in the order of XLA's (see sq_dist in the C), so its
# costs and argmins are the XLA loops' bit for bit
_FLAGS = (
    "-O2", "-ftree-vectorize", "-fvect-cost-model=dynamic", "-march=native", "-fPIC", "-pthread"
)  # fmt: skip
_PART_FLAGS = {
    1: ("-ffast-math",),
    2: ("-fno-math-errno", "-fno-trapping-math", "-ffp-contract=fast"),
}
# the data dimensions the C is compiled for (3 is padded to 4; more run on XLA)
MAX_DIMS = 4


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _cpu_signature() -> str:
    """What ``-march=native`` depends on: the machine and the CPU's model and flags."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    keep = ("model name", "flags", "Features", "CPU part", "cpu family", "model\t")
    first = {}
    for line in lines:
        key = line.split(":")[0]
        if line.startswith(keep) and key not in first:
            first[key] = line
    return "|".join([platform.machine(), platform.processor(), *sorted(first.values())])


def _cache_dir() -> Path | None:
    """Where the built library is kept; None where no home directory is known."""
    if os.environ.get("HRIJAX_CACHE_DIR"):
        return Path(os.environ["HRIJAX_CACHE_DIR"])
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "hrijax"
    try:
        return Path.home() / ".cache" / "hrijax"
    except RuntimeError:  # no HOME and no passwd entry
        return None


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def _header() -> Path:
    return Path(jax.ffi.include_dir()) / "xla" / "ffi" / "api" / "c_api.h"


def _build(cc: str, directory: Path) -> Path:
    """The shared library of ``_native.c`` in ``directory``, compiled there the first
    time (its name is keyed by what the binary depends on). Raises on a failed build."""
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    flags = " ".join([*_FLAGS, *(f for part in _PART_FLAGS.values() for f in part)])
    parts = [SOURCE.read_text(), _header().read_text(), version.stdout, flags]
    key = hashlib.sha256("\n".join([*parts, _cpu_signature()]).encode()).hexdigest()[:16]
    lib = directory / f"kernels_{key}.so"
    if lib.exists():
        return lib
    with open(directory / f"kernels_{key}.lock", "w") as lock:
        if fcntl is not None:
            fcntl.flock(lock, fcntl.LOCK_EX)  # one build at a time: the others wait for it
        if not lib.exists():
            _compile(cc, lib)
    return lib


def _compile(cc: str, lib: Path) -> None:
    """Compile ``_native.c``'s two halves (the soft-DTW and the hard DTW) in parallel
    and link them to ``lib``; raises ``RuntimeError`` on failure."""
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        objects = [Path(tmp) / f"part{k}.o" for k in (1, 2)]
        include = f"-I{jax.ffi.include_dir()}"
        compiles = [
            [cc, *_FLAGS, *_PART_FLAGS[k], f"-DHRIJAX_PART={k}", include, "-c", str(SOURCE)]
            + ["-o", str(obj)]
            for k, obj in zip((1, 2), objects, strict=True)
        ]
        runs = [
            subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for cmd in compiles
        ]
        for cmd, run in zip(compiles, runs, strict=True):
            _, err = run.communicate()
            if run.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed: {err.strip()[-500:]}")
        out = Path(tmp) / "kernels.so"
        # without -ffast-math: its crtfastmath would set flush-to-zero process-wide
        link = [cc, "-shared", "-pthread", *map(str, objects), "-o", str(out), "-lm"]
        run = subprocess.run(link, capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise RuntimeError(f"{' '.join(link)} failed: {run.stderr.strip()[-500:]}")
        os.replace(out, lib)  # atomic: never a half-written library under its name


def _target(metric: str, want_grad: bool) -> str:
    return f"hrijax_soft_dtw_{'grad' if want_grad else 'value'}_{metric}"


def _hard_target(metric: str, want_paths: bool) -> str:
    return f"hrijax_dtw_{'paths' if want_paths else 'value'}_{metric}"


PCHIP_TARGET = "hrijax_pchip_fill"
THREEFRY_TARGET = "hrijax_threefry2x32"
TARGETS = tuple(
    name(metric, flag) for name in (_target, _hard_target) for metric in METRICS for flag in (0, 1)
) + (PCHIP_TARGET, THREEFRY_TARGET)


_LOADED: list = []  # the library this process registered the targets from


def _register(path: Path) -> None:
    """Load the library and register its FFI targets, once a process: XLA refuses a
    second handler under a target's name."""
    if _LOADED:
        return
    lib = ctypes.CDLL(str(path))
    for name in TARGETS:
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(lib, name)), platform="cpu")
    _LOADED.append(lib)


@functools.cache
def _registered() -> bool:
    """Build the library and register its FFI targets; False where the C kernel is
    turned off, no compiler is found or the build fails (with a warning)."""
    if os.environ.get(ENV_SWITCH, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    cc = _compiler()
    if cc is None:
        return False
    directory = _cache_dir()
    if directory is None or not _writable(directory):
        directory = Path(tempfile.mkdtemp(prefix="hrijax-native-"))
    try:
        _register(_build(cc, directory))
    except (OSError, RuntimeError, AttributeError) as err:
        warnings.warn(
            f"hrijax: the C DTW kernels could not be built ({err}); using the XLA kernels",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    return True


def available(dtype=jnp.float32, dims: int = 1) -> bool:
    """Whether :func:`soft_dtw_values`, :func:`dtw_values` and :func:`dtw_paths` run
    the C kernels for arrays of ``dtype`` with ``dims`` data dimensions here: float32,
    at most :data:`MAX_DIMS` dimensions, JAX's default backend a CPU, and the kernels
    built (see the module)."""
    return (
        jnp.dtype(dtype) == jnp.float32
        and 1 <= dims <= MAX_DIMS
        and jax.default_backend() == "cpu"
        and _registered()
    )


def _padded(zs, ys):
    """d = 3 as 4 (the C is compiled for 1, 2 and 4): a zero dimension costs nothing."""
    if zs.shape[-1] != 3:
        return zs, ys
    return tuple(jnp.pad(a, ((0, 0), (0, 0), (0, 1))) for a in (zs, ys))


def _band32(band, n, m):
    return jnp.minimum(jnp.reshape(band, ()), n + m).astype(jnp.int32)


def _call(zs, ys, w, gamma, band, metric, want_grad):
    B, n, d = zs.shape
    zs, ys = _padded(zs, ys)
    value = jax.ShapeDtypeStruct((B,), jnp.float32)
    grad = jax.ShapeDtypeStruct(zs.shape, jnp.float32)
    shapes = (value, grad, value) if want_grad else value
    gamma = jnp.reshape(gamma, ()).astype(jnp.float32)
    call = jax.ffi.ffi_call(_target(metric, want_grad), shapes, vmap_method="broadcast_all")
    out = call(zs, ys, w, gamma, _band32(band, n, ys.shape[1]))
    if want_grad:
        values, dz, e_dot_d = out
        return values, dz[..., :d], e_dot_d
    return out


@partial(jax.custom_vjp, nondiff_argnums=(5,))
def soft_dtw_values(zs, ys, y_weight, gamma, band, metric):
    """Soft-DTW values ``(B,)`` from ``zs (B, n, d)`` to ``ys (B, m, d)`` (float32),
    the data samples weighted by ``y_weight (B, m)``; ``gamma`` > 0 and ``band`` (an
    int, ``n + m``: no band) scalars: :func:`~hrijax.soft_dtw._windowed.soft_dtw_to_data`'s
    values, in C. Differentiable once in ``zs`` and ``gamma`` (``ys``, ``y_weight``
    get zero cotangents). Unvalidated: check :func:`available` first."""
    return _call(zs, ys, y_weight, gamma, band, metric, want_grad=False)


def _values_fwd(zs, ys, y_weight, gamma, band, metric):
    values, dz, e_dot_d = _call(zs, ys, y_weight, gamma, band, metric, want_grad=True)
    return values, (values, dz, e_dot_d, ys, y_weight, gamma)


def _values_bwd(metric, res, g):
    values, dz, e_dot_d, ys, y_weight, gamma = res
    # d value / d gamma = (value - <E, D>) / gamma (see soft._gamma_gradient)
    dgamma = jnp.sum(g * (values - e_dot_d) / gamma)
    return (
        dz * g[:, None, None],
        jnp.zeros_like(ys),
        jnp.zeros_like(y_weight),
        jnp.reshape(dgamma, jnp.shape(gamma)).astype(gamma.dtype),
        None,
    )


soft_dtw_values.defvjp(_values_fwd, _values_bwd)


def _hard_call(zs, ys, band, metric, want_paths):
    B, n, _ = zs.shape
    m = ys.shape[1]
    zs, ys = _padded(zs, ys)
    value = jax.ShapeDtypeStruct((B,), jnp.float32)
    if want_paths:
        shapes = (
            value,
            jax.ShapeDtypeStruct((B, n + m - 1, 2), jnp.int32),
            jax.ShapeDtypeStruct((B,), jnp.int32),
        )
    else:
        shapes = value
    call = jax.ffi.ffi_call(_hard_target(metric, want_paths), shapes, vmap_method="broadcast_all")
    return call(zs, ys, _band32(band, n, m))


def dtw_values(zs, ys, band, metric, reference):
    """Hard DTW values ``(B,)`` of ``zs (B, n, d)``, ``ys (B, m, d)`` (float32), ``band``
    an int scalar (``n + m``: no band): :func:`~hrijax.soft_dtw._windowed.dtw_to_data`'s
    values, in C. Differentiable through ``reference(zs, ys, band)`` (the XLA kernel),
    which computes the derivatives (a C primal, XLA tangents)."""

    @jax.custom_jvp
    def values(z, y, b):
        return _hard_call(z, y, b, metric, want_paths=False)

    @values.defjvp
    def _(primals, tangents):
        z, y, b = primals
        tangent = jax.jvp(lambda z_, y_: reference(z_, y_, b), (z, y), tangents[:2])[1]
        return values(z, y, b), tangent

    return values(zs, ys, band)


def dtw_paths(zs, ys, band, metric):
    """:func:`~hrijax.soft_dtw._windowed.dtw_paths_to_data` in C: ``(values (B,), paths
    (B, K, 2), lengths (B,))``, the paths' ints of JAX's default int type. Not
    differentiable (the barycenter averaging and the warps use the paths)."""
    values, paths, lengths = _hard_call(
        lax.stop_gradient(zs), lax.stop_gradient(ys), band, metric, want_paths=True
    )
    int_ = jnp.asarray(0).dtype
    return values, paths.astype(int_), lengths.astype(int_)


def pchip_rows(x, reference):
    """:func:`hrijax.series._pchip_column` of every row of ``x (..., T)`` (float32,
    NaN = missing) in C, the same operations in the same order. Differentiable through
    ``reference`` (the XLA version of the same rows), which computes the derivatives.
    Unvalidated: check :func:`available` first."""

    @jax.custom_jvp
    def filled(rows):
        shape = jax.ShapeDtypeStruct(rows.shape, jnp.float32)
        return jax.ffi.ffi_call(PCHIP_TARGET, shape, vmap_method="broadcast_all")(rows)

    @filled.defjvp
    def _(primals, tangents):
        (rows,), (dot,) = primals, tangents
        return filled(rows), jax.jvp(reference, (rows,), (dot,))[1]

    return filled(x)
