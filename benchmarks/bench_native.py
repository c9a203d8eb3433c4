"""The barycenter's soft-DTW kernel three ways: hrijax's XLA loops, hrijax's C kernel
(``hrijax._native``, the default on CPUs where it is built) and a plain C
reference swept another way.

Not a peer library: ``benchmarks/native/soft_dtw_ref.c`` holds Alg. 1 and 2 of Cuturi &
Blondel (2017) with the stored softmin shares, swept row by row with the pairs in the
vector lanes (hrijax's C and XLA kernels sweep anti-diagonals, the rows in the lanes).
It is compiled here with the system's C compiler (``cc``, or ``$CC``) at ``-O3
-march=native -ffast-math`` and linked without ``-ffast-math`` (so that loading it
leaves flush-to-zero off); without a compiler the benchmark says so and exits.

Workloads: the objective of ``bench_dtw``'s barycenter (20 pairs of 200 x 4, the
value and the gradient in the moving series) and the chapter 2 grid's
one-dimensional soft barycenters (pairs of 250 x 1: 5 per gesture problem, 7 per
LASA problem; the row sweep runs pairs beyond a multiple of 8 without vector
instructions, hence 8 and 16 too). Run: ``python -m benchmarks.bench_native``. Each
C kernel is checked to agree with the XLA one before it is timed."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import time_call
from hrijax import _native
from hrijax._xla import set_small_loop_threshold
from hrijax.soft_dtw._windowed import soft_dtw_to_data

REFERENCE = Path(__file__).with_name("native") / "soft_dtw_ref.c"


def _compile_reference(workdir: Path):
    """The row sweep's ctypes function, or None without a C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    obj, lib = workdir / "ref.o", workdir / "ref.so"
    flags = ["-O3", "-march=native", "-ffast-math", "-fPIC"]
    subprocess.run([cc, *flags, "-c", str(REFERENCE), "-o", str(obj)], check=True)
    # linked without -ffast-math: with it the driver adds crtfastmath, whose loading
    # turns on flush-to-zero for the whole process (JAX's kernels included)
    subprocess.run([cc, "-shared", str(obj), "-o", str(lib), "-lm"], check=True)
    fn = ctypes.CDLL(str(lib)).soft_dtw_value_grad
    f32 = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
    i = ctypes.c_int
    fn.argtypes = [i, i, i, i, f32, f32, f32, ctypes.c_float, f32, f32, f32]
    fn.restype = None
    return fn


class _RowSweep:
    """The reference on ``zs (B, n, d)``, ``ys (B, m, d)``: ``(values (B,), d/dz (B, n,
    d))``, its pair-last arrays laid out (and its work buffer allocated) once."""

    def __init__(self, fn, zs, ys, gamma):
        (B, n, d), m = zs.shape, ys.shape[1]
        self.fn, self.shape, self.gamma = fn, (n, m, d, B), float(gamma)
        self.z, self.y = (
            np.ascontiguousarray(np.transpose(a, (1, 2, 0)), np.float32) for a in (zs, ys)
        )
        self.w = np.ones((m, B), np.float32)
        self.gz = np.empty((n, d, B), np.float32)
        self.val = np.empty(B, np.float32)
        self.work = np.zeros(2 * n * m * B + 5 * (m + 1) * B, np.float32)

    def __call__(self):
        n, m, d, B = self.shape
        self.fn(n, m, d, B, self.z, self.y, self.w, self.gamma, self.val, self.gz, self.work)
        return self.val, np.transpose(self.gz, (2, 0, 1))


def _kernel(ys, gamma, band, native):
    def objective(z):
        return soft_dtw_to_data(z, ys, gamma, band, native=native).sum()

    values = jax.jit(lambda z: soft_dtw_to_data(z, ys, gamma, band, native=native))
    return jax.jit(jax.grad(objective)), values  # the gradient runs the value's sweep too


def _agreement(name, label, values, grads, ref_values, ref_grads):
    dv = float(np.max(np.abs(values - ref_values) / np.abs(ref_values)))
    dg = float(np.max(np.abs(grads - ref_grads)) / np.max(np.abs(ref_grads)))
    if not (dv < 1e-5 and dg < 1e-4):
        raise AssertionError(
            f"{name}, {label}: disagrees with XLA (values {dv:.1e}, grads {dg:.1e})"
        )
    return f"[agree: values {dv:.0e}, grads {dg:.0e}]"


def _case(reference, name, zs, ys, gamma, repeats):
    """The XLA kernel, hrijax's C kernel and the row sweep on one workload: a line each;
    returns ``{kernel: the XLA kernel's time / the kernel's}``."""
    B, n, d = zs.shape
    band, g = jnp.asarray(n + ys.shape[1]), jnp.float32(gamma)
    z, y = jnp.asarray(zs), jnp.asarray(ys)
    cells = B * n * ys.shape[1]
    xla_grad, xla_values = _kernel(y, g, band, native=False)
    compile_s, t_xla = time_call(xla_grad, z, repeats=repeats)
    ref_values, ref_grads = np.asarray(xla_values(z)), np.asarray(xla_grad(z))
    print(
        f"{name:<24} XLA      {t_xla * 1e3:7.2f} ms ({t_xla / cells * 1e9:5.2f} ns a cell)"
        f"   [compile {compile_s:.1f} s]"
    )
    ratios = {}
    timed = {"row sweep C": _RowSweep(reference, zs, ys, gamma)}
    if _native.available(jnp.float32, d):
        c_grad, c_values = _kernel(y, g, band, native=True)
        timed = {"hrijax's C": (c_grad, c_values), **timed}
    for label, kernel in timed.items():
        if isinstance(kernel, tuple):
            _, t = time_call(kernel[0], z, repeats=repeats)
            values, grads = np.asarray(kernel[1](z)), np.asarray(kernel[0](z))
        else:
            _, t = time_call(kernel, repeats=repeats)
            values, grads = kernel()
        ratios[label] = t_xla / t
        check = _agreement(name, label, values, grads, ref_values, ref_grads)
        print(
            f"{'':<24} {label:<12} {t * 1e3:7.2f} ms ({t / cells * 1e9:5.2f} ns)   "
            f"XLA / it {ratios[label]:4.2f}   {check}"
        )
    return ratios


def _flushes_subnormals() -> bool:
    tiny = np.array([1e-39], np.float32)
    return bool((tiny * np.float32(1.0))[0] == 0.0)


def main(repeats: int = 15):
    set_small_loop_threshold()  # as `hrijax reproduce` runs it (before JAX's backends start)
    with tempfile.TemporaryDirectory() as tmp:
        reference = _compile_reference(Path(tmp))
        if reference is None:
            print("no C compiler (cc, gcc or $CC): nothing to compare")
            return {}
        if not _native.available():
            print("hrijax's C kernel is not built here (HRIJAX_NATIVE=0?): XLA and the row sweep")
        if _flushes_subnormals():
            raise RuntimeError("loading the C kernels turned on flush-to-zero in this process")
        rng = np.random.default_rng(0)
        out = {}
        for name, (B, T, d, gamma) in {
            "value+grad 20 x 200 x 4": (20, 200, 4, 0.1),
            "value+grad 7 x 250 x 1": (7, 250, 1, 0.01),
            "value+grad 5 x 250 x 1": (5, 250, 1, 0.01),
            "value+grad 8 x 250 x 1": (8, 250, 1, 0.01),
            "value+grad 16 x 250 x 1": (16, 250, 1, 0.01),
        }.items():
            ys = np.cumsum(rng.normal(scale=0.1, size=(B, T, d)), 1).astype(np.float32)
            zs = (ys.mean(0)[None] + rng.normal(scale=0.05, size=(B, T, d))).astype(np.float32)
            out[name] = _case(reference, name, zs, ys, gamma, repeats)
    return out


if __name__ == "__main__":
    main()
