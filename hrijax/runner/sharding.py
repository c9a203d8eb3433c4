"""Sweeps split over this process's ``jax.local_devices()`` (GPUs or CPU host devices).

``sharded_map(fn, *args)`` runs a batched function with the leading (sweep) axis of
its arguments laid out across all devices via ``jax.sharding``; XLA partitions the
computation, so each device works on its share of cells. On one device it is plain
``jit``. ``device_map(fn, *args)`` is ``lax.map`` with the same split: each device
maps over its share in small sequential batches (``shard_map``), for problems whose
working set should stay in cache. On a CPU, ``jax.config.update("jax_num_cpu_devices",
N)`` before the first computation (or
``XLA_FLAGS=--xla_force_host_platform_device_count=N``) makes N host devices, each run
by its own thread: ``hrijax reproduce`` makes one per core.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from hrijax._parallel import in_chunks, map_split

__all__ = ["chunked_map", "device_map", "sharded_map"]


def _devices_and_batch(name: str, args, devices):
    """``(devices as a list, the common leading size of args)``, validated."""
    devices = list(jax.local_devices() if devices is None else devices)
    leaves = jax.tree.leaves(args)
    if not leaves:
        raise ValueError(f"{name} needs at least one array argument")
    n = leaves[0].shape[0]
    if any(leaf.shape[0] != n for leaf in leaves):
        raise ValueError(f"every argument of {name} needs the same leading (batch) size")
    return devices, n


def sharded_map(fn, *args, devices=None, broadcast=()):
    """``jit(fn)(*args, *broadcast)`` with every arg's leading axis sharded across
    ``devices`` (default: this process's local devices; across processes the results
    store deals out the cells, :mod:`hrijax.runner.distributed`).

    ``fn`` must treat the leading axis of ``args`` as a batch (e.g. a ``jax.vmap``-ed
    function) and return arrays with that leading axis. The batch is padded (by
    repeating its last element) to a multiple of the device count and the padding is
    dropped again. ``broadcast``: pytrees every device gets whole (not batched), e.g.
    a model passed as an argument so that one compiled ``fn`` serves several models.
    """
    devices, n = _devices_and_batch("sharded_map", args, devices)
    k = len(devices)
    if k == 1:
        return jax.jit(fn)(*args, *broadcast)
    pad = -n % k

    def padded(a):
        a = jnp.asarray(a)
        return jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]) if pad else a

    mesh = jax.sharding.Mesh(np.array(devices), ("sweep",))
    spec = NamedSharding(mesh, P("sweep"))
    args = jax.tree.map(lambda a: jax.device_put(padded(a), spec), args)
    whole = jax.tree.map(lambda a: jax.device_put(a, NamedSharding(mesh, P())), broadcast)
    out = jax.jit(fn)(*args, *whole)
    return jax.tree.map(lambda a: a[:n], out)


def device_map(fn, *args, batch_size: int | None = None, devices=None):
    """``lax.map(fn, args, batch_size=batch_size)`` with the leading axis split evenly
    across ``devices`` (default: every local device).

    Traceable (call it under ``jit``): each device runs ``lax.map`` over its share, so
    the numbers are those of one device's ``lax.map``; the leading axis is padded (by
    repeating its last element) to a multiple of the device count, each share to a
    multiple of ``batch_size`` (one compiled copy of ``fn``, not a second for the
    remainder), and the padding is dropped again. ``fn`` maps one element (a pytree
    slice of ``args``) to a pytree.
    """
    devices, _ = _devices_and_batch("device_map", args, devices)
    return map_split(fn, *args, batch_size=batch_size, devices=devices)


def chunked_map(fn, *args, chunk: int):
    """``fn(*args)`` for a batch function (leading axis in, leading axis out), called on
    chunks of ``chunk`` rows (the last padded by repeating its last row and trimmed):
    one compile for every batch size, where a call on the whole batch compiles once
    per size. ``fn`` is called eagerly, once per chunk (jit it, or let the jitted
    functions inside it compile). Inputs committed to one device (``jax.device_put(x,
    device)``) keep it: the chunks and the result go there; else the default device."""
    if not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
    _devices_and_batch("chunked_map", args, [])
    return in_chunks(fn, int(chunk), *args)
