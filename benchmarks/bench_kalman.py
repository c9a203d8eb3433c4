"""Kalman filtering of 10^4 trials x 100 steps: hrijax vs filterpy (and dynamax).

The constant-acceleration model (dt 1, q 1 mm^2/step^4, R 70 mm^2) on random
lift-like height series in mm. filterpy runs its Python loop on a subset and is
extrapolated per step; dynamax's ``lgssm_filter`` is vmapped like ours, when
installed. Also times the chapter 4 phi sweep (64 phi x 5 subjects x 10 trials,
closed loop with the MJX arm) in one jitted call. Run:
``python -m benchmarks.bench_kalman`` (``--no-sweep`` skips the sweep).
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import report, time_call
from hrijax import kalman as K


def series(n_trials, n_steps=100, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(np.cumsum(rng.normal(0, 0.5, (n_trials, n_steps)), 1), 1) + rng.normal(
        0, 8, (n_trials, n_steps)
    )


def main(sweep=True):
    n, T = 10_000, 100
    z = series(n, T)
    model = K.constant_acceleration_model(1.0, 1.0, 70.0)
    ours = jax.jit(lambda zz: K.kf_filter_batch(model, zz, missing=False).means)
    vmapped = jax.jit(jax.vmap(lambda zz: K.kf_filter(model, zz).means))
    zj = jnp.asarray(z, jnp.float32)
    c, t_ours = time_call(ours, zj, repeats=5)

    from filterpy.kalman import KalmanFilter

    m = 50
    t0 = time.perf_counter()
    fp_means = []
    for zz in z[:m]:
        kf = KalmanFilter(3, 1)
        kf.F, kf.H, kf.Q, kf.R = (np.asarray(a, float) for a in model)
        s0 = K.kf_init(model, zz[0])
        kf.x, kf.P = np.asarray(s0.mean, float)[:, None], np.asarray(s0.cov, float)
        out = []
        for v in zz:
            kf.update(v)
            out.append(kf.x[:, 0].copy())
            kf.predict()
        fp_means.append(out)
    t_fp = (time.perf_counter() - t0) / (m * T) * (n * T)
    print(f"filterpy: {1e6 * t_fp / (n * T):.1f} us per step (loop over {m} trials, extrapolated)")
    diff = np.abs(np.asarray(ours(zj))[:m] - np.array(fp_means)).max()
    print(f"max |hrijax (float32) - filterpy (float64)| filtered state: {diff:.2e} mm")
    report("KF 10^4 trials x 100 steps", t_ours, t_fp, "filterpy", c, target=100.0)
    cv, t_vm = time_call(vmapped, zj, repeats=5)
    print(f"  (vmap(kf_filter) instead of kf_filter_batch: {1e3 * t_vm:.1f} ms)")
    try:
        from dynamax.linear_gaussian_ssm import lgssm_filter
        from dynamax.linear_gaussian_ssm.inference import (
            ParamsLGSSM,
            ParamsLGSSMDynamics,
            ParamsLGSSMEmissions,
            ParamsLGSSMInitial,
        )
    except ImportError:
        print("dynamax not installed: skipped")
    else:
        s0 = K.kf_init(model, 0.0)

        # dynamax's initial distribution is for step 0 before its observation, as ours
        def dyn(zz):
            params = ParamsLGSSM(
                initial=ParamsLGSSMInitial(mean=s0.mean.at[0].set(zz[0]), cov=s0.cov),
                dynamics=ParamsLGSSMDynamics(
                    weights=model.F, bias=jnp.zeros(3), input_weights=jnp.zeros((3, 0)), cov=model.Q
                ),
                emissions=ParamsLGSSMEmissions(
                    weights=model.H, bias=jnp.zeros(1), input_weights=jnp.zeros((1, 0)), cov=model.R
                ),
            )
            return lgssm_filter(params, zz[:, None]).filtered_means

        try:
            dyn_j = jax.jit(jax.vmap(dyn))
            cd, t_dyn = time_call(dyn_j, zj, repeats=5)
            dd = np.abs(np.asarray(dyn_j(zj)) - np.asarray(ours(zj))).max()
            report("KF 10^4 x 100 vs dynamax lgssm_filter", t_ours, t_dyn, "dynamax", c, target=1.0)
            print(f"  max |hrijax - dynamax| {dd:.2e} mm (dynamax compile {cd:.1f} s)")
        except Exception as err:  # dynamax's API moves between releases
            print(f"dynamax failed: {type(err).__name__}: {err}")
    if sweep:
        phi_sweep()


def phi_sweep():
    from hrijax import control as C
    from hrijax.sim import load_nao
    from hrijax.tasks import table_lift as task

    config = task.Config()
    n_trials = 10
    q_table = C.guided_q_learning(jax.random.PRNGKey(0), C.TableLiftEnv(), 200).q
    arm = task.lift_arm(load_nao("v5", chains=("right",)))
    trials = task.sample(jax.random.PRNGKey(1), config, 5, n_trials, subjects="default")
    phis = jnp.linspace(0.05, 1.0, 64)
    f = jax.jit(
        jax.vmap(
            lambda ph: (
                task.evaluate(
                    trials, q_table, task.LiftParams(ph, config.q, config.r), arm=arm
                ).rmse
            )
        )
    )
    t0 = time.perf_counter()
    compiled = f.lower(phis).compile()
    tc = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(phis))
    tr = time.perf_counter() - t0
    verdict = "met" if tr + tc <= 60 else "SHORT"
    print(
        f"phi sweep 64 phi x 5 subjects x {n_trials} trials (MJX arm, {config.n_steps} "
        f"periods): run {tr:.1f} s + compile {tc:.1f} s (target 60 s: {verdict})"
    )


if __name__ == "__main__":
    main(sweep="--no-sweep" not in sys.argv)
