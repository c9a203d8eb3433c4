"""Rotations, frames and calibration (thesis eqs. 2.1-2.3, 3.1, 3.2, 3.10-3.12).

Conventions
-----------
* A rotation ``R_A`` of a marker plate or frame ``A`` "with respect to the world" is
  the 3x3 matrix whose columns are A's axes expressed in world coordinates, so a
  vector ``v_A`` in A's coordinates is ``R_A @ v_A`` in world coordinates. This is
  what Vicon Tracker reports and what ``scipy.spatial.transform.Rotation`` uses.
* Positions are metres, angles radians. Arrays may carry leading batch dimensions
  (``(..., 3, 3)`` rotations, ``(..., 3)`` points); everything is jit/vmap-able.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax._checks import as_float, is_concrete, real_float

__all__ = [
    "ArmAngles",
    "apply_homogeneous",
    "arm_joint_angles",
    "fit_homogeneous",
    "fixed_xyz_angles",
    "from_frame",
    "mirror",
    "PlatePose",
    "plate_frame",
    "plate_layout",
    "plate_rotation",
    "relative_rotation",
    "rotation_from_fixed_xyz",
    "to_frame",
]

_GIMBAL_TOL = 1e-6  # |cos(beta)| below this is treated as beta = +-90 deg


def _check_rotation(R, name: str, atol: float = 1e-4, allow_nan: bool = False):
    R = real_float(R, name)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3), got {R.shape}")
    if R.size == 0:
        raise ValueError(f"{name} is empty (shape {R.shape})")
    if is_concrete(R):
        a = np.asarray(R, dtype=np.float64)
        if allow_nan:  # missing frames (all NaN) are skipped; the others are checked
            a = a.reshape(-1, 3, 3)
            a = a[~np.isnan(a).all(axis=(1, 2))]
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or inf; expected a rotation matrix")
        eye = np.einsum("...ji,...jk->...ik", a, a)
        err = np.abs(eye - np.eye(3)).max(initial=0.0)
        if err > atol:
            raise ValueError(
                f"{name} is not orthonormal (max |R^T R - I| = {err:.3g} > {atol}); "
                "expected a rotation matrix"
            )
        if a.size and (np.linalg.det(a) < 0).any():
            raise ValueError(f"{name} has determinant -1 (a reflection); expected a rotation")
    return R


def _check_points(p, name: str, *, allow_nan: bool = True):
    """Points ``(..., 3)``; NaN (a missing sample) passes through unless refused."""
    return as_float(p, name, (..., 3), allow_nan=allow_nan)


def fixed_xyz_angles(R, *, allow_missing: bool = False):
    """X-Y-Z fixed angles ``(gamma, beta, alpha)`` of a rotation matrix (eq. 2.3).

    ``R = Rz(alpha) @ Ry(beta) @ Rx(gamma)``: rotations gamma, beta, alpha about the
    fixed X, Y, Z axes, in that order (scipy's extrinsic ``"xyz"`` Euler angles).
    Regular case::

        beta  = atan2(-r31, sqrt(r11^2 + r21^2))
        alpha = atan2(r21 / c_beta, r11 / c_beta)
        gamma = atan2(r32 / c_beta, r33 / c_beta)

    Degenerate branches, as the thesis writes them: ``beta = +90 deg`` gives
    ``alpha = 0, gamma = atan2(r12, r22)``; ``beta = -90 deg`` gives ``alpha = 0,
    gamma = -atan2(r12, r22)`` (chosen when ``|c_beta| < 1e-6``).

    Args:
      R: ``(..., 3, 3)`` rotation matrices.
      allow_missing: accept all-NaN matrices (dropped mocap frames); they give NaN.

    Returns:
      ``(..., 3)`` angles ``[gamma, beta, alpha]`` (roll about X, pitch about Y, yaw
      about Z) in radians.
    """
    R = _check_rotation(R, "R", allow_nan=allow_missing)
    r11, r21, r31 = R[..., 0, 0], R[..., 1, 0], R[..., 2, 0]
    r12, r22 = R[..., 0, 1], R[..., 1, 1]
    r32, r33 = R[..., 2, 1], R[..., 2, 2]
    cb = jnp.sqrt(r11**2 + r21**2)
    beta = jnp.arctan2(-r31, cb)
    degenerate = cb < _GIMBAL_TOL
    # Dividing by c_beta > 0 does not change atan2; keep it safe for the gimbal case.
    safe_cb = jnp.where(degenerate, 1.0, cb)
    alpha = jnp.arctan2(r21 / safe_cb, r11 / safe_cb)
    gamma = jnp.arctan2(r32 / safe_cb, r33 / safe_cb)
    up = -r31 < 0  # beta = -90 deg
    beta_deg = jnp.where(up, -jnp.pi / 2, jnp.pi / 2)
    gamma_deg = jnp.where(up, -1.0, 1.0) * jnp.arctan2(r12, r22)
    beta = jnp.where(degenerate, beta_deg, beta)
    alpha = jnp.where(degenerate, 0.0, alpha)
    gamma = jnp.where(degenerate, gamma_deg, gamma)
    return jnp.stack([gamma, beta, alpha], axis=-1)


def rotation_from_fixed_xyz(angles):
    """Inverse of :func:`fixed_xyz_angles`: ``[gamma, beta, alpha] -> Rz Ry Rx``.

    Args:
      angles: ``(..., 3)`` radians.

    Returns:
      ``(..., 3, 3)`` rotation matrices.
    """
    angles = as_float(angles, "angles", (..., 3))
    g, b, a = angles[..., 0], angles[..., 1], angles[..., 2]
    cg, sg, cb, sb, ca, sa = jnp.cos(g), jnp.sin(g), jnp.cos(b), jnp.sin(b), jnp.cos(a), jnp.sin(a)
    row0 = jnp.stack([ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg], -1)
    row1 = jnp.stack([sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg], -1)
    row2 = jnp.stack([-sb, cb * sg, cb * cg], -1)
    return jnp.stack([row0, row1, row2], axis=-2)


def relative_rotation(R_parent, R_child, *, allow_missing: bool = False):
    """Rotation of ``child`` with respect to ``parent``: ``R_parent^T @ R_child``.

    Corrects eqs. 2.1/2.2 of the thesis (which write ``R_U^W (R_T^W)^-1`` and
    ``R_L^W (R_U^T)^-1``): with both rotations given in the world frame, the child
    plate expressed in the parent plate's frame is ``(R_parent^W)^T R_child^W``.
    Equivalent to scipy's ``Rotation.inv() * Rotation``.

    Args:
      R_parent, R_child: ``(..., 3, 3)`` world rotations of the two plates.
      allow_missing: accept all-NaN matrices (dropped frames); they give NaN.

    Returns:
      ``(..., 3, 3)`` rotation of the child in the parent's frame.
    """
    R_parent = _check_rotation(R_parent, "R_parent", allow_nan=allow_missing)
    R_child = _check_rotation(R_child, "R_child", allow_nan=allow_missing)
    try:
        np.broadcast_shapes(R_parent.shape[:-2], R_child.shape[:-2])
    except ValueError:
        raise ValueError(
            f"R_parent {R_parent.shape} and R_child {R_child.shape} have batch shapes that "
            "do not broadcast"
        ) from None
    return jnp.swapaxes(R_parent, -1, -2) @ R_child


class ArmAngles(NamedTuple):
    """The thesis' four arm joint angles (section 2.3.2), radians, each ``(...,)``."""

    shoulder_yaw: jax.Array
    shoulder_pitch: jax.Array
    elbow_yaw: jax.Array
    elbow_roll: jax.Array

    def stack(self) -> jax.Array:
        """``(..., 4)`` array in the field order."""
        return jnp.stack(list(self), axis=-1)


def arm_joint_angles(R_torso, R_upper, R_lower, *, allow_missing: bool = False) -> ArmAngles:
    """Arm joint angles from three marker-plate rotations (section 2.3.2).

    Shoulder yaw and pitch are the yaw (alpha, about Z) and pitch (beta, about Y)
    of the upper-arm plate relative to the torso plate; elbow yaw and roll are the
    yaw (alpha) and roll (gamma, about X) of the lower-arm plate relative to the
    upper-arm plate, all by the X-Y-Z fixed angles of eq. 2.3.

    Args:
      R_torso, R_upper, R_lower: ``(..., 3, 3)`` world rotations of the torso,
        upper-arm and lower-arm plates (for example ``(T, 3, 3)`` over time).
      allow_missing: accept dropped (all-NaN) frames; their angles are NaN, ready for
        the missing-data functions of :mod:`hrijax.soft_dtw`.

    Returns:
      :class:`ArmAngles`; ``.stack()`` gives ``(..., 4)`` radians.
    """
    R_torso = _check_rotation(R_torso, "R_torso", allow_nan=allow_missing)
    R_upper = _check_rotation(R_upper, "R_upper", allow_nan=allow_missing)
    R_lower = _check_rotation(R_lower, "R_lower", allow_nan=allow_missing)
    if not R_torso.shape == R_upper.shape == R_lower.shape:
        raise ValueError(
            f"R_torso, R_upper and R_lower must share one shape, got {R_torso.shape}, "
            f"{R_upper.shape}, {R_lower.shape}"
        )
    kw = {"allow_missing": allow_missing}
    upper = fixed_xyz_angles(relative_rotation(R_torso, R_upper, **kw), **kw)
    lower = fixed_xyz_angles(relative_rotation(R_upper, R_lower, **kw), **kw)
    return ArmAngles(
        shoulder_yaw=upper[..., 2],
        shoulder_pitch=upper[..., 1],
        elbow_yaw=lower[..., 2],
        elbow_roll=lower[..., 0],
    )


def to_frame(p_world, R_frame, p_frame):
    """World points into a frame's coordinates (eqs. 3.2 and 3.10, 3.12).

    ``p_F = R_F^T (p_W - p_F^W)``; the thesis' ``^{TAB}R_W`` is ``R_frame^T`` here.

    Args:
      p_world: ``(..., 3)`` points in the world frame (metres).
      R_frame: ``(3, 3)`` (or broadcastable ``(..., 3, 3)``) world rotation of the frame.
      p_frame: ``(3,)`` (or ``(..., 3)``) world position of the frame's origin.

    Returns:
      ``(..., 3)`` points in the frame's coordinates.
    """
    p_world = _check_points(p_world, "p_world")
    R_frame = _check_rotation(R_frame, "R_frame")
    p_frame = _check_points(p_frame, "p_frame", allow_nan=False)
    p_world, R_frame, p_frame = _frame_args(p_world, R_frame, p_frame)
    return jnp.einsum("...ji,...j->...i", R_frame, p_world - p_frame)


def from_frame(p_local, R_frame, p_frame):
    """A frame's coordinates back into the world (eq. 3.11): ``R_F p_F + p_F^W``.

    Args and shapes as :func:`to_frame`; inverse of it.
    """
    p_local = _check_points(p_local, "p_local")
    R_frame = _check_rotation(R_frame, "R_frame")
    p_frame = _check_points(p_frame, "p_frame", allow_nan=False)
    p_local, R_frame, p_frame = _frame_args(p_local, R_frame, p_frame)
    return jnp.einsum("...ij,...j->...i", R_frame, p_local) + p_frame


def _lift(a, ndim: int):
    """Add leading axes so ``a`` has ``ndim`` dims (explicit, rank-promotion safe)."""
    return a.reshape((1,) * (ndim - a.ndim) + a.shape) if a.ndim < ndim else a


def _frame_args(p, R_frame, p_frame):
    nd = max(p.ndim, p_frame.ndim, R_frame.ndim - 1)
    return _lift(p, nd), _lift(R_frame, nd + 1), _lift(p_frame, nd)


def _homogeneous(p):
    return jnp.concatenate([p, jnp.ones(p.shape[:-1] + (1,), p.dtype)], axis=-1)


def fit_homogeneous(A, B):
    """Least-squares homogeneous transform ``H`` with ``[B 1] ~ [A 1] H`` (eq. 3.1).

    The thesis writes ``H = (A^T A)^-1 A^T B`` with A, B in homogeneous coordinates
    (n x 4); this solves the same normal equations by least squares (SVD), which is
    stable where the explicit inverse is not. H is a general affine map (rotation,
    scaling, shear, translation), as the thesis models the calibration.

    Args:
      A: ``(n, 3)`` points as measured by motion capture (metres), n >= 4 and not
        coplanar.
      B: ``(n, 3)`` the same points from the robot's forward kinematics.

    Returns:
      ``(4, 4)`` matrix acting on row vectors; apply with :func:`apply_homogeneous`.
    """
    A = _check_points(A, "A", allow_nan=False)
    B = _check_points(B, "B", allow_nan=False)
    if A.ndim != 2 or B.shape != A.shape:
        raise ValueError(f"A and B must both have shape (n, 3), got {A.shape} and {B.shape}")
    if A.shape[0] < 4:
        raise ValueError(f"fit_homogeneous needs at least 4 point pairs, got {A.shape[0]}")
    Ah = _homogeneous(A)
    if is_concrete(Ah) and np.linalg.matrix_rank(np.asarray(Ah, np.float64)) < 4:
        raise ValueError("A is degenerate (coplanar or repeated points): H is not determined")
    Bh = _homogeneous(B)
    H, *_ = jnp.linalg.lstsq(Ah, Bh)
    return H


def apply_homogeneous(H, p):
    """Apply a ``(4, 4)`` row-vector transform from :func:`fit_homogeneous` to ``(..., 3)``."""
    p = _check_points(p, "p")
    H = as_float(H, "H", (4, 4))
    q = _homogeneous(p) @ H
    return q[..., :3] / q[..., 3:]


def mirror(points, axis: int = 1):
    """Reflect points across the plane normal to ``axis`` (section 3.3, mirroring).

    With the robot's torso frame (x forward, y left, z up) the default ``axis=1``
    maps a left-hand trajectory to the right hand across the robot's sagittal plane.
    Mirroring twice is the identity.

    Args:
      points: ``(..., 3)`` points in the frame whose plane is mirrored.
      axis: 0, 1 or 2, the coordinate whose sign flips.
    """
    points = _check_points(points, "points")
    if isinstance(axis, bool) or axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    sign = np.ones((1,) * (points.ndim - 1) + (3,), points.dtype)  # a constant, not 8 ops
    sign[..., axis] = -1.0
    return points * sign


class PlatePose(NamedTuple):
    """A rigid marker plate per frame: ``R (T, 3, 3)`` its rotation with respect to the
    world (this module's convention), ``origin (T, 3)`` where its reference layout's
    origin lies, ``rms (T,)`` the fit's residual (RMS over the seen markers, metres);
    all NaN in frames with fewer than three markers seen."""

    R: jax.Array
    origin: jax.Array
    rms: jax.Array


def plate_rotation(markers, reference) -> PlatePose:
    """Rotation of a rigid plate per frame from its markers (least squares, Kabsch).

    The plate's frame is the frame of ``reference``: the markers' layout in plate
    coordinates (e.g. measured once, or one frame's markers). In every frame the
    rotation ``R`` and origin ``p`` minimize ``sum_k ||R ref_k + p - x_k||^2`` over
    the markers seen (NaN marks occlusion), by the SVD of their cross-covariance with
    the sign fixed so ``det R = +1``. ``R`` then feeds :func:`arm_joint_angles` as a
    plate rotation (eqs. 2.1-2.3).

    Args:
      markers: ``(T, K, 3)`` captured positions, K >= 3, NaN where a marker is unseen.
      reference: ``(K, 3)`` the plate's layout (not all on one line).

    Returns:
      :class:`PlatePose`; frames with fewer than 3 seen markers are NaN.
    """
    x = as_float(markers, "markers", (None, None, 3), allow_nan=True)
    ref = real_float(reference, "reference")
    if x.shape[1] < 3:
        raise ValueError(f"markers must have shape (T, K >= 3, 3), got {x.shape}")
    if ref.shape != x.shape[1:]:
        raise ValueError(f"reference must have shape {x.shape[1:]} (K, 3), got {ref.shape}")
    ref = ref.astype(x.dtype)
    if is_concrete(ref):
        r = np.asarray(ref, np.float64)
        if not np.isfinite(r).all():
            raise ValueError("reference contains NaN or inf; expected the full layout")
        if np.linalg.matrix_rank(r - r.mean(0), tol=1e-9) < 2:
            raise ValueError("reference markers lie on one line: a plate needs 3 non-collinear")
    if is_concrete(x) and np.isinf(np.asarray(x)).any():
        raise ValueError("markers contain inf; use NaN for unseen markers")
    return _kabsch(x, ref)


@jax.jit
def _kabsch(x, ref):
    seen = ~jnp.isnan(x).any(-1)  # (T, K)
    w = seen.astype(x.dtype)
    n = jnp.sum(w, -1)  # (T,)
    xs = jnp.where(seen[..., None], x, 0.0)
    cx = jnp.sum(xs * w[..., None], 1) / jnp.maximum(n, 1)[:, None]  # (T, 3)
    cr = jnp.einsum("tk,kd->td", w, ref) / jnp.maximum(n, 1)[:, None]
    a = (ref[None] - cr[:, None]) * w[..., None]  # (T, K, 3) reference, centred
    b = xs - cx[:, None]
    Hm = jnp.einsum("tki,tkj->tij", a, b)  # cross-covariance
    U, _, Vt = jnp.linalg.svd(Hm)
    d = jnp.sign(jnp.linalg.det(jnp.swapaxes(Vt, -1, -2) @ jnp.swapaxes(U, -1, -2)))
    D = jnp.stack([jnp.ones_like(d), jnp.ones_like(d), d], -1)
    R = jnp.einsum("tji,tj,tkj->tik", Vt, D, U)  # V diag(1, 1, d) U^T
    p = cx - jnp.einsum("tij,tj->ti", R, cr)
    fitted = jnp.einsum("tij,kj->tki", R, ref) + p[:, None]
    res = jnp.sqrt(jnp.sum(jnp.sum((fitted - xs) ** 2, -1) * w, -1) / jnp.maximum(n, 1))
    ok = n >= 3
    nan = jnp.asarray(jnp.nan, x.dtype)
    return PlatePose(
        jnp.where(ok[:, None, None], R, nan),
        jnp.where(ok[:, None], p, nan),
        jnp.where(ok, res, nan),
    )


def plate_frame(points):
    """The plate convention: a frame from a plate's first three markers.

    Origin at marker 1; x from marker 1 towards marker 2; z along
    ``(m2 - m1) x (m3 - m1)`` (the plate's normal, right-handed); y = z x x, so
    marker 3 lies on the +y side. The columns of ``R`` are these axes in world
    coordinates (this module's convention).

    Args:
      points: ``(..., K >= 3, 3)`` marker positions (only the first three are used).

    Returns:
      ``(R (..., 3, 3), origin (..., 3))``; NaN where a marker is NaN or the three
      lie on one line.
    """
    p = as_float(points, "points", (..., None, 3), allow_nan=True)
    if p.shape[-2] < 3:
        raise ValueError(f"points must have shape (..., K >= 3, 3), got {p.shape}")
    a, b, c = p[..., 0, :], p[..., 1, :], p[..., 2, :]
    x = b - a
    z = jnp.cross(x, c - a)
    nx, nz = jnp.linalg.norm(x, axis=-1, keepdims=True), jnp.linalg.norm(z, axis=-1, keepdims=True)
    nc = jnp.linalg.norm(c - a, axis=-1, keepdims=True)
    ok = (nx > 0) & (nz > 1e-6 * nx * nc)  # relative: a plate of any size
    x = jnp.where(ok, x / jnp.where(ok, nx, 1.0), jnp.nan)
    z = jnp.where(ok, z / jnp.where(ok, nz, 1.0), jnp.nan)
    return jnp.stack([x, jnp.cross(z, x), z], axis=-1), a


def plate_layout(markers) -> np.ndarray:
    """A plate's marker layout in its own frame (:func:`plate_frame`), from a recording.

    Per frame with every marker seen, the markers in that frame's
    :func:`plate_frame`; the median over those frames (robust to a few bad frames).
    Feed the result to :func:`plate_rotation` as ``reference``.

    Args:
      markers: ``(T, K >= 3, 3)`` positions (NaN where unseen), metres.

    Returns:
      ``(K, 3)`` numpy array, metres.
    """
    x = np.asarray(markers, np.float64)
    if x.ndim != 3 or x.shape[-1] != 3 or x.shape[1] < 3:
        raise ValueError(f"markers must have shape (T, K >= 3, 3), got {x.shape}")
    full = ~np.isnan(x).any(axis=(1, 2))
    if not full.any():
        raise ValueError("markers: no frame sees every marker of the plate; cannot fix its layout")
    R, origin = (np.asarray(v) for v in plate_frame(x[full]))
    local = np.einsum("tji,tkj->tki", R, x[full] - origin[:, None])  # R^T (x - o)
    if np.isnan(local).all(axis=(1, 2)).all():
        raise ValueError("markers: the plate's first three markers lie on one line")
    return np.nanmedian(local, axis=0)
