"""Splitting a batch (private): over devices, the one ``shard_map`` helper behind
``pairwise_dtw(devices=...)``, the LASA folds and
:func:`hrijax.runner.sharding.device_map`; into fixed-size chunks, behind
:func:`hrijax.runner.sharding.chunked_map`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import AxisType, Mesh
from jax.sharding import PartitionSpec as P


def check_devices(devices):
    """A public ``devices=`` argument -> a tuple of two or more devices, or ``None``
    (run on the default device: ``None``, or a single device)."""
    if devices is None:
        return None
    devices = tuple(devices)
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise ValueError(f"devices must be a sequence of jax devices, got {devices!r}")
    return devices if len(devices) > 1 else None


def split_over(devices, fn, *args):
    """``fn(*args)`` for a batch function (leading axis in, leading axis out, a pytree
    of arrays) with the batch split evenly over ``devices`` (each runs ``fn`` on its
    share). Traceable. The batch is padded by repeating its last row to a multiple of
    the device count, and the padding is dropped again.
    """
    k = len(devices)
    n = jax.tree.leaves(args)[0].shape[0]
    args = _pad_rows(args, -n % k)
    mesh = Mesh(np.array(devices), ("batch",), axis_types=(AxisType.Auto,))
    split = jax.shard_map(fn, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"), check_vma=False)
    return jax.tree.map(lambda a: a[:n], split(*args))


def map_split(fn, *args, batch_size=None, devices=None):
    """``lax.map(fn, args, batch_size=batch_size)`` with the leading axis split evenly
    across ``devices`` (default: every local device), each device mapping over its
    share by :func:`padded_map` (one compiled copy of ``fn``; the chapter 2
    sensitivity's 10 problems a device in batches of 4 compiled in 5.2-5.8 s with
    ``lax.map``'s second copy for the remainder, 2.5-2.9 s padded): the numbers of one
    device's ``lax.map``. Traceable; ``fn`` maps one element (a pytree slice of
    ``args``) to a pytree. Unvalidated: see ``device_map``."""
    devices = list(jax.local_devices() if devices is None else devices)

    def local(*xs):
        return padded_map(lambda a: fn(*a), xs, batch_size)

    if len(devices) == 1 or jax.tree.leaves(args)[0].shape[0] == 1:
        return local(*args)
    return split_over(devices, local, *args)


def padded_map(fn, xs, batch_size=None):
    """``lax.map(fn, xs, batch_size=batch_size)`` with one compiled copy of ``fn``:
    ``xs``' leading axis, when longer than ``batch_size`` but not a multiple of it, is
    padded (its last row repeated) to the next multiple and the padding dropped again;
    ``lax.map`` alone runs the remainder through a second copy batched at its size."""
    n = jax.tree.leaves(xs)[0].shape[0]
    pad = -n % batch_size if batch_size and n > batch_size else 0
    out = jax.lax.map(fn, _pad_rows(xs, pad), batch_size=batch_size)
    return jax.tree.map(lambda a: a[:n], out) if pad else out


def _pad_rows(args, pad: int):
    """Every leaf of ``args`` with its last row repeated ``pad`` more times (NumPy
    leaves by NumPy, the rest by JAX)."""
    if not pad:
        return args

    def pad_leaf(a):
        xp = np if isinstance(a, np.ndarray) else jnp
        return xp.concatenate([a, xp.repeat(a[-1:], pad, axis=0)])

    return jax.tree.map(pad_leaf, args)


def _on_host(a):
    """A leaf as a NumPy array, so that slicing, padding and joining it compile nothing
    (each eager JAX slice, pad or concatenation compiles a program of its own per
    shape and index: a chunked sampler's glue compiled 20 of them, ~25 ms each); key
    arrays of ``jax.random.key`` stay JAX arrays. Back on the device by
    ``jax.device_put``, which compiles nothing (``jnp.asarray`` of a NumPy array compiles
    a small program per shape)."""
    if isinstance(a, jax.Array) and jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
        return a
    return np.asarray(a)


def _join(parts, n: int, device=None):
    """Chunks' outputs (one leaf each) joined along the leading axis and trimmed to
    ``n`` rows, on the host where the leaves allow it; a JAX array either way, on
    ``device`` (None: the default device) when joined on the host."""
    host = [_on_host(p) for p in parts]
    if all(isinstance(h, np.ndarray) for h in host):
        return jax.device_put(np.concatenate(host)[:n], device)
    return jnp.concatenate(parts)[:n]


def _committed_device(args):
    """The one device that the JAX arrays among ``args`` are committed to (by
    ``jax.device_put(x, device)`` or as a program's output there), else None: the
    chunks then go to the default device, as uncommitted arrays do."""
    devices = {
        d
        for a in jax.tree.leaves(args)
        if isinstance(a, jax.Array) and a.committed
        for d in a.devices()
    }
    return devices.pop() if len(devices) == 1 else None


def in_chunks(fn, size: int, *args):
    """``fn(*args)`` for a batch function (leading axis in, leading axis out), called
    on consecutive chunks of ``size`` rows (the last padded by repeating its last row,
    the padding dropped again) and concatenated: every batch size runs through the
    programs compiled for one chunk shape. Not traceable (a Python loop of calls).
    The slicing, padding and joining run on the host (NumPy: exact copies, no compiles);
    ``fn`` gets JAX arrays, on the device the inputs are committed to where they all
    are on one (else the default device), and the joined outputs are put there too."""
    n = jax.tree.leaves(args)[0].shape[0]
    device = _committed_device(args)
    args = _pad_rows(jax.tree.map(_on_host, args), -n % size)
    parts = [
        fn(*jax.tree.map(lambda a, i=i: jax.device_put(a[i : i + size], device), args))
        for i in range(0, n, size)
    ]
    return jax.tree.map(lambda *p: _join(p, n, device), *parts)
