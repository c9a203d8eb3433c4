"""hrijax's soft-DTW kernel against a plain C reference of the same algorithm.

Not a peer library: ``benchmarks/native/soft_dtw_ref.c`` is Alg. 1 and 2 of Cuturi &
Blondel (2017) with the stored softmin shares, as ``hrijax.soft_dtw._windowed`` runs
them, written with the pairs in the vector lanes and the matrix swept row by row. It
measures how far the XLA-generated kernel is from native code on this CPU. The C is
compiled here with the system's C compiler (``cc``, or ``$CC``) at ``-O3
-march=native -ffast-math``; without one the benchmark says so and exits.

Workloads: the objective of ``bench_dtw``'s barycenter (20 pairs of 200 x 4, the
value and the gradient in the moving series) and the chapter 2 grid's
one-dimensional soft barycenters (pairs of 250 x 1, 7 per LASA problem; the C runs
pairs beyond a multiple of 8 without vector instructions, hence 8 and 16 too).
Run: ``python -m benchmarks.bench_native``. Both sides are checked to agree first.
"""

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
from hrijax._xla import set_small_loop_threshold
from hrijax.soft_dtw._windowed import soft_dtw_to_data

SOURCE = Path(__file__).with_name("native") / "soft_dtw_ref.c"


def _compile(workdir: Path):
    """The C reference as a ``ctypes`` function, or None without a C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    lib = workdir / "soft_dtw_ref.so"
    flags = ["-O3", "-march=native", "-ffast-math", "-shared", "-fPIC"]
    subprocess.run([cc, *flags, str(SOURCE), "-o", str(lib), "-lm"], check=True)
    fn = ctypes.CDLL(str(lib)).soft_dtw_value_grad
    f32 = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
    i = ctypes.c_int
    fn.argtypes = [i, i, i, i, f32, f32, f32, ctypes.c_float, f32, f32, f32]
    fn.restype = None
    return fn


class _Native:
    """The C kernel on ``zs (B, n, d)``, ``ys (B, m, d)``: ``(values (B,), d/dz (B, n,
    d))``, its arrays laid out (and its work buffer allocated) once."""

    def __init__(self, fn, zs, ys, gamma):
        (B, n, d), m = zs.shape, ys.shape[1]
        self.fn, self.shape, self.gamma = fn, (n, m, d, B), float(gamma)
        self.z = np.ascontiguousarray(np.transpose(zs, (1, 2, 0)), np.float32)
        self.y = np.ascontiguousarray(np.transpose(ys, (1, 2, 0)), np.float32)
        self.w = np.ones((m, B), np.float32)
        self.val = np.empty(B, np.float32)
        self.gz = np.empty((n, d, B), np.float32)
        self.work = np.empty(2 * n * m * B + 5 * (m + 1) * B, np.float32)

    def __call__(self):
        n, m, d, B = self.shape
        self.fn(n, m, d, B, self.z, self.y, self.w, self.gamma, self.val, self.gz, self.work)
        return self.val, np.transpose(self.gz, (2, 0, 1))


def _case(fn, name, zs, ys, gamma, repeats):
    B, n, d = zs.shape
    band = jnp.asarray(n + ys.shape[1])
    g = jnp.float32(gamma)

    def objective(z):
        return soft_dtw_to_data(z, jnp.asarray(ys), g, band).sum()

    ours = jax.jit(jax.value_and_grad(objective))
    values = jax.jit(lambda z: soft_dtw_to_data(z, jnp.asarray(ys), g, band))
    native = _Native(fn, zs, ys, gamma)
    z = jnp.asarray(zs)
    compile_s, t_ours = time_call(ours, z, repeats=repeats)
    _, t_c = time_call(native, repeats=repeats)
    cv, cg = native()
    jv, (_, jg) = np.asarray(values(z)), ours(z)
    dv = float(np.max(np.abs(cv - jv) / np.abs(jv)))
    dg = float(np.max(np.abs(cg - np.asarray(jg))) / np.max(np.abs(np.asarray(jg))))
    if not (dv < 1e-5 and dg < 1e-4):
        raise AssertionError(f"{name}: the C reference disagrees (values {dv:.1e}, grads {dg:.1e})")
    cells = B * n * ys.shape[1]
    print(
        f"{name:<28} hrijax {t_ours * 1e3:8.2f} ms ({t_ours / cells * 1e9:5.2f} ns a cell)   "
        f"C {t_c * 1e3:8.2f} ms ({t_c / cells * 1e9:5.2f} ns)   hrijax / C {t_ours / t_c:4.2f}"
        f"   [agree: values {dv:.0e}, grads {dg:.0e}; compile {compile_s:.1f} s]"
    )
    return t_ours / t_c


def main(repeats: int = 15):
    set_small_loop_threshold()  # as `hrijax reproduce` runs it (before JAX's backends start)
    with tempfile.TemporaryDirectory() as tmp:
        fn = _compile(Path(tmp))
        if fn is None:
            print("no C compiler (cc, gcc or $CC): nothing to compare")
            return {}
        rng = np.random.default_rng(0)
        out = {}
        for name, (B, T, d, gamma) in {
            "value+grad 20 x 200 x 4": (20, 200, 4, 0.1),
            "value+grad 7 x 250 x 1": (7, 250, 1, 0.01),
            "value+grad 8 x 250 x 1": (8, 250, 1, 0.01),
            "value+grad 16 x 250 x 1": (16, 250, 1, 0.01),
        }.items():
            ys = np.cumsum(rng.normal(scale=0.1, size=(B, T, d)), 1).astype(np.float32)
            zs = (ys.mean(0)[None] + rng.normal(scale=0.05, size=(B, T, d))).astype(np.float32)
            out[name] = _case(fn, name, zs, ys, gamma, repeats)
    return out


if __name__ == "__main__":
    main()
