"""Simulated motion capture: rigid-body marker plates seen by a Vicon-like system.

A plate's true world pose ``(R, p)`` over time comes back with Gaussian position noise
(default 1 mm), a small random rotation (default 0.5 deg per axis) and occlusion
dropouts: whole frames set to NaN, in patches (the library's missing-data convention).
Vicon Tracker reports each frame independently, so the noise is white.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random
from hrijax._checks import check_positive
from hrijax.series import missing_mask

__all__ = [
    "PLATE_LAYOUT",
    "MocapNoise",
    "PlateTrack",
    "capture_plate",
    "plate_markers",
    "small_rotation",
]


class MocapNoise(NamedTuple):
    """Noise of the simulated tracker.

    Attributes:
      position_std: metres (default 1 mm; Vicon tolerance 7 mm per marker, 2.2.1).
      angle_std: radians per axis (default 0.5 deg).
      dropout_fraction: share of frames lost to occlusion, in [0, 1).
      dropout_length: frames per occlusion patch.
    """

    position_std: float = 1e-3
    angle_std: float = float(np.deg2rad(0.5))
    dropout_fraction: float = 0.0
    dropout_length: int = 5


class PlateTrack(NamedTuple):
    """A captured plate: ``rotation (T, 3, 3)`` and ``position (T, 3)``, NaN when lost."""

    rotation: jax.Array
    position: jax.Array


def small_rotation(w):
    """Rotation matrices ``exp([w]_x)`` for rotation vectors ``w`` ``(..., 3)`` (Rodrigues)."""
    w = jnp.asarray(w)
    theta = jnp.linalg.norm(w, axis=-1, keepdims=True)
    safe = jnp.where(theta > 1e-12, theta, 1.0)
    k = w / safe
    K = jnp.stack(
        [
            jnp.stack([jnp.zeros_like(k[..., 0]), -k[..., 2], k[..., 1]], -1),
            jnp.stack([k[..., 2], jnp.zeros_like(k[..., 0]), -k[..., 0]], -1),
            jnp.stack([-k[..., 1], k[..., 0], jnp.zeros_like(k[..., 0])], -1),
        ],
        -2,
    )
    s = jnp.sin(theta)[..., None]
    c = (1 - jnp.cos(theta))[..., None]
    eye = jnp.broadcast_to(jnp.eye(3, dtype=w.dtype), K.shape)
    return eye + s * K + c * (K @ K)


DEFAULT_NOISE = MocapNoise()


def capture_plate(key, rotation, position, noise: MocapNoise = DEFAULT_NOISE) -> PlateTrack:
    """Capture one plate over ``T`` frames.

    Args:
      key: ``jax.random`` key.
      rotation: ``(T, 3, 3)`` true world rotations. position: ``(T, 3)`` metres.
      noise: :class:`MocapNoise` (``dropout_*`` are static: they set patch counts).

    Returns:
      :class:`PlateTrack` with noise; dropped frames are NaN in both arrays.
    """
    rotation = jnp.asarray(rotation)
    position = jnp.asarray(position)
    T = rotation.shape[0]
    if rotation.shape != (T, 3, 3) or position.shape != (T, 3):
        raise ValueError(
            f"rotation must be (T, 3, 3) and position (T, 3), got {rotation.shape}, "
            f"{position.shape}"
        )
    check_positive(noise.position_std, "noise.position_std", allow_zero=True)
    check_positive(noise.angle_std, "noise.angle_std", allow_zero=True)
    k_pos, k_rot, k_drop = _random.split(key, 3)
    pos = position + noise.position_std * _random.normal(k_pos, position.shape, position.dtype)
    w = noise.angle_std * _random.normal(k_rot, (T, 3), rotation.dtype)
    rot = rotation @ small_rotation(w)
    if noise.dropout_fraction > 0:
        lost = missing_mask(k_drop, T, noise.dropout_length, noise.dropout_fraction)
        pos = jnp.where(lost[:, None], jnp.nan, pos)
        rot = jnp.where(lost[:, None, None], jnp.nan, rot)
    return PlateTrack(rot, pos)


#: a four-marker plate (metres, in the plate's frame of :func:`hrijax.geometry.plate_frame`:
#: marker 1 at the origin, marker 2 on +x, marker 3 on the +y side, all in z = 0)
PLATE_LAYOUT = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.01, 0.05, 0.0], [0.07, 0.045, 0.0]])


def plate_markers(
    key, rotation, position, layout=PLATE_LAYOUT, noise: MocapNoise = DEFAULT_NOISE
) -> jax.Array:
    """The markers of a plate over ``T`` frames, as a marker-based system records them.

    Marker ``k`` is at ``R layout_k + p`` plus white Gaussian noise
    (``noise.position_std`` per coordinate); occlusion drops each marker on its own,
    in patches (``noise.dropout_*``), as NaN. ``angle_std`` is not used: the rotation
    noise of a marker system comes from its markers.

    Args:
      key: ``jax.random`` key. rotation: ``(T, 3, 3)``. position: ``(T, 3)`` metres.
      layout: ``(K, 3)`` the markers in the plate's frame (default :data:`PLATE_LAYOUT`).

    Returns:
      ``(T, K, 3)`` marker positions, metres.
    """
    rotation = jnp.asarray(rotation)
    position = jnp.asarray(position)
    layout = jnp.asarray(layout, rotation.dtype)
    T = rotation.shape[0]
    if rotation.shape != (T, 3, 3) or position.shape != (T, 3):
        raise ValueError(
            f"rotation must be (T, 3, 3) and position (T, 3), got {rotation.shape}, "
            f"{position.shape}"
        )
    if layout.ndim != 2 or layout.shape[-1] != 3 or layout.shape[0] < 3:
        raise ValueError(f"layout must have shape (K >= 3, 3), got {layout.shape}")
    check_positive(noise.position_std, "noise.position_std", allow_zero=True)
    k_pos, k_drop = jax.random.split(key)
    x = jnp.einsum("tij,kj->tki", rotation, layout) + position[:, None]
    x = x + noise.position_std * jax.random.normal(k_pos, x.shape, x.dtype)
    if noise.dropout_fraction > 0:
        keys = jax.random.split(k_drop, layout.shape[0])
        lost = jax.vmap(lambda k: missing_mask(k, T, noise.dropout_length, noise.dropout_fraction))(
            keys
        ).T  # (T, K)
        x = jnp.where(lost[..., None], jnp.nan, x)
    return x
