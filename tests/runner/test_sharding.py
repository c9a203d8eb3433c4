"""Sweeps over several devices: run in a subprocess with two CPU host devices."""

import os
import subprocess
import sys
import textwrap


def test_sharded_map_on_two_host_devices():
    code = textwrap.dedent(
        """
        import jax, jax.numpy as jnp, numpy as np
        from hrijax.runner.sharding import sharded_map
        from hrijax.soft_dtw import dtw_distance
        assert jax.device_count() == 2, jax.devices()
        xs = jnp.asarray(np.random.default_rng(0).normal(size=(7, 12, 2)), jnp.float32)
        f = jax.vmap(lambda x: dtw_distance(x, xs[0]))
        out = sharded_map(f, xs)
        assert out.shape == (7,)
        g = jax.vmap(lambda x, y: dtw_distance(x, y), (0, None))
        np.testing.assert_allclose(  # a broadcast argument: every device gets it whole
            np.asarray(sharded_map(g, xs, broadcast=(xs[1],))), np.asarray(g(xs, xs[1])),
            rtol=1e-6,
        )
        np.testing.assert_allclose(np.asarray(out), np.asarray(jax.jit(f)(xs)), rtol=1e-6)
        inner = jax.jit(f)(jax.device_put(
            jnp.concatenate([xs, xs[-1:]]),
            jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(jax.devices()), ("s",)),
                                       jax.sharding.PartitionSpec("s"))))
        assert len(inner.sharding.device_set) == 2
        from hrijax.runner.sharding import device_map
        one = jax.jit(lambda a: jax.lax.map(lambda x: dtw_distance(x, xs[0]), a, batch_size=2))
        split = jax.jit(lambda a: device_map(lambda x: dtw_distance(x, xs[0]), a, batch_size=2))
        np.testing.assert_array_equal(np.asarray(split(xs)), np.asarray(one(xs)))
        from hrijax.soft_dtw import pairwise_dtw
        np.testing.assert_allclose(  # another batch width: float rounding may differ
            np.asarray(pairwise_dtw(xs, devices=jax.devices())), np.asarray(pairwise_dtw(xs)),
            rtol=1e-6,
        )
        from hrijax.runner.sharding import chunked_map
        second = jax.devices()[1]  # inputs committed to one device: the chunks stay there
        got = chunked_map(jax.jit(lambda a: a * 2.0), jax.device_put(xs, second), chunk=3)
        assert got.devices() == {second} and got.committed
        np.testing.assert_array_equal(np.asarray(got), np.asarray(xs) * 2.0)
        assert chunked_map(jax.jit(lambda a: a + 1.0), xs, chunk=3).devices() == {
            jax.devices()[0]
        }
        from hrijax.soft_dtw import soft_dtw_barycenter
        holey = xs[:5].at[1, 3:6].set(jnp.nan)  # 5 series over 2 devices: one padded row
        kw = dict(init=xs[0], n_iter=4, allow_missing=True, optimizer="adam", learning_rate=0.05)
        ref = soft_dtw_barycenter(holey, 0.5, **kw)
        got = soft_dtw_barycenter(holey, 0.5, devices=jax.devices(), **kw)
        np.testing.assert_allclose(np.asarray(got.losses), np.asarray(ref.losses), rtol=1e-5)
        np.testing.assert_allclose(
            np.asarray(got.barycenter), np.asarray(ref.barycenter), atol=1e-4
        )
        print("ok")
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().endswith("ok")


def test_device_map_on_one_device_is_lax_map():
    import jax
    import jax.numpy as jnp
    import numpy as np
    import pytest

    from hrijax.runner.sharding import device_map

    xs = jnp.arange(12.0).reshape(6, 2)
    traced = []

    def dot(x, y):
        traced.append(x.shape)
        return (x * y).sum()

    out = jax.jit(lambda a, b: device_map(dot, a, b, batch_size=4))(xs, xs)
    np.testing.assert_array_equal(np.asarray(out), np.asarray((xs * xs).sum(1)))
    # 6 rows in batches of 4: padded to 8, one copy of fn (lax.map alone traces a second
    # one for the remainder of 2)
    assert len(traced) == 1, traced
    with pytest.raises(ValueError, match="leading"):
        device_map(lambda x, y: x, xs, xs[:3])
    from hrijax.soft_dtw import pairwise_dtw

    series = xs.reshape(3, 4, 1)
    np.testing.assert_array_equal(
        np.asarray(pairwise_dtw(series, devices=jax.devices()[:1])),
        np.asarray(pairwise_dtw(series)),
    )
    with pytest.raises(ValueError, match="devices"):
        pairwise_dtw(series, devices=["cpu"])
    from hrijax.soft_dtw import soft_dtw_barycenter

    with pytest.raises(ValueError, match="devices"):
        soft_dtw_barycenter(series, 0.1, devices="cpu")


def test_chunked_map_is_one_call_on_the_whole_batch_and_one_compile():
    import jax
    import jax.numpy as jnp
    import numpy as np
    import pytest

    from hrijax.runner.sharding import chunked_map

    f = jax.jit(lambda x, y: (x * 2.0 + y[:, None], y.sum(axis=-1) if y.ndim > 1 else -y))
    for n in (1, 5, 8, 13):  # below, at and across chunk borders
        x, y = jnp.arange(n * 3.0).reshape(n, 3), jnp.arange(n * 1.0)
        out = chunked_map(f, x, y, chunk=4)
        for a, b in zip(out, f(x, y), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert f._cache_size() == 5  # four whole-batch sizes, one chunk shape
    with pytest.raises(ValueError, match="chunk"):
        chunked_map(f, x, y, chunk=0)
    with pytest.raises(ValueError, match="same leading"):
        chunked_map(f, x, y[:2], chunk=4)


def test_chunked_map_glue_compiles_nothing_and_takes_key_arrays():
    # the chunks are sliced, padded and joined on the host: once the chunk program is
    # compiled, a batch of a new size compiles nothing (each eager JAX slice, pad and
    # concatenation compiled a program of its own before)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from hrijax.runner.sharding import chunked_map
    from hrijax.runner.timing import compile_profile

    f = jax.jit(lambda x, y: (x * 2.0 + y[:, None], -y))
    x, y = jnp.arange(9 * 3.0).reshape(9, 3), jnp.arange(9.0)
    chunked_map(f, x, y, chunk=4)  # compiles the chunk program
    x, y = jnp.arange(23 * 3.0).reshape(23, 3), jnp.arange(23.0)
    before = sum(c for _, c in compile_profile().values())
    out = chunked_map(f, x, y, chunk=4)
    assert sum(c for _, c in compile_profile().values()) == before
    assert all(isinstance(a, jax.Array) for a in out)
    for a, b in zip(out, f(x, y), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # typed key arrays (jax.random.key) cannot go to NumPy: they take JAX's ops
    keys = jax.random.split(jax.random.key(0), 7)
    draws = chunked_map(jax.jit(jax.vmap(lambda k: jax.random.normal(k, (2,)))), keys, chunk=3)
    np.testing.assert_array_equal(
        np.asarray(draws), np.asarray(jax.vmap(lambda k: jax.random.normal(k, (2,)))(keys))
    )
