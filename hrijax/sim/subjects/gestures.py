"""Simulated subjects performing the chapter 2 arm gestures (sweep, knock, N, D).

The human arm model: a 3-DoF shoulder (yaw about the torso's z, pitch about y, a small
humeral roll about x, composed as the X-Y-Z fixed angles of eq. 2.3) and a 2-DoF elbow
(flexion "yaw" about the upper arm's z, pronation "roll" about its x), with
subject-specific segment lengths. A gesture is a keyframe path in these angles; each
subject performs it in a style of their own: a smooth random monotone time warp,
an amplitude, start/end times within the recording, and a small physiological tremor.

The marker plates (torso, upper arm, lower arm, wrist) follow from the angles, so the
thesis' pipeline (eqs. 2.1-2.3) recovers the angles the subject used.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax.geometry import rotation_from_fixed_xyz
from hrijax.sim.subjects._motion import (
    interp_prefix,
    keyframe_path,
    monotone_warp,
    random_params,
    smooth_noise,
    unit_grid,
)

__all__ = [
    "GESTURES",
    "GestureSubject",
    "GestureTrial",
    "MAX_KEYFRAMES",
    "default_gesture_subjects",
    "padded_keyframes",
    "perform_gesture",
    "perform_keyframes",
    "random_gesture_subjects",
]

# keyframes of (shoulder yaw, shoulder pitch, shoulder roll, elbow yaw, elbow roll), rad,
# for the RIGHT arm in the torso frame (x forward, y left, z up): yaw > 0 swings the arm
# across the body (inwards), yaw < 0 outwards; pitch < 0 raises it; elbow yaw > 0 flexes
# the forearm inwards; elbow roll pronates it.
GESTURES = {
    "sweep": np.array(
        [
            [-0.90, -0.30, 0.0, 0.20, 0.0],
            [0.25, -0.35, 0.1, 0.30, -0.3],
            [-0.90, -0.30, 0.0, 0.20, 0.0],
            [0.25, -0.35, 0.1, 0.30, -0.3],
            [-0.90, -0.30, 0.0, 0.20, 0.0],
        ]
    ),
    "knock": np.array(
        [
            [-0.30, -0.50, 0.0, 1.20, 0.6],
            [-0.30, -0.60, 0.0, 0.50, 0.6],
            [-0.30, -0.50, 0.0, 1.20, 0.6],
            [-0.30, -0.60, 0.0, 0.50, 0.6],
            [-0.30, -0.50, 0.0, 1.20, 0.6],
            [-0.30, -0.60, 0.0, 0.50, 0.6],
            [-0.30, -0.50, 0.0, 1.20, 0.6],
        ]
    ),
    "letter_N": np.array(
        [
            [-0.60, -0.10, 0.0, 0.40, 0.0],
            [-0.60, -0.80, 0.0, 0.40, 0.0],
            [-0.10, -0.10, 0.1, 0.45, -0.2],
            [-0.10, -0.80, 0.1, 0.45, -0.2],
        ]
    ),
    "letter_D": np.array(
        [
            [-0.60, -0.10, 0.0, 0.40, 0.0],
            [-0.60, -0.80, 0.0, 0.40, 0.0],
            [-0.25, -0.70, 0.1, 0.45, -0.2],
            [-0.10, -0.45, 0.1, 0.50, -0.3],
            [-0.25, -0.20, 0.1, 0.45, -0.2],
            [-0.60, -0.10, 0.0, 0.40, 0.0],
        ]
    ),
}
#: the most keyframes of any gesture (:func:`padded_keyframes`)
MAX_KEYFRAMES = max(k.shape[0] for k in GESTURES.values())


class GestureSubject(NamedTuple):
    """A subject's build and style (scalars; stack them to vmap over subjects).

    Attributes:
      upper_arm: upper-arm length, metres. forearm: forearm length, metres.
      amplitude: scale of the gesture about its first keyframe (1 = nominal).
      warp: time-warp strength in [0, 1) (how unevenly the subject paces the gesture).
      start, stop: fractions of the recording where the gesture begins and ends.
      tremor: tremor standard deviation, rad.
      heading: torso yaw in the world, rad.
    """

    upper_arm: float
    forearm: float
    amplitude: float
    warp: float
    start: float
    stop: float
    tremor: float
    heading: float


class GestureTrial(NamedTuple):
    """One recorded demonstration.

    Attributes:
      angles: ``(T, 5)`` true joint angles (shoulder yaw, pitch, roll, elbow yaw, roll).
      rotations: ``(4, T, 3, 3)`` world rotations of the torso, upper-arm, lower-arm and
        wrist plates.
      positions: ``(4, T, 3)`` their world positions, metres.
    """

    angles: jax.Array
    rotations: jax.Array
    positions: jax.Array


def default_gesture_subjects() -> GestureSubject:
    """Five named default subjects (stacked, leading axis 5): S1 ... S5.

    S1 careful and even, S2 fast and uneven, S3 small-armed and small-amplitude,
    S4 large and expansive with more tremor, S5 late starter.
    """
    return GestureSubject(
        upper_arm=jnp.array([0.30, 0.32, 0.27, 0.34, 0.31]),
        forearm=jnp.array([0.26, 0.27, 0.23, 0.29, 0.26]),
        amplitude=jnp.array([1.00, 1.05, 0.85, 1.20, 0.95]),
        warp=jnp.array([0.15, 0.45, 0.25, 0.30, 0.35]),
        start=jnp.array([0.05, 0.03, 0.08, 0.05, 0.15]),
        stop=jnp.array([0.95, 0.85, 0.92, 0.97, 0.98]),
        tremor=jnp.array([0.002, 0.004, 0.003, 0.006, 0.003]),
        heading=jnp.array([0.0, 0.3, -0.4, 1.2, -2.0]),
    )


def random_gesture_subjects(key, n: int) -> GestureSubject:
    """``n`` random subjects (stacked, leading axis ``n``)."""
    return GestureSubject(
        **random_params(
            key,
            n,
            {
                "upper_arm": (0.26, 0.35),
                "forearm": (0.22, 0.30),
                "amplitude": (0.8, 1.2),
                "warp": (0.1, 0.5),
                "start": (0.0, 0.15),
                "stop": (0.85, 1.0),
                "tremor": (0.001, 0.006),
                "heading": (-np.pi, np.pi),
            },
        )
    )


def _plates(subject: GestureSubject, angles):
    """World plate rotations and positions for ``(T, 5)`` angles."""
    T = angles.shape[0]
    zeros = jnp.zeros(T)
    torso = rotation_from_fixed_xyz(jnp.stack([zeros, zeros, zeros + subject.heading], -1))
    shoulder = rotation_from_fixed_xyz(angles[:, [2, 1, 0]])  # [gamma, beta, alpha]
    elbow = rotation_from_fixed_xyz(jnp.stack([angles[:, 4], zeros, angles[:, 3]], -1))
    upper = torso @ shoulder
    lower = upper @ elbow
    x_axis = jnp.array([1.0, 0.0, 0.0])
    p_torso = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.3]), (T, 3))
    # right shoulder 0.18 m to the torso's right, 0.15 m above the torso plate
    p_shoulder = p_torso + torso @ jnp.array([0.0, -0.18, 0.15])
    p_elbow = p_shoulder + subject.upper_arm * (upper @ x_axis)
    p_wrist = p_elbow + subject.forearm * (lower @ x_axis)
    p_upper = 0.5 * (p_shoulder + p_elbow)
    p_lower = 0.5 * (p_elbow + p_wrist)
    rotations = jnp.stack([torso, upper, lower, lower])
    positions = jnp.stack([p_torso, p_upper, p_lower, p_wrist])
    return rotations, positions


def perform_gesture(key, subject: GestureSubject, gesture: str, n_steps: int = 150):
    """One demonstration of ``gesture`` by ``subject`` (one subject; vmap for many).

    Args:
      key: ``jax.random`` key (a different key is a different repetition).
      subject: :class:`GestureSubject` with scalar fields.
      gesture: ``"sweep"``, ``"knock"``, ``"letter_N"`` or ``"letter_D"``.
      n_steps: samples in the recording.

    Returns:
      :class:`GestureTrial`.
    """
    keys = jnp.asarray(_keyframes(gesture))
    return perform_keyframes(key, subject, keys, keys.shape[0], n_steps)


def _keyframes(gesture: str) -> np.ndarray:
    if gesture not in GESTURES:
        raise ValueError(f"gesture must be one of {sorted(GESTURES)}, got {gesture!r}")
    return GESTURES[gesture]


def padded_keyframes(gesture: str):
    """``(keys (MAX_KEYFRAMES, 5), K)``: ``gesture``'s K keyframes, the last repeated up
    to :data:`MAX_KEYFRAMES` rows, for :func:`perform_keyframes`: every gesture then has
    the same shapes (one compiled program for all)."""
    keys = _keyframes(gesture)
    pad = np.repeat(keys[-1:], MAX_KEYFRAMES - keys.shape[0], axis=0)
    return jnp.asarray(np.concatenate([keys, pad])), keys.shape[0]


def perform_keyframes(key, subject: GestureSubject, keys, n_keys, n_steps: int, length=None):
    """:func:`perform_gesture` of the gesture whose keyframes are the first ``n_keys``
    rows of ``keys (K_max, 5)`` (rad; ``n_keys`` may be traced, ``n_steps`` static).

    ``length`` (optional, may be traced, ``2 <= length <= n_steps``): a recording of
    ``length`` samples padded to ``n_steps``: its first ``length`` samples are those of
    ``n_steps=length`` (the random draws are prefixes of the longer draws), the rest
    padding, so one program serves every length up to ``n_steps``."""
    k_warp, k_tremor, k_jitter = jax.random.split(key, 3)
    t = unit_grid(n_steps, length)
    jitter = 0.02 * jax.random.normal(k_jitter, (2,))  # repetition-to-repetition timing
    start = jnp.clip(subject.start + jitter[0], 0.0, 0.3)
    stop = jnp.clip(subject.stop + jitter[1], 0.7, 1.0)
    s = jnp.clip((t - start) / (stop - start), 0.0, 1.0)
    w = monotone_warp(k_warp, n_steps, subject.warp, length=length)
    s = jnp.interp(s, t, w) if length is None else interp_prefix(s, t, w, length)
    path = keyframe_path(keys, s, n_keys)
    path = keys[:1] + subject.amplitude * (path - keys[:1])
    angles = path + smooth_noise(k_tremor, n_steps, 5, subject.tremor)
    rotations, positions = _plates(subject, angles)
    return GestureTrial(angles, rotations, positions)
