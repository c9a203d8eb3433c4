"""jax.random's Threefry hash lowered to the C kernel (hrijax._threefry): JAX's bits."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32

import hrijax  # noqa: F401  (installs the lowering)
from hrijax import _native, _threefry

needs_c = pytest.mark.skipif(
    not _native.available(), reason="the C kernels are not built here (no compiler, or off)"
)


@pytest.mark.parametrize(
    "key, count, expected",
    [  # Random123's known answers for Threefry-2x32-20 (JAX's own test vectors)
        ([0, 0], [0, 0], [0x6B200159, 0x99BA4EFE]),
        ([0xFFFFFFFF] * 2, [0xFFFFFFFF] * 2, [0x1CB996FC, 0xBB002BE7]),
        ([0x13198A2E, 0x03707344], [0x243F6A88, 0x85A308D3], [0xC4923A9C, 0x483DF7A0]),
    ],
)
def test_known_answers(key, count, expected):
    got = jax.jit(threefry_2x32)(np.uint32(key), np.uint32(count))
    np.testing.assert_array_equal(np.asarray(got), np.uint32(expected))


@needs_c
def test_draws_lower_to_the_c_kernel():
    assert _threefry.install()
    text = jax.jit(lambda k: jax.random.normal(k, (5, 3))).lower(jax.random.PRNGKey(0)).as_text()
    assert _native.THREEFRY_TARGET in text
    assert "hrijax_threefry2x32" not in jax.jit(lambda x: x + 1).lower(1.0).as_text()


@needs_c
def test_exported_programs_keep_jaxs_lowering():
    """``jax.export``'s programs run where the C kernel is unknown: JAX's own rule."""
    key = jax.random.PRNGKey(4)
    exported = jax.export.export(jax.jit(lambda k: jax.random.normal(k, (6,))))(key)
    assert _native.THREEFRY_TARGET not in exported.mlir_module()
    np.testing.assert_array_equal(np.asarray(exported.call(key)), jax.random.normal(key, (6,)))


_DRAWS = """
import sys, numpy as np, jax, jax.numpy as jnp
import hrijax
k, kt = jax.random.PRNGKey(42), jax.random.key(7)
out = dict(
    normal=jax.random.normal(k, (1001, 3)),
    uniform=jax.random.uniform(k, (17,), minval=-2.0, maxval=3.0),
    split=jax.random.key_data(jax.random.split(kt, 5)),
    fold=jax.random.fold_in(k, 12345),
    randint=jax.random.randint(k, (50,), 0, 1000),
    perm=jax.random.permutation(k, 100),
    bits8=jax.random.bits(k, (9,), dtype=jnp.uint8),
    empty=jax.random.normal(k, (0, 3)),
    scalar=jax.random.normal(k, ()),
    vmapped=jax.jit(jax.vmap(jax.vmap(lambda a: jax.random.uniform(a, (2, 3)))))(
        jax.random.split(k, 12).reshape(3, 4, 2)
    ),
    gamma=jax.random.gamma(k, 2.5, (20,)),
)
np.savez(sys.argv[1], **{n: np.asarray(v) for n, v in out.items()})
"""


@needs_c
def test_draws_equal_jaxs_own_lowering_bit_for_bit(tmp_path):
    """The same draws in a process with the C kernels (this lowering) and in one with
    them off (JAX's)."""
    files = {}
    for switch in ("1", "0"):
        files[switch] = tmp_path / f"draws_{switch}.npz"
        env = {**os.environ, _native.ENV_SWITCH: switch, "JAX_PLATFORMS": "cpu"}
        res = subprocess.run(
            [sys.executable, "-c", _DRAWS, str(files[switch])],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr[-2000:]
    on, off = np.load(files["1"]), np.load(files["0"])
    assert on.files == off.files
    for name in on.files:
        np.testing.assert_array_equal(on[name], off[name], err_msg=name)


@needs_c
def test_the_kernel_under_vmap_and_jit_matches_eager_draws():
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    eager = np.stack([np.asarray(jax.random.normal(k, (4,))) for k in keys])
    batched = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (4,))))(keys)
    np.testing.assert_array_equal(np.asarray(batched), eager)
    assert jnp.asarray(batched).dtype == jnp.float32
