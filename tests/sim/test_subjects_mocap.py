"""Simulated subjects and motion capture."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax.geometry import arm_joint_angles
from hrijax.sim.mocap import MocapNoise, capture_plate, small_rotation
from hrijax.sim.subjects import (
    GESTURES,
    default_gesture_subjects,
    perform_gesture,
    random_gesture_subjects,
)


def subject(i=0):
    return jax.tree.map(lambda a: a[i], default_gesture_subjects())


@pytest.mark.parametrize("gesture", sorted(GESTURES))
def test_plates_give_back_the_true_angles(gesture):
    trial = perform_gesture(jax.random.PRNGKey(0), subject(1), gesture, n_steps=80)
    angles = arm_joint_angles(*trial.rotations[:3]).stack()
    np.testing.assert_allclose(
        np.asarray(angles), np.asarray(trial.angles[:, [0, 1, 3, 4]]), atol=1e-5
    )


def test_deterministic_per_key_and_varies_between_keys():
    a = perform_gesture(jax.random.PRNGKey(3), subject(), "sweep")
    b = perform_gesture(jax.random.PRNGKey(3), subject(), "sweep")
    c = perform_gesture(jax.random.PRNGKey(4), subject(), "sweep")
    np.testing.assert_array_equal(a.angles, b.angles)
    assert float(jnp.abs(a.angles - c.angles).max()) > 0.01


def test_subjects_differ_and_vmap():
    subs = random_gesture_subjects(jax.random.PRNGKey(0), 6)
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    f = jax.jit(
        jax.vmap(
            jax.vmap(lambda k, s: perform_gesture(k, s, "knock", 50).positions, (0, None)),
            (None, 0),
        )
    )
    out = f(keys, subs)
    assert out.shape == (6, 4, 4, 50, 3)
    # forearm lengths differ -> wrist-to-lower-plate distances differ between subjects
    d = jnp.linalg.norm(out[:, 0, 3] - out[:, 0, 2], axis=-1).mean(-1)
    assert float(d.max() - d.min()) > 0.005


def test_capture_noise_levels_and_dropouts():
    T = 4000
    R = jnp.broadcast_to(jnp.eye(3), (T, 3, 3))
    p = jnp.zeros((T, 3))
    noise = MocapNoise(
        position_std=1e-3, angle_std=np.deg2rad(0.5), dropout_fraction=0.1, dropout_length=8
    )
    track = capture_plate(jax.random.PRNGKey(0), R, p, noise)
    lost = np.isnan(np.asarray(track.position)).any(1)
    assert lost.sum() == 400 and np.isnan(np.asarray(track.rotation)[lost]).all()
    pos = np.asarray(track.position)[~lost]
    assert pos.std() == pytest.approx(1e-3, rel=0.05)
    rot = np.asarray(track.rotation)[~lost]
    np.testing.assert_allclose(
        np.einsum("tji,tjk->tik", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5
    )
    angle = np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1) / 2, -1, 1))
    # |w| of a 3-D Gaussian with per-axis std s has mean s * sqrt(8 / pi)
    assert angle.mean() == pytest.approx(np.deg2rad(0.5) * np.sqrt(8 / np.pi), rel=0.05)
    # dropped frames become NaN angles with allow_missing, ready for pchip_fill
    ang = arm_joint_angles(track.rotation, track.rotation, track.rotation, allow_missing=True)
    assert np.isnan(np.asarray(ang.stack())[lost]).all()


def test_pipeline_recovers_angles_within_the_noise():
    trial = perform_gesture(jax.random.PRNGKey(0), subject(), "letter_N", n_steps=100)
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    tracks = [capture_plate(keys[i], trial.rotations[i], trial.positions[i]) for i in range(3)]
    angles = arm_joint_angles(*(t.rotation for t in tracks)).stack()
    err = np.asarray(angles - trial.angles[:, [0, 1, 3, 4]])
    assert np.abs(err).max() < np.deg2rad(5)  # ~6 sigma of two 0.5 deg plates
    assert err.std() < np.deg2rad(1.2)


def test_small_rotation_matches_scipy():
    from scipy.spatial.transform import Rotation

    w = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(
        np.asarray(small_rotation(jnp.asarray(w))), Rotation.from_rotvec(w).as_matrix(), atol=1e-5
    )


def test_bad_inputs():
    with pytest.raises(ValueError, match="gesture must be one of"):
        perform_gesture(jax.random.PRNGKey(0), subject(), "wave")
    with pytest.raises(ValueError, match="rotation must be"):
        capture_plate(jax.random.PRNGKey(0), jnp.zeros((5, 3)), jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match="noise.position_std"):
        capture_plate(
            jax.random.PRNGKey(0),
            jnp.zeros((5, 3, 3)),
            jnp.zeros((5, 3)),
            MocapNoise(position_std=-1.0),
        )


def test_keyframe_path_reads_only_the_first_n_keys():
    from hrijax.sim.subjects._motion import keyframe_path

    keys = jnp.asarray(np.random.default_rng(0).normal(size=(4, 3)), jnp.float32)
    padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], 3, axis=0)])
    s = jnp.linspace(0.0, 1.0, 50)
    np.testing.assert_array_equal(keyframe_path(padded, s, 4), keyframe_path(keys, s))
    traced = jax.jit(keyframe_path)(padded, s, jnp.int32(4))
    np.testing.assert_allclose(traced, keyframe_path(keys, s), atol=1e-6)


def test_padded_grid_interp_and_gesture_are_prefixes_of_the_short_ones():
    """A demo of ``n`` samples padded to ``size`` (``length`` traced): its first ``n``
    samples are the unpadded demo's (the grid and the interpolation bit for bit, the
    random draws prefixes of the longer draws)."""
    from hrijax.sim.subjects._motion import interp_prefix, unit_grid
    from hrijax.sim.subjects.gestures import padded_keyframes, perform_keyframes

    grid = jax.jit(unit_grid, static_argnums=0)
    for n in (2, 3, 30, 101, 250):
        padded = np.asarray(grid(256 if n <= 256 else 512, n))
        np.testing.assert_array_equal(padded[:n], np.asarray(jnp.linspace(0.0, 1.0, n)))
        assert np.all(np.diff(padded) > 0)  # the padding continues past 1
    rng = np.random.default_rng(0)
    xp = jnp.asarray(np.sort(rng.uniform(size=40)), jnp.float32).at[0].set(0.0)
    fp = jnp.asarray(rng.normal(size=40), jnp.float32)
    for n in (2, 17, 40):
        x = jnp.concatenate([xp[:n], jnp.linspace(0.0, float(xp[n - 1]), 33)])
        np.testing.assert_array_equal(
            jax.jit(interp_prefix)(x, xp, fp, n), jnp.interp(x, xp[:n], fp[:n])
        )
    keys, n_keys = padded_keyframes("knock")
    play = jax.jit(perform_keyframes, static_argnums=4)
    for n in (24, 61):
        short = perform_gesture(jax.random.PRNGKey(5), subject(2), "knock", n)
        long = play(jax.random.PRNGKey(5), subject(2), keys, n_keys, 64, n)
        assert long.angles.shape == (64, 5)
        np.testing.assert_allclose(long.angles[:n], short.angles, atol=1e-6)
        np.testing.assert_allclose(long.positions[:, :n], short.positions, atol=1e-6)
