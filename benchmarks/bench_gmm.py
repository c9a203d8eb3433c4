"""GMM fitting: hrijax ``fit_gmm`` vs scikit-learn ``GaussianMixture`` and ``gmr``.

Workload (the issue's): K = 5 full-covariance components on 500 x 4 points; one fit,
and 100 data sets fitted in one vmapped call vs scikit-learn's Python loop. Both run
k-means initialization, at most 100 EM iterations and tol 1e-3 on the mean
log-likelihood. Run: ``python -m benchmarks.bench_gmm``; with
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` the 100 fits are also split
over the two cores (``hrijax.runner.sharding.sharded_map``).
"""

from __future__ import annotations

import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import report, time_call
from hrijax import gmm as G


def data_sets(n_sets, n=500, d=4, K=5, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_sets):
        centres = rng.normal(0, 3, (K, d))
        labels = rng.integers(0, K, n)
        out.append(centres[labels] + rng.normal(0, 1, (n, d)))
    return np.stack(out)


def main():
    from sklearn.mixture import GaussianMixture

    warnings.simplefilter("ignore")
    X = data_sets(100)
    K = 5
    x32 = jnp.asarray(X, jnp.float32)
    single = jax.jit(lambda k, x: G.fit_gmm(k, x, K, max_iter=100, tol=1e-3))
    many = jax.jit(jax.vmap(lambda k, x: G.fit_gmm(k, x, K, max_iter=100, tol=1e-3)))
    keys = jax.random.split(jax.random.PRNGKey(0), len(X))

    c1, t1 = time_call(single, keys[0], x32[0])
    t0 = time.perf_counter()
    for _ in range(10):
        GaussianMixture(K, random_state=0).fit(X[0])
    sk1 = (time.perf_counter() - t0) / 10
    report("GMM(5) one fit, 500 x 4", t1, sk1, "sklearn", c1, target=1.0)

    cm, tm = time_call(many, keys, x32, repeats=3)
    t0 = time.perf_counter()
    sk_ll = [GaussianMixture(K, random_state=i).fit(x).score(x) for i, x in enumerate(X)]
    skm = time.perf_counter() - t0
    report("GMM(5) 100 data sets", tm, skm, "sklearn loop", cm, target=20.0)
    if jax.device_count() > 1:
        from hrijax.runner.sharding import sharded_map

        fit = jax.vmap(lambda k, x: G.fit_gmm(k, x, K, max_iter=100, tol=1e-3))
        cs, ts = time_call(lambda k, x: sharded_map(fit, k, x), keys, x32, repeats=3)
        report(
            f"GMM(5) 100 data sets, {jax.device_count()} devices",
            ts,
            skm,
            "sklearn loop",
            cs,
            target=20.0,
        )
    g, info = many(keys, x32)
    ours_ll = np.asarray(jax.vmap(G.log_likelihood)(g, x32))
    print(
        f"  mean log-likelihood per sample: hrijax {ours_ll.mean():.4f}, sklearn "
        f"{np.mean(sk_ll):.4f}; median EM iterations {np.median(np.asarray(info.n_iter)):.0f}"
    )
    try:
        from gmr import GMM as PeerGMM
    except ImportError:
        return
    t0 = time.perf_counter()
    for i in range(5):
        PeerGMM(K, random_state=np.random.RandomState(i)).from_samples(X[i])
    tg = (time.perf_counter() - t0) / 5
    report("GMM(5) one fit vs gmr.from_samples", t1, tg, "gmr", c1)


if __name__ == "__main__":
    main()
