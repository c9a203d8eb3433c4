"""A small end-to-end run of the chapter 2 pipeline on synthetic motion capture.

Five demonstrations of a sweep-like arm gesture, each under its own smooth monotone
time warp, pace and tremor, are turned into torso / upper-arm / lower-arm plate
rotations (with a random heading of the subject); the pipeline recovers the joint
angles (eqs. 2.1-2.3), generalizes them (DTW + eq. 2.8 + low-pass filter) and, with
data removed, compares the interpolation and M-DTW approaches (section 2.5) over
several random draws.
This stands in for the thesis reproduction until the simulated Nao lands.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import geometry
from hrijax import soft_dtw as sd


def synthetic_gesture(key, n_demos: int = 5, n_steps: int = 120):
    """``(n_demos, n_steps, 4)`` true joint angles (rad) and the plates that produce them.

    Joint order: shoulder yaw, shoulder pitch, elbow yaw, elbow roll.
    Returns ``(angles, (R_torso, R_upper, R_lower))`` with rotations ``(n, T, 3, 3)``.
    """
    k_warp, k_amp, k_noise, k_torso = jax.random.split(key, 4)
    t = jnp.linspace(0.0, 1.0, n_steps)
    # smooth monotone warps t -> t^a with a per-demo exponent, plus a pace offset
    a = jax.random.uniform(k_warp, (n_demos, 1), minval=0.7, maxval=1.4)
    s = t[None, :] ** a
    amp = 1.0 + 0.08 * jax.random.normal(k_amp, (n_demos, 1))
    yaw = amp * 0.9 * jnp.sin(jnp.pi * s) - 0.2
    pitch = 0.4 * jnp.sin(2 * jnp.pi * s) + 0.3
    e_yaw = 0.6 * jnp.cos(jnp.pi * s)
    e_roll = -0.5 - 0.4 * jnp.sin(jnp.pi * s) ** 2
    angles = jnp.stack([yaw, pitch, e_yaw, e_roll], -1)
    tremor = 0.003 * jax.random.normal(k_noise, angles.shape)
    angles = angles + tremor
    zeros = jnp.zeros_like(yaw)
    heading = jax.random.uniform(k_torso, (n_demos, 1), minval=-np.pi, maxval=np.pi)
    R_torso = geometry.rotation_from_fixed_xyz(jnp.stack([zeros, zeros, heading + zeros], -1))
    R_shoulder = geometry.rotation_from_fixed_xyz(
        jnp.stack([zeros, angles[..., 1], angles[..., 0]], -1)
    )
    R_elbow = geometry.rotation_from_fixed_xyz(
        jnp.stack([angles[..., 3], zeros, angles[..., 2]], -1)
    )
    R_upper = R_torso @ R_shoulder
    R_lower = R_upper @ R_elbow
    return angles, (R_torso, R_upper, R_lower)


def run(seed: int = 0, draws: int = 10) -> dict:
    """Run the demo and print its results; returns them as a dict."""
    key = jax.random.PRNGKey(seed)
    k_demo, k_miss = jax.random.split(key)
    t0 = time.perf_counter()
    truth_angles, plates = synthetic_gesture(k_demo)
    angles = geometry.arm_joint_angles(*plates).stack()
    recon = float(jnp.abs(angles - truth_angles).max())
    print(f"joint angles from plates (eqs. 2.1-2.3): max error {recon:.2e} rad")

    res = sd.generalize(angles)
    names = ["shoulder_yaw", "shoulder_pitch", "elbow_yaw", "elbow_roll"]
    raw_spread = float(jnp.var(angles, axis=0).mean())
    aligned_spread = float(jnp.var(res.aligned, axis=0).mean())
    print(
        f"generalized 5 demos x {angles.shape[1]} steps x 4 joints; templates "
        f"{dict(zip(names, np.asarray(res.template_index).tolist(), strict=True))}"
    )
    print(f"variance across demos: raw {raw_spread:.2e} rad^2 -> aligned {aligned_spread:.2e}")

    truth = res.trajectory
    print(
        f"\nmissing data (gap 10 steps), DTW distance to the complete-data result, "
        f"rad, mean over {draws} draws:"
    )
    print(f"{'missing %':>10} {'interpolation':>14} {'M-DTW':>10}")
    remove = jax.vmap(jax.vmap(sd.remove_segments, (0, 0, None, None)), (0, None, None, None))

    def error(fn):
        return jax.jit(
            jax.vmap(
                lambda d: jax.vmap(lambda j: sd.dtw_distance(fn(d).trajectory[:, j], truth[:, j]))(
                    jnp.arange(4)
                ).sum()
            )
        )

    err_interp = error(sd.generalize_interpolated)
    err_mdtw = error(sd.generalize_mdtw)
    table = {}
    for frac in (0.2, 0.4, 0.6):
        keys = jax.random.split(jax.random.fold_in(k_miss, int(frac * 100)), draws * 5)
        demos = remove(keys.reshape(draws, 5, -1), angles, 10, frac)
        ei, em = float(err_interp(demos).mean()), float(err_mdtw(demos).mean())
        table[frac] = (ei, em)
        print(f"{frac * 100:>10.0f} {ei:>14.4f} {em:>10.4f}")
    print(f"\ntotal {time.perf_counter() - t0:.1f} s (including compilation)")
    return {"reconstruction_error": recon, "missing": table}
