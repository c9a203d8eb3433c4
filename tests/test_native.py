"""The C DTW kernels (``hrijax._native``) against the float64 cost-matrix
kernel (itself tested against tslearn) and against the XLA kernels they stand in for:
soft-DTW values, gradients in the moving series and in gamma, hard DTW values and
paths, bands, weights, both metrics, 1-4 dimensions, ``vmap``, the fallbacks and the
build's failure modes."""

import ctypes
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import _native
from hrijax.soft_dtw import _windowed
from hrijax.soft_dtw.soft import batched_soft_dtw

needs_native = pytest.mark.skipif(
    not _native.available(), reason="no C compiler here: the XLA kernel runs instead"
)


def _objective(native, ys, w, band, metric, coef):
    def f(z, g):
        vals = _windowed.soft_dtw_to_data(z, ys, g, band, metric, y_weight=w, native=native)
        return jnp.sum(coef * vals)

    return jax.jit(jax.value_and_grad(f, argnums=(0, 1)))


@needs_native
@pytest.mark.parametrize(
    ("n", "m", "d", "band", "metric"),
    [
        (9, 7, 1, None, "sqeuclidean"),
        (9, 7, 2, 2, "sqeuclidean"),
        (6, 11, 3, 1, "sqeuclidean"),
        (12, 12, 4, None, "euclidean"),
        (1, 5, 2, None, "sqeuclidean"),
        (5, 1, 1, None, "euclidean"),
        (30, 24, 4, 3, "sqeuclidean"),
    ],
)
def test_matches_float64_reference(rng, n, m, d, band, metric):
    """float32 C against float64: values within 2e-6 relative, d/dz within 2e-5 of its
    largest entry, d/dgamma within 1e-3 relative (it is a difference of two sums of the
    costs, value - <E, D>, so float32 loses digits there; the XLA kernel in float32 is
    no closer)."""
    B = 4
    z64, y64 = rng.normal(size=(B, n, d)), np.cumsum(rng.normal(size=(B, m, d)), 1)
    w64 = (rng.uniform(size=(B, m)) > 0.3) * rng.uniform(0.5, 1.5, size=(B, m))
    b = n + m if band is None else band
    coef = np.arange(1.0, B + 1.0)  # distinct cotangents per pair
    with jax.enable_x64(True):
        full_n, full_m = jnp.full(B, n), jnp.full(B, m)
        ys, w = jnp.asarray(y64), jnp.asarray(w64)

        def reference(z, g):
            vals = batched_soft_dtw(z, ys, g, full_n, full_m, b, metric, y_weight=w)
            return jnp.sum(jnp.asarray(coef) * vals)

        v0, (dz0, dg0) = jax.value_and_grad(reference, argnums=(0, 1))(jnp.asarray(z64), 0.3)
        v0, dz0, dg0 = float(v0), np.asarray(dz0), float(dg0)
    f32 = [jnp.asarray(a, jnp.float32) for a in (y64, w64, coef, z64)]
    vg = _objective(True, f32[0], f32[1], b, metric, f32[2])
    v1, (dz1, dg1) = vg(f32[3], jnp.float32(0.3))
    assert dz1.dtype == jnp.float32 and dz1.shape == (B, n, d)
    np.testing.assert_allclose(float(v1), v0, rtol=2e-6)
    np.testing.assert_allclose(dz1, dz0, atol=2e-5 * np.abs(dz0).max())
    np.testing.assert_allclose(float(dg1), dg0, rtol=1e-3, atol=1e-5 * abs(v0) / 0.3)


@needs_native
def test_agrees_with_xla_kernel_and_vmaps(rng):
    """The C and XLA kernels on the chapter 2 grid's shape (1-d pairs of 250, Adam's
    value and gradient), under ``vmap`` over problems with a gamma each: the same to
    float rounding; and the batched call equals the problems one by one."""
    P, B, T = 3, 5, 250
    ys = jnp.asarray(np.cumsum(rng.normal(scale=0.1, size=(P, B, T, 1)), 2), jnp.float32)
    zs = ys.mean(1, keepdims=True) + jnp.asarray(rng.normal(scale=0.05, size=(P, B, T, 1)))
    zs = zs.astype(jnp.float32)
    w = jnp.asarray(rng.uniform(size=(P, B, T)) > 0.2, jnp.float32)
    gammas = jnp.asarray([0.01, 0.05, 0.2], jnp.float32)

    def problem(native):
        def f(z, y, wt, g):
            return jnp.sum(_windowed.soft_dtw_to_data(z, y, g, 2 * T, y_weight=wt, native=native))

        return jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 3))))

    v_c, (dz_c, dg_c) = problem(True)(zs, ys, w, gammas)
    v_x, (dz_x, dg_x) = problem(False)(zs, ys, w, gammas)
    np.testing.assert_allclose(v_c, v_x, rtol=1e-5)
    np.testing.assert_allclose(dz_c, dz_x, atol=1e-4 * float(jnp.abs(dz_x).max()))
    np.testing.assert_allclose(dg_c, dg_x, rtol=2e-3)
    one = jax.jit(lambda z, y, wt, g: _windowed.soft_dtw_to_data(z, y, g, 2 * T, y_weight=wt))
    for p in range(P):
        np.testing.assert_array_equal(
            one(zs[p], ys[p], w[p], gammas[p]),
            jax.jit(jax.vmap(one))(zs, ys, w, gammas)[p],
        )


@needs_native
def test_pairs_shared_over_threads_give_the_callers_bits(rng, monkeypatch):
    """A call's pairs shared out over XLA's intra-op pool (the default) and on the
    calling thread alone (``HRIJAX_NATIVE_THREADS=1``): the same soft-DTW values and
    gradients and hard DTW values and paths bit for bit, in repeated calls (a race
    would show as a differing or missing pair), with a gamma and band per vmapped
    problem and an odd number of pairs."""
    P, B, n, m, d = 3, 7, 90, 110, 2  # one call of 21 pairs of 9900 cells: shared
    ys = jnp.asarray(np.cumsum(rng.normal(size=(P, B, m, d)), 2), jnp.float32)
    zs = jnp.asarray(rng.normal(size=(P, B, n, d)), jnp.float32)
    w = jnp.asarray(rng.uniform(size=(P, B, m)) > 0.1, jnp.float32)
    gammas = jnp.asarray([0.01, 0.1, 1.0], jnp.float32)
    bands = jnp.asarray([5, 40, n + m], jnp.int32)

    def f(z, y, wt, g, b):
        return jnp.sum(_windowed.soft_dtw_to_data(z, y, g, b, y_weight=wt))

    def g(z, y, b):
        return _windowed.dtw_paths_to_data(z, y, b, "sqeuclidean")

    soft = jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 3))))
    hard = jax.jit(jax.vmap(g))

    def both():
        out = soft(zs, ys, w, gammas, bands), hard(zs, ys, bands)
        return [np.asarray(a) for a in jax.tree.leaves(out)]

    monkeypatch.setenv("HRIJAX_NATIVE_THREADS", "1")
    alone = both()
    monkeypatch.delenv("HRIJAX_NATIVE_THREADS")
    for _ in range(20):
        for a, b in zip(alone, both(), strict=True):
            np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))
    assert np.isfinite(alone[0]).all() and (alone[0] > 0).all()


@needs_native
def test_routing():
    """float32 with 1-4 dimensions runs the C (a custom call in the program); float64 and
    more than 4 dimensions run the XLA loops."""
    for d, native in ((1, True), (3, True), (4, True), (5, False)):
        z = jnp.zeros((2, 6, d), jnp.float32)
        text = jax.jit(lambda a: _windowed.soft_dtw_to_data(a, a, 0.1, 12)).lower(z).as_text()
        assert ("hrijax_soft_dtw" in text) is native, d
    with jax.enable_x64(True):
        z = jnp.zeros((2, 6, 1), jnp.float64)
        text = jax.jit(lambda a: _windowed.soft_dtw_to_data(a, a, 0.1, 12)).lower(z).as_text()
        assert "hrijax_soft_dtw" not in text
    assert not _native.available(jnp.float64) and not _native.available(jnp.float32, dims=5)


@needs_native
def test_loading_leaves_flush_to_zero_off():
    """The library is linked without -ffast-math, whose crtfastmath would make every
    subnormal float of the process's threads flush to zero (NumPy's here; XLA sets its
    own threads' mode)."""
    tiny = np.array([1e-39], np.float32)
    assert (tiny * np.float32(1.0))[0] != 0.0


def test_switched_off_and_failed_builds_fall_back(monkeypatch, tmp_path):
    """``HRIJAX_NATIVE=0`` and a missing compiler turn the C kernel off silently; a
    compiler that fails warns once and the XLA kernel runs."""
    _native._registered.cache_clear()
    try:
        monkeypatch.setenv("HRIJAX_NATIVE", "0")
        assert not _native.available()
        _native._registered.cache_clear()
        monkeypatch.delenv("HRIJAX_NATIVE")
        monkeypatch.setattr(_native, "_compiler", lambda: None)
        assert not _native.available()
        _native._registered.cache_clear()
        monkeypatch.setattr(_native, "_compiler", lambda: "false")  # exits 1
        monkeypatch.setenv("HRIJAX_CACHE_DIR", str(tmp_path))
        with pytest.warns(RuntimeWarning, match="could not be built"):
            assert not _native.available()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert not _native.available()  # cached: no second warning
        z = jnp.ones((1, 4, 1), jnp.float32)
        assert np.isfinite(float(_windowed.soft_dtw_to_data(z, z, 0.1, 8)[0]))
    finally:
        monkeypatch.undo()
        _native._registered.cache_clear()


@needs_native
def test_build_is_cached_and_keyed(tmp_path):
    """A second process finds the library built by the first and runs no compiler (the
    same compiler's version, but any build would fail)."""
    code = (
        "import jax.numpy as jnp; from hrijax import _native; "
        "from hrijax.soft_dtw import _windowed; "
        "assert _native.available(); z = jnp.ones((1, 3, 1)); "
        "print(float(_windowed.soft_dtw_to_data(z, z, 0.1, 6)[0]))"
    )
    env = {"HRIJAX_CACHE_DIR": str(tmp_path), "JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"}
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    built = sorted(tmp_path.glob("kernels_*.so"))
    assert len(built) == 1
    cc = tmp_path / "cc-that-fails"  # reports cc's version, fails to compile anything
    cc.write_text('#!/bin/sh\n[ "$1" = --version ] && exec cc --version\nexit 1\n')
    cc.chmod(0o755)
    env["CC"] = str(cc)
    second = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout
    assert sorted(tmp_path.glob("kernels_*.so")) == built
    lib = ctypes.CDLL(str(built[0]))
    assert len(_native.TARGETS) == 10  # 4 soft-DTW, 4 hard DTW, the PCHIP fill, Threefry
    assert all(hasattr(lib, name) for name in _native.TARGETS)


@needs_native
def test_without_a_cache_directory_builds_in_a_temporary_one(monkeypatch):
    """No home directory known (or the cache not writable): the library is built in a
    temporary directory and the C kernel still runs."""
    _native._registered.cache_clear()
    try:
        monkeypatch.setattr(_native, "_cache_dir", lambda: None)
        assert _native.available()
        z = jnp.ones((1, 4, 1), jnp.float32)
        np.testing.assert_allclose(
            _windowed.soft_dtw_to_data(z, z, 0.1, 8),
            _windowed.soft_dtw_to_data(z, z, 0.1, 8, native=False),
            rtol=1e-6,
        )
    finally:
        monkeypatch.undo()
        _native._registered.cache_clear()


@needs_native
@pytest.mark.parametrize(
    ("n", "m", "d", "band", "metric"),
    [
        (9, 7, 1, None, "euclidean"),
        (9, 7, 2, 2, "sqeuclidean"),
        (6, 11, 3, 1, "euclidean"),
        (25, 25, 4, None, "sqeuclidean"),
        (1, 5, 2, None, "euclidean"),
        (5, 1, 1, None, "sqeuclidean"),
        (30, 24, 4, 3, "euclidean"),
    ],
)
def test_hard_dtw_matches_xla_kernel(rng, n, m, d, band, metric):
    """Hard DTW in C against the XLA loops: values within 1e-6 relative, the same paths
    and lengths (continuous data: no ties), the same dtypes; derivatives (from the XLA
    loops) and ``vmap`` over problems with a band each."""
    B = 3
    zs = jnp.asarray(rng.normal(size=(B, n, d)), jnp.float32)
    ys = jnp.asarray(np.cumsum(rng.normal(size=(B, m, d)), 1), jnp.float32)
    b = n + m if band is None else band
    got = _windowed.dtw_paths_to_data(zs, ys, b, metric)
    want = _windowed.dtw_paths_to_data(zs, ys, b, metric, native=False)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-6)
    for g, w in zip(got[1:], want[1:], strict=True):
        assert g.dtype == w.dtype and g.shape == w.shape
        np.testing.assert_array_equal(g, w)
    np.testing.assert_allclose(_windowed.dtw_to_data(zs, ys, b, metric), want[0], rtol=1e-6)

    def total(z, native):
        return _windowed.dtw_to_data(z, ys, b, metric, native=native).sum()

    np.testing.assert_allclose(
        jax.grad(total)(zs, True), jax.grad(total)(zs, False), rtol=1e-6, atol=1e-6
    )
    bands = jnp.asarray([1, 3, n + m])[:B]
    batched = jax.vmap(lambda z, y, bb: _windowed.dtw_paths_to_data(z, y, bb, metric))
    reference = jax.vmap(
        lambda z, y, bb: _windowed.dtw_paths_to_data(z, y, bb, metric, native=False)
    )
    zb, yb = jnp.stack([zs] * 3), jnp.stack([ys] * 3)
    for g, w in zip(batched(zb, yb, bands), reference(zb, yb, bands), strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-6)


@needs_native
def test_hard_dtw_ties_break_as_the_xla_kernel():
    """Constant and repeated series tie everywhere: the diagonal first, then up, then
    left, as :func:`hrijax.soft_dtw._engine.backtrack`."""
    z = jnp.zeros((2, 6, 1), jnp.float32)
    y = jnp.asarray([[[0.0]] * 9, [[1.0], [1.0], [0.0], [0.0], [0.0], [1.0], [1.0], [0.0], [0.0]]])
    y = y.astype(jnp.float32)
    got = _windowed.dtw_paths_to_data(z, y, 15, "sqeuclidean")
    want = _windowed.dtw_paths_to_data(z, y, 15, "sqeuclidean", native=False)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


@needs_native
def test_pchip_in_c_is_the_xla_fill_bit_for_bit(rng):
    """The C PCHIP (one custom call for all rows) against the XLA version it stands in
    for: the same float32 numbers on random gaps (and integer data: zero slopes, sign
    changes), whole-NaN and one-sample rows, under vmap; gradients through the XLA
    version; scipy's interpolant to float32 rounding."""
    from scipy.interpolate import PchipInterpolator

    from hrijax import series

    xla, ours = jax.jit(series._pchip_rows_xla), jax.jit(series._pchip_column)
    for trial in range(40):
        T = int(rng.integers(1, 50))
        y = np.cumsum(rng.normal(size=(4, T)), axis=1).astype(np.float32)
        if trial % 4 == 0:
            y = np.round(y)
        y[rng.random((4, T)) < rng.uniform(0.0, 0.9)] = np.nan
        y[0] = np.nan  # no known sample: 0
        np.testing.assert_array_equal(np.asarray(ours(y)), np.asarray(xla(y)))
    one = np.full((1, 9), np.nan, np.float32)
    one[0, 4] = 2.5
    np.testing.assert_array_equal(np.asarray(ours(one)), np.full((1, 9), 2.5, np.float32))
    batch = np.where(rng.random((3, 5, 30)) < 0.3, np.nan, rng.normal(size=(3, 5, 30)))
    batch = batch.astype(np.float32)
    np.testing.assert_array_equal(
        np.asarray(jax.vmap(series._pchip_column)(batch)), np.asarray(xla(batch))
    )
    y = np.sin(np.arange(40) / 5.0).astype(np.float32)
    y[[3, 4, 5, 17, 30, 31]] = np.nan
    known = ~np.isnan(y)
    ref = PchipInterpolator(np.flatnonzero(known), y[known])(np.arange(40))
    np.testing.assert_allclose(np.asarray(ours(y)), ref, atol=1e-6)
    grad = jax.grad(lambda v: series._pchip_column(v).sum())(jnp.asarray(np.nan_to_num(y)))
    ref_grad = jax.grad(lambda v: series._pchip_rows_xla(v).sum())(jnp.asarray(np.nan_to_num(y)))
    np.testing.assert_array_equal(np.asarray(grad), np.asarray(ref_grad))
