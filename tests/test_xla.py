"""512-bit CPU vectors for the DTW kernels: only on AVX-512 CPU backends, per program."""

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._xla import has_avx512, wide_jit, wide_vector_options

AVX512 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512f avx512dq\n"
AVX2 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512_fake\n"
WIDE = {"xla_cpu_prefer_vector_width": 512}


def _cpuinfo(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_avx512_detected_from_the_flags_line(tmp_path):
    assert has_avx512(_cpuinfo(tmp_path, "a", AVX512))
    assert not has_avx512(_cpuinfo(tmp_path, "b", AVX2))  # a longer name is not avx512f
    assert not has_avx512(tmp_path / "missing")  # unreadable: no


def test_wide_vectors_only_on_an_avx512_cpu_backend_and_a_user_width_wins(tmp_path):
    wide, narrow = _cpuinfo(tmp_path, "a", AVX512), _cpuinfo(tmp_path, "b", AVX2)
    assert wide_vector_options("cpu", {}, wide) == WIDE
    assert (
        wide_vector_options("cpu", {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, wide)
        == WIDE
    )
    assert wide_vector_options("cpu", {}, narrow) == {}
    assert wide_vector_options("gpu", {}, wide) == {}
    mine = {"XLA_FLAGS": "--xla_cpu_prefer_vector_width=256"}
    assert wide_vector_options("cpu", mine, wide) == {}


def test_wide_jit_is_jit_with_the_same_numbers():
    def f(x, n):
        return jnp.cumsum(jnp.exp(-x) * n)

    x = jnp.linspace(0.0, 3.0, 37)
    wide = wide_jit(f, static_argnames="n")
    assert wide._cache_size() == 0
    np.testing.assert_array_equal(wide(x, n=2), jax.jit(lambda y: f(y, 2))(x))
    assert wide._cache_size() == 1
    # nested in jit and grad (JAX takes compiler options at the top level only)
    grad = jax.jit(jax.grad(lambda y: wide(y, n=2).sum()))(x)
    np.testing.assert_allclose(grad, jax.grad(lambda y: f(y, 2).sum())(x), rtol=1e-6)
    assert wide.__name__ == "f"
