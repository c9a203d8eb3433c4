"""512-bit CPU vectors for the DTW kernels: only on AVX-512 CPU backends, per program;
the fast-compile preset and LLVM's lowest level, per program; the small-loop threshold
of ``hrijax reproduce``'s processes."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax._xla import (
    FAST_COMPILE,
    fast_compile_jit,
    fast_compile_options,
    has_avx512,
    set_small_loop_threshold,
    single_run_jit,
    single_run_options,
    wide_jit,
    wide_vector_options,
)

AVX512 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512f avx512dq\n"
AVX2 = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512_fake\n"
WIDE = {"xla_cpu_prefer_vector_width": 512}


def _x86_with_fma() -> bool:
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return any(line.startswith("flags") and "fma" in line.split() for line in text.splitlines())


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
    # what a top-level call runs: the program compiled with wide_vector_options
    mine = jax.jit(f, static_argnames="n", compiler_options=wide_vector_options())
    text = mine.lower(x, n=2).compile().as_text()
    assert wide.lower(x, n=2).compile().as_text() == text


@pytest.mark.parametrize(
    "options_fn, option, user_flag",
    [
        (fast_compile_options, {"xla_cpu_opt_preset": FAST_COMPILE},
         "--xla_cpu_opt_preset=CPU_OPT_PRESET_FAST_RUNTIME"),
        (single_run_options, {"xla_backend_optimization_level": 0},
         "--xla_backend_optimization_level=3"),
    ],
)  # fmt: skip
def test_per_program_options_only_on_a_cpu_backend_and_a_user_setting_wins(
    options_fn, option, user_flag
):
    assert options_fn("cpu", {}) == option
    assert options_fn("cpu", {"XLA_FLAGS": "--xla_cpu_ftz=true"}) == option
    assert options_fn("gpu", {}) == {}
    assert options_fn("cpu", {"XLA_FLAGS": user_flag}) == {}


def test_fast_compile_jit_compiles_with_the_preset_and_gives_the_numbers_to_rounding():
    def f(x, n):
        y = x
        for _ in range(n):  # a chain of small ops, as in an MJX step
            y = jnp.sin(y) * jnp.cos(x) + y * y / (1.0 + x * x)
        return jnp.cumsum(y)

    x = jnp.linspace(-1.0, 1.0, 23)
    fast = fast_compile_jit(f, static_argnames="n")
    assert fast._cache_size() == 0
    np.testing.assert_allclose(fast(x, n=6), jax.jit(lambda y: f(y, 6))(x), rtol=1e-5, atol=1e-6)
    assert fast._cache_size() == 1 and fast.__name__ == "f"
    # the wrapper's own program is the preset's, which differs from the default
    # pipeline's (the preset skips XLA's simplification pipeline)
    preset = jax.jit(f, static_argnames="n", compiler_options=fast_compile_options())
    text = preset.lower(x, n=6).compile().as_text()
    assert fast.lower(x, n=6).compile().as_text() == text
    assert text != jax.jit(f, static_argnames="n").lower(x, n=6).compile().as_text()
    grad = jax.jit(jax.grad(lambda y: fast(y, n=2).sum()))(x)  # nested: a plain jit
    np.testing.assert_allclose(grad, jax.grad(lambda y: f(y, 2).sum())(x), rtol=1e-5, atol=1e-6)
    with pytest.raises(RuntimeError, match="not a valid enum value"):  # refused, not ignored
        jax.jit(lambda y: f(y, 1), compiler_options={"xla_cpu_opt_preset": "FAST"}).lower(
            x
        ).compile()


def test_single_run_jit_compiles_at_level_0_and_gives_the_numbers_to_rounding():
    def f(x, n):
        return x * x[::-1] + n * x  # multiply-adds for LLVM to contract

    x = jax.random.normal(jax.random.PRNGKey(3), (900,))
    once = single_run_jit(f, static_argnames="n")
    assert once._cache_size() == 0
    default = jax.jit(lambda y: f(y, 2.0))(x)
    got = once(x, n=2.0)
    np.testing.assert_allclose(got, default, rtol=1e-5, atol=1e-6)
    assert once._cache_size() == 1 and once.__name__ == "f"
    # the wrapper runs the level-0 program: bit for bit its numbers, which differ from
    # the default pipeline's (LLVM contracts the multiply-adds into FMAs only above 0)
    level0 = jax.jit(lambda y: f(y, 2.0), compiler_options=single_run_options())(x)
    np.testing.assert_array_equal(got, level0)
    if _x86_with_fma():
        assert not np.array_equal(np.asarray(got), np.asarray(default))
    nested = jax.jit(lambda y: once(y, n=2.0))(x)  # nested: a plain jit
    np.testing.assert_array_equal(nested, default)


def test_small_loop_threshold_is_added_once_and_a_user_setting_wins():
    option = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold"
    env = {}
    assert set_small_loop_threshold(environ=env)
    assert env["XLA_FLAGS"] == f"{option}=1000000"
    assert not set_small_loop_threshold(environ=env)  # there already
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert set_small_loop_threshold(5, environ=env)
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {option}=5"
    mine = {"XLA_FLAGS": f"{option}=0"}
    assert not set_small_loop_threshold(environ=mine) and mine["XLA_FLAGS"] == f"{option}=0"
    with pytest.raises(ValueError, match="nbytes"):
        set_small_loop_threshold(-1, environ={})


def test_this_xla_knows_the_small_loop_option():
    # XLA passes backend options it does not know to LLVM, which aborts on them
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    assert set_small_loop_threshold(environ=env)
    code = "import jax; print(float(jax.lax.fori_loop(0, 3, lambda i, x: x + i, 0.0)))"
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "3.0"
