"""hrijax's soft-DTW kernel against plain C versions of the same algorithm.

Not a peer library: ``benchmarks/native/`` holds Alg. 1 and 2 of Cuturi & Blondel
(2017) with the stored softmin shares, as ``hrijax.soft_dtw._windowed`` runs them, in
two sweeps: ``soft_dtw_ref.c`` row by row with the pairs in the vector lanes, and
``soft_dtw_diagonals.c`` by anti-diagonals with the rows in the lanes (hrijax's
order). They measure how far the XLA-generated kernel is from native code on this
CPU. The C is compiled here with the system's C compiler (``cc``, or ``$CC``) at
``-O3 -march=native -ffast-math`` and linked without ``-ffast-math`` (so that loading
it leaves flush-to-zero off); without a compiler the benchmark says so and exits.

Workloads: the objective of ``bench_dtw``'s barycenter (20 pairs of 200 x 4, the
value and the gradient in the moving series) and the chapter 2 grid's
one-dimensional soft barycenters (pairs of 250 x 1: 5 per gesture problem, 7 per
LASA problem; the row sweep runs pairs beyond a multiple of 8 without vector
instructions, hence 8 and 16 too). Run: ``python -m benchmarks.bench_native``. Each C
sweep is checked to agree with hrijax before it is timed."""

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

NATIVE = Path(__file__).with_name("native")
# the two sweeps: the C function, its source, and whether its arrays are JAX's (B, n, d)
# or pair-last (n, d, B)
SWEEPS = {
    "rows": ("soft_dtw_value_grad", "soft_dtw_ref.c", False),
    "anti-diagonals": ("soft_dtw_value_grad_diagonals", "soft_dtw_diagonals.c", True),
}


def _compile(workdir: Path):
    """``{sweep: ctypes function}`` of the C references, or None without a C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    f32 = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
    i = ctypes.c_int
    out = {}
    for sweep, (symbol, source, _) in SWEEPS.items():
        obj, lib = workdir / f"{symbol}.o", workdir / f"{symbol}.so"
        flags = ["-O3", "-march=native", "-ffast-math", "-fPIC"]
        subprocess.run([cc, *flags, "-c", str(NATIVE / source), "-o", str(obj)], check=True)
        # linked without -ffast-math: with it the driver adds crtfastmath, whose loading
        # turns on flush-to-zero for the whole process (JAX's kernels included)
        subprocess.run([cc, "-shared", str(obj), "-o", str(lib), "-lm"], check=True)
        fn = getattr(ctypes.CDLL(str(lib)), symbol)
        fn.argtypes = [i, i, i, i, f32, f32, f32, ctypes.c_float, f32, f32, f32]
        fn.restype = None
        out[sweep] = fn
    return out


class _Native:
    """A C sweep on ``zs (B, n, d)``, ``ys (B, m, d)``: ``(values (B,), d/dz (B, n, d))``,
    its arrays laid out (and its zero-filled work buffer allocated) once."""

    def __init__(self, fn, jax_layout, zs, ys, gamma):
        (B, n, d), m = zs.shape, ys.shape[1]
        self.fn, self.shape, self.gamma, self.jax_layout = (
            fn,
            (n, m, d, B),
            float(gamma),
            jax_layout,
        )
        if jax_layout:
            self.z, self.y = (np.ascontiguousarray(a, np.float32) for a in (zs, ys))
            self.w = np.ones((B, m), np.float32)
            self.gz = np.empty((B, n, d), np.float32)
            K = n + m - 1
            size = 2 * (K + 2) * B * n + B * m * d + B * m + 3 * B * (n + 1) + 2 * B * d * n
        else:
            self.z, self.y = (
                np.ascontiguousarray(np.transpose(a, (1, 2, 0)), np.float32) for a in (zs, ys)
            )
            self.w = np.ones((m, B), np.float32)
            self.gz = np.empty((n, d, B), np.float32)
            size = 2 * n * m * B + 5 * (m + 1) * B
        self.val = np.empty(B, np.float32)
        self.work = np.zeros(size, np.float32)

    def __call__(self):
        n, m, d, B = self.shape
        self.fn(n, m, d, B, self.z, self.y, self.w, self.gamma, self.val, self.gz, self.work)
        return self.val, self.gz if self.jax_layout else np.transpose(self.gz, (2, 0, 1))


def _case(fns, name, zs, ys, gamma, repeats):
    """hrijax's value and gradient and each C sweep's on one workload: prints a line
    each; returns ``{sweep: hrijax's time / the sweep's}``."""
    B, n, d = zs.shape
    band = jnp.asarray(n + ys.shape[1])
    g = jnp.float32(gamma)

    def objective(z):
        return soft_dtw_to_data(z, jnp.asarray(ys), g, band).sum()

    ours = jax.jit(jax.value_and_grad(objective))
    values = jax.jit(lambda z: soft_dtw_to_data(z, jnp.asarray(ys), g, band))
    z = jnp.asarray(zs)
    compile_s, t_ours = time_call(ours, z, repeats=repeats)
    jv, (_, jg) = np.asarray(values(z)), ours(z)
    jg = np.asarray(jg)
    cells = B * n * ys.shape[1]
    print(
        f"{name:<24} hrijax {t_ours * 1e3:7.2f} ms ({t_ours / cells * 1e9:5.2f} ns a cell)"
        f"   [compile {compile_s:.1f} s]"
    )
    ratios = {}
    for sweep, fn in fns.items():
        native = _Native(fn, SWEEPS[sweep][2], zs, ys, gamma)
        _, t_c = time_call(native, repeats=repeats)
        cv, cg = native()
        dv = float(np.max(np.abs(cv - jv) / np.abs(jv)))
        dg = float(np.max(np.abs(cg - jg)) / np.max(np.abs(jg)))
        if not (dv < 1e-5 and dg < 1e-4):
            raise AssertionError(
                f"{name}, C by {sweep}: disagrees with hrijax (values {dv:.1e}, grads {dg:.1e})"
            )
        ratios[sweep] = t_ours / t_c
        print(
            f"{'':<24} C by {sweep:<14} {t_c * 1e3:7.2f} ms ({t_c / cells * 1e9:5.2f} ns)   "
            f"hrijax / C {ratios[sweep]:4.2f}   [agree: values {dv:.0e}, grads {dg:.0e}]"
        )
    return ratios


def _flushes_subnormals() -> bool:
    tiny = np.array([1e-39], np.float32)
    return bool((tiny * np.float32(1.0))[0] == 0.0)


def main(repeats: int = 15):
    set_small_loop_threshold()  # as `hrijax reproduce` runs it (before JAX's backends start)
    with tempfile.TemporaryDirectory() as tmp:
        fns = _compile(Path(tmp))
        if fns is None:
            print("no C compiler (cc, gcc or $CC): nothing to compare")
            return {}
        if _flushes_subnormals():
            raise RuntimeError("loading the C references turned on flush-to-zero in this process")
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
            out[name] = _case(fns, name, zs, ys, gamma, repeats)
    return out


if __name__ == "__main__":
    main()
