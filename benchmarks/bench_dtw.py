"""DTW family: hrijax vs dtaidistance and tslearn on one workload, in one process.

Workload (issue 2): 20 demonstrations x 200 steps x 4 joints; all 190 pairs; the
barycenters on these smooth series and on random walks of the same size.
Run: ``python -m benchmarks.bench_dtw`` (needs the ``bench`` extra). The soft-DTW
rows that go through the barycenter's kernel (value+grad, the barycenters) run its C
version where it is built; ``HRIJAX_NATIVE=0 python -m benchmarks.bench_dtw`` times
the XLA one. The C shares a call's pairs over XLA's intra-op pool (a thread a core);
the "one thread" rows cap it at the calling thread (``HRIJAX_NATIVE_THREADS=1``), as
tslearn's barycenter runs on one core.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import native_threads, report, time_call
from hrijax import soft_dtw as sd


def main(n_series: int = 20, T: int = 200, d: int = 4, gamma: float = 0.1):
    # one CPU host device per core (the peers use every core); single-device rows run
    # on the first, the "split" row shares the pairs out. Must precede any JAX work.
    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except RuntimeError:  # JAX already started in this process: keep its devices
        pass
    from dtaidistance import dtw_ndim
    from tslearn.barycenters import softdtw_barycenter
    from tslearn.metrics import SoftDTW, cdist_soft_dtw
    from tslearn.metrics.softdtw_variants import SquaredEuclidean

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, T)
    X = np.stack(
        [
            np.stack([np.sin((k + 1) * np.pi * t ** rng.uniform(0.7, 1.4)) for k in range(d)], -1)
            for _ in range(n_series)
        ]
    )
    X += rng.normal(scale=0.01, size=X.shape)
    X64 = X.astype(np.float64)
    X32 = jnp.asarray(X, jnp.float32)
    from hrijax import _native

    kernel = "C (hrijax._native)" if _native.available() else "XLA"
    print(
        f"workload: {n_series} series x {T} steps x {d} dims; {jax.devices()[0].platform}, "
        f"{os.cpu_count()} cpus, float32 for hrijax; the barycenter's soft-DTW kernel: "
        f"{kernel} (HRIJAX_NATIVE=0 runs the XLA one)"
    )
    ratios = {}

    # --- all-pairs DTW (eq. 2.7, L2 local cost on both sides)
    first, ours = time_call(sd.pairwise_dtw, X32)

    def dtai():
        return dtw_ndim.distance_matrix_fast(X64, parallel=True, inner_dist="euclidean")

    _, peer = time_call(dtai)
    ref = dtai()
    P = np.asarray(sd.pairwise_dtw(X32))
    iu = np.triu_indices(n_series, 1)
    err = np.abs(P[iu] - ref[iu]).max() / np.abs(ref[iu]).max()
    ratios["pairwise_dtw"] = report(
        "all-pairs DTW (190 pairs)", ours, peer, "dtaidistance", first, target=2.0
    )
    with native_threads(1):
        first_1, ours_1 = time_call(sd.pairwise_dtw, X32)
    report("  ... the C on one thread", ours_1, peer, "dtaidistance", first_1)
    print(f"{'':<36} max relative difference {err:.1e}")
    devices = jax.devices()
    if len(devices) > 1:
        first, split = time_call(lambda xs: sd.pairwise_dtw(xs, devices=devices), X32)
        same = np.abs(np.asarray(sd.pairwise_dtw(X32, devices=devices)) - P).max()
        ratios["pairwise_dtw_split"] = report(
            f"all-pairs DTW, {len(devices)} host devices", split, peer, "dtaidistance", first,
            target=2.0,
        )  # fmt: skip
        print(f"{'':<36} max difference to one device {same:.1e}")

    # --- all-pairs soft-DTW value and gradient. tslearn's gradient is that of the first
    # series of each pair (``D.jacobian_product``), so ours is too (the barycenter's
    # kernel); the row after it adds the gradient of the second series as well
    iu_, ju_ = (jnp.asarray(a) for a in iu)

    from hrijax.soft_dtw._windowed import soft_dtw_to_data
    from hrijax.soft_dtw.soft import batched_soft_dtw

    full = jnp.full((len(iu[0]),), T)
    g32, no_band = jnp.asarray(gamma, jnp.float32), jnp.asarray(2 * T)

    def pair_values(a, b):
        return batched_soft_dtw(a, b, g32, full, full, no_band)

    @jax.jit
    def sdtw_first(xs):
        a, b = xs[iu_], xs[ju_]
        vals, vjp = jax.vjp(lambda a: soft_dtw_to_data(a, b, g32, no_band), a)
        return vals, vjp(jnp.ones_like(vals))

    @jax.jit
    def sdtw_both(xs):
        # pairs are independent: the gradient of the sum is every pair's gradient
        a, b = xs[iu_], xs[ju_]
        vals, vjp = jax.vjp(pair_values, a, b)
        return vals, vjp(jnp.ones_like(vals))

    def tslearn_value_and_grad():
        vals = cdist_soft_dtw(X64, gamma=gamma)
        grads = []
        for i, j in zip(*iu, strict=True):
            D = SquaredEuclidean(X64[i], X64[j])
            s = SoftDTW(D, gamma=gamma)
            s.compute()
            grads.append(D.jacobian_product(s.grad()))
        return vals, np.stack(grads)

    # the peers too are timed after a first call (numba compiles tslearn's kernels
    # then: about 10 s against 3.5 s on this one), median of repeats
    peer_first, peer = time_call(tslearn_value_and_grad, repeats=3)
    print(f"{'':<36} (tslearn's first call {peer_first:.1f} s: numba compiles)")
    first, ours = time_call(sdtw_first, X32)
    ratios["soft_dtw_value_grad"] = report(
        "all-pairs soft-DTW value+grad", ours, peer, "tslearn", first, target=10.0
    )
    ref_vals, ref_grads = tslearn_value_and_grad()
    vals, (grads,) = sdtw_first(X32)
    v_err = np.abs(np.asarray(vals) - ref_vals[iu]).max() / np.abs(ref_vals[iu]).max()
    g_err = np.abs(np.asarray(grads) - ref_grads).max() / np.abs(ref_grads).max()
    print(f"{'':<36} max relative difference: values {v_err:.1e}, gradients {g_err:.1e}")
    first_b, ours_b = time_call(sdtw_both, X32)
    report("  ... gradients of both series", ours_b, peer, "tslearn", first_b)
    _, peer_value = time_call(lambda: cdist_soft_dtw(X64, gamma=gamma), repeats=5)
    first_v, ours_v = time_call(
        jax.jit(lambda xs: soft_dtw_to_data(xs[iu_], xs[ju_], g32, no_band)), X32
    )
    ratios["soft_dtw_value"] = report(
        "all-pairs soft-DTW value only", ours_v, peer_value, "tslearn", first_v
    )

    # --- soft-DTW barycenter, 30 iterations, from the mean: the smooth series above and
    # random walks of the same size (L-BFGS's line search works harder on rough data)
    walks = np.cumsum(rng.normal(scale=0.1, size=X.shape), axis=1)
    for label, data in (("smooth", X64), ("random walk", walks)):
        init = data.mean(0)
        _, peer = time_call(
            lambda data=data, init=init: softdtw_barycenter(
                data, gamma=gamma, init=init, max_iter=30
            ),
            repeats=3,
        )
        key = "soft_dtw_barycenter" + ("" if label == "smooth" else "_random_walk")
        for split in (None, devices) if len(devices) > 1 else (None,):

            def ours_fn(xs, init=init, split=split):
                return sd.soft_dtw_barycenter(
                    xs, gamma, init=jnp.asarray(init, jnp.float32), n_iter=30, devices=split
                ).barycenter

            xs32 = jnp.asarray(data, jnp.float32)
            first, ours = time_call(ours_fn, xs32, repeats=3)
            where = "" if split is None else f", {len(devices)} host devices"
            ratios[key + ("" if split is None else "_split")] = report(
                f"soft-DTW barycenter, {label}{where}", ours, peer, "tslearn", first, target=10.0
            )
            if split is None:  # tslearn runs on one core: the same on one thread
                with native_threads(1):
                    first_1, ours_1 = time_call(ours_fn, xs32, repeats=3)
                report("  ... the C on one thread", ours_1, peer, "tslearn", first_1)
    return ratios


if __name__ == "__main__":
    main()
