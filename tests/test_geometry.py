"""hrijax.geometry against scipy.spatial.transform and known transforms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hrijax import geometry as geo


def random_rotations(rng, n):
    return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()


def test_fixed_xyz_matches_scipy_extrinsic(x64, rng):
    R = random_rotations(rng, 200)
    ours = np.asarray(geo.fixed_xyz_angles(R))
    ref = Rotation.from_matrix(R).as_euler("xyz")  # extrinsic x, y, z: [gamma, beta, alpha]
    np.testing.assert_allclose(ours, ref, atol=1e-10)


def test_fixed_xyz_roundtrip(x64, rng):
    R = random_rotations(rng, 50)
    back = geo.rotation_from_fixed_xyz(geo.fixed_xyz_angles(R))
    np.testing.assert_allclose(np.asarray(back), R, atol=1e-10)


@pytest.mark.parametrize("beta", [np.pi / 2, -np.pi / 2])
def test_fixed_xyz_gimbal_branches(x64, beta):
    # With alpha = 0 the decomposition is unique up to the gimbal: R = Ry(beta) Rx(gamma).
    for gamma in (-2.0, -0.3, 0.0, 0.7, 2.5):
        R = Rotation.from_euler("xyz", [gamma, beta, 0.0]).as_matrix()
        g, b, a = np.asarray(geo.fixed_xyz_angles(R))
        assert b == pytest.approx(beta)
        assert a == 0.0
        # the thesis' branches: gamma = +-atan2(r12, r22)
        expect = np.sign(beta) * np.arctan2(R[0, 1], R[1, 1])
        assert g == pytest.approx(expect, abs=1e-9)
        np.testing.assert_allclose(
            np.asarray(geo.rotation_from_fixed_xyz(jnp.array([g, b, a]))), R, atol=1e-9
        )


def test_fixed_xyz_gimbal_matches_scipy_rotation(x64):
    # scipy warns and picks another split of the same rotation; the matrices agree.
    R = Rotation.from_euler("xyz", [0.4, np.pi / 2, 0.9]).as_matrix()
    ours = geo.rotation_from_fixed_xyz(geo.fixed_xyz_angles(R))
    np.testing.assert_allclose(np.asarray(ours), R, atol=1e-9)


def test_relative_rotation_matches_scipy(x64, rng):
    Rp, Rc = random_rotations(rng, 20), random_rotations(rng, 20)
    ours = np.asarray(geo.relative_rotation(Rp, Rc))
    ref = (Rotation.from_matrix(Rp).inv() * Rotation.from_matrix(Rc)).as_matrix()
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    # a child rigidly attached to the parent has a constant relative rotation
    offset = random_rotations(rng, 1)[0]
    rel = np.asarray(geo.relative_rotation(Rp, Rp @ offset))
    np.testing.assert_allclose(rel, np.broadcast_to(offset, rel.shape), atol=1e-12)


def test_arm_joint_angles_recovers_generated_angles(x64, rng):
    # Build plates from known joint angles: upper = torso * Rz(yaw) Ry(pitch),
    # lower = upper * Rz(elbow_yaw) Rx(elbow_roll).
    T = 30
    sy, sp = rng.uniform(-1.2, 1.2, T), rng.uniform(-1.2, 1.2, T)
    ey, er = rng.uniform(-1.2, 1.2, T), rng.uniform(-1.2, 1.2, T)
    torso = random_rotations(rng, T)
    upper = torso @ Rotation.from_euler("xyz", np.stack([0 * sy, sp, sy], -1)).as_matrix()
    lower = upper @ Rotation.from_euler("xyz", np.stack([er, 0 * ey, ey], -1)).as_matrix()
    angles = geo.arm_joint_angles(torso, upper, lower)
    np.testing.assert_allclose(
        np.asarray(angles.stack()), np.stack([sy, sp, ey, er], -1), atol=1e-9
    )


def test_frames_roundtrip_and_eq_3_2(x64, rng):
    R = random_rotations(rng, 1)[0]
    origin = rng.normal(size=3)
    p = rng.normal(size=(25, 3))
    local = geo.to_frame(p, R, origin)
    np.testing.assert_allclose(np.asarray(local), (p - origin) @ R, atol=1e-12)
    np.testing.assert_allclose(np.asarray(geo.from_frame(local, R, origin)), p, atol=1e-12)


def test_fit_homogeneous_recovers_affine(x64, rng):
    M = np.diag([1.02, 0.97, 1.0]) @ random_rotations(rng, 1)[0]
    t = np.array([0.05, -0.1, 0.2])
    A = rng.uniform(-0.3, 0.3, size=(60, 3))
    B = A @ M + t
    H = geo.fit_homogeneous(A, B)
    np.testing.assert_allclose(np.asarray(H[:3, :3]), M, atol=1e-10)
    np.testing.assert_allclose(np.asarray(H[3, :3]), t, atol=1e-10)
    np.testing.assert_allclose(np.asarray(geo.apply_homogeneous(H, A)), B, atol=1e-10)
    # matches scipy's least squares on noisy data
    from scipy.linalg import lstsq

    Bn = B + rng.normal(scale=1e-3, size=B.shape)
    Ah = np.c_[A, np.ones(len(A))]
    ref = lstsq(Ah, np.c_[Bn, np.ones(len(A))])[0]
    np.testing.assert_allclose(np.asarray(geo.fit_homogeneous(A, Bn)), ref, atol=1e-10)


def test_mirror_twice_is_identity(rng):
    p = rng.normal(size=(10, 3)).astype(np.float32)
    m = geo.mirror(p, axis=1)
    np.testing.assert_array_equal(np.asarray(m[:, 1]), -p[:, 1])
    np.testing.assert_array_equal(np.asarray(geo.mirror(m, axis=1)), p)


def test_jit_vmap(rng):
    R = random_rotations(rng, 12).reshape(3, 4, 3, 3).astype(np.float32)
    f = jax.jit(jax.vmap(geo.fixed_xyz_angles))
    np.testing.assert_allclose(np.asarray(f(R)), np.asarray(geo.fixed_xyz_angles(R)), atol=1e-6)
    arm = jax.jit(jax.vmap(lambda a, b, c: geo.arm_joint_angles(a, b, c).stack()))
    assert arm(R, R, R).shape == (3, 4, 4)
    tf = jax.jit(jax.vmap(geo.to_frame, in_axes=(0, None, None)))
    assert tf(np.zeros((5, 7, 3), np.float32), R[0, 0], np.zeros(3, np.float32)).shape == (5, 7, 3)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="not orthonormal"):
        geo.fixed_xyz_angles(np.eye(3) * 2)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3, 3\)"):
        geo.fixed_xyz_angles(np.eye(4))
    with pytest.raises(ValueError, match="NaN"):
        geo.relative_rotation(np.full((3, 3), np.nan), np.eye(3))
    with pytest.raises(ValueError, match="reflection"):
        geo.fixed_xyz_angles(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="at least 4"):
        geo.fit_homogeneous(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="degenerate"):
        flat = np.c_[np.random.default_rng(1).random((10, 2)), np.zeros(10)]
        geo.fit_homogeneous(flat, np.zeros((10, 3)))
    with pytest.raises(ValueError, match="axis"):
        geo.mirror(np.zeros(3), axis=3)


def test_plate_rotation_matches_scipy_align_vectors(x64, rng):
    layout = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.05, 0.0], [0.06, 0.04, 0.01]])
    T = 12
    true = Rotation.random(T, random_state=1)
    origin = rng.normal(0, 0.5, (T, 3))
    markers = np.einsum("tij,kj->tki", true.as_matrix(), layout) + origin[:, None]
    markers += rng.normal(0, 5e-4, markers.shape)
    markers[3, 1] = np.nan  # one marker occluded: three left
    markers[5, :2] = np.nan  # two occluded: too few
    pose = geo.plate_rotation(markers, layout)
    for t in range(T):
        seen = ~np.isnan(markers[t]).any(-1)
        if seen.sum() < 3:
            assert np.isnan(np.asarray(pose.R[t])).all() and np.isnan(float(pose.rms[t]))
            continue
        a, b = markers[t, seen], layout[seen]
        ref, _ = Rotation.align_vectors(a - a.mean(0), b - b.mean(0))
        np.testing.assert_allclose(pose.R[t], ref.as_matrix(), atol=1e-10)
        np.testing.assert_allclose(pose.R[t], true[t].as_matrix(), atol=0.05)
        np.testing.assert_allclose(pose.origin[t], origin[t], atol=0.01)
        assert float(pose.rms[t]) < 2e-3
    # a reflected layout is never answered with a reflection
    assert np.allclose(np.linalg.det(np.asarray(pose.R[~np.isnan(pose.rms)])), 1.0)


def test_plate_rotation_feeds_arm_joint_angles(x64):
    layout = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.05, 0.0]])
    rots = Rotation.from_euler("xyz", [[0.1, 0.2, 0.3], [0.2, -0.1, 0.4]]).as_matrix()
    markers = np.einsum("tij,kj->tki", rots, layout)
    eye = np.tile(np.eye(3), (2, 1, 1))
    R = geo.plate_rotation(markers, layout).R
    direct = geo.arm_joint_angles(eye, rots, eye).stack()
    np.testing.assert_allclose(geo.arm_joint_angles(eye, R, eye).stack(), direct, atol=1e-9)


def test_plate_rotation_errors():
    layout = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.05, 0.0]])
    with pytest.raises(ValueError, match=r"markers must have shape \(T, K >= 3, 3\)"):
        geo.plate_rotation(np.zeros((4, 2, 3)), layout[:2])
    with pytest.raises(ValueError, match="reference must have shape"):
        geo.plate_rotation(np.zeros((4, 3, 3)), layout[:2])
    with pytest.raises(ValueError, match="one line"):
        geo.plate_rotation(np.zeros((4, 3, 3)), np.outer(np.arange(3.0), [1.0, 0, 0]))
    with pytest.raises(ValueError, match="inf"):
        geo.plate_rotation(np.full((4, 3, 3), np.inf), layout)
