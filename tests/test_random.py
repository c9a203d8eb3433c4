"""Eager random draws at bucketed sizes (hrijax._random): the same bits as jax.random."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import _random as R


@pytest.mark.parametrize("n", [1, 2, 3, 37, 512, 513, 4097])
def test_draws_are_jax_randoms_bit_for_bit(n):
    key = jax.random.PRNGKey(11)
    np.testing.assert_array_equal(R.split(key, n), jax.random.split(key, n))
    np.testing.assert_array_equal(
        R.uniform(key, (n,), minval=-2.0, maxval=0.5),
        jax.random.uniform(key, (n,), minval=-2.0, maxval=0.5),
    )
    np.testing.assert_array_equal(R.normal(key, (n, 3)), jax.random.normal(key, (n, 3)))
    assert R.split(key, n).dtype == jnp.uint32


def test_one_program_per_bucket():
    """Every size up to 512 draws through the program compiled for 512 rows."""
    from hrijax.runner.timing import compile_profile

    key = jax.random.PRNGKey(3)
    R.split(key, 5)  # the bucket's program, compiled once
    keys = [jax.random.fold_in(key, n) for n in (6, 7, 100, 300)]
    before = compile_profile()
    for k, n in zip(keys, (6, 7, 100, 300), strict=True):
        R.split(k, n)
    after = compile_profile()
    splits = {k: after[k][1] - before.get(k, (0, 0))[1] for k in after if "threefry_split" in k}
    assert not any(splits.values()), splits
    assert R.bucket(1) == R.bucket(512) == 512 and R.bucket(513) == R.bucket(4096) == 4096


def test_traced_and_typed_keys_take_the_plain_path():
    key = jax.random.PRNGKey(0)
    traced = jax.jit(lambda k: R.split(k, 3))(key)
    np.testing.assert_array_equal(traced, jax.random.split(key, 3))
    typed = jax.random.key(0)
    out = R.split(typed, 4)
    assert jax.dtypes.issubdtype(out.dtype, jax.dtypes.prng_key)
    np.testing.assert_array_equal(
        jax.random.key_data(out), jax.random.key_data(jax.random.split(typed, 4))
    )
    np.testing.assert_array_equal(R.uniform(key, ()), jax.random.uniform(key, ()))
