"""MJX batched rollouts of the Nao vs C MuJoCo's threaded ``mujoco.rollout``.

Workload: B worlds x 500 physics steps of the 12-joint Nao upper body under the same
rate-limited servo setpoints. Run: ``python -m benchmarks.bench_mjx``.
"""

from __future__ import annotations

import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from hrijax.sim import load_nao, servo_setpoints, step_period
from hrijax.sim._mjx import mjx, mjx_promotion

SUBSTEPS = 20  # physics steps per 100 ms control period


def main(batches=(1, 64, 256), n_steps: int = 500):
    nao = load_nao("v5")
    m = nao.mj
    rng = np.random.default_rng(0)
    arm = nao.arm_indices("R")
    print(
        f"Nao v5 upper body (nq={m.nq}), {n_steps} steps, dt={m.opt.timestep}; "
        f"{jax.devices()[0].platform}, {os.cpu_count()} cpus"
    )

    @jax.jit
    def mjx_rollout(qpos0, setpoints):
        def one(q0, u):
            with mjx_promotion():
                d = mjx.make_data(nao.mjx).replace(qpos=q0, ctrl=q0)

                def period(dd, uu):
                    dd = step_period(nao, dd, uu)
                    return dd, dd.qpos

                return jax.lax.scan(period, d, u.reshape(-1, SUBSTEPS, u.shape[-1]))[1]

        return jax.vmap(one)(qpos0, setpoints)

    for B in batches:
        q0 = np.zeros((B, m.nq))
        targets = np.zeros((B, n_steps // SUBSTEPS, m.nu))
        targets[:, :, arm] = rng.uniform(
            nao.lower[arm] * 0.5, nao.upper[arm] * 0.5, size=(B, n_steps // SUBSTEPS, 5)
        )
        u = np.asarray(
            jax.vmap(lambda t, c: servo_setpoints(nao, t, c, SUBSTEPS))(
                jnp.asarray(targets, jnp.float32), jnp.asarray(q0, jnp.float32)
            )
        )
        args = (jnp.asarray(q0, jnp.float32), jnp.asarray(u, jnp.float32))
        t0 = time.perf_counter()
        jax.block_until_ready(mjx_rollout(*args))
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            out = jax.block_until_ready(mjx_rollout(*args))
            times.append(time.perf_counter() - t0)
        t_mjx = float(np.median(times))

        # C MuJoCo: the same setpoints through mujoco.rollout with 2 threads
        datas = [mujoco.MjData(m) for _ in range(2)]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.zeros((B, mujoco.mj_stateSize(m, spec)))
        d = mujoco.MjData(m)
        for b in range(B):
            d.qpos[:] = q0[b]
            mujoco.mj_getState(m, d, state0[b], spec)
        mj_rollout.rollout(m, datas, state0, u.astype(np.float64))  # warm-up
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            state, _ = mj_rollout.rollout(m, datas, state0, u.astype(np.float64))
            times.append(time.perf_counter() - t0)
        t_c = float(np.median(times))
        # agreement at the end of every period (MJX in float32 against C in float64)
        qpos_c = state[:, SUBSTEPS - 1 :: SUBSTEPS, 1 : 1 + m.nq]
        err = np.abs(np.asarray(out) - qpos_c).max()
        steps = B * n_steps
        print(
            f"batch {B:4d}: MJX {steps / t_mjx / 1e3:8.1f} k steps/s   C mujoco.rollout "
            f"(2 threads) {steps / t_c / 1e3:8.1f} k steps/s   C/MJX {t_mjx / t_c:5.1f}x   "
            f"max |dq| {err:.1e} rad   [MJX compile {compile_s:.1f} s]"
        )


if __name__ == "__main__":
    main()
