"""Robots behind one interface: the MJX Nao, a real Nao over NAOqi, a safety layer.

>>> from hrijax import robot
>>> arm = robot.SafetyLayer(robot.MjxBackend())          # or NaoqiBackend.connect(url)
>>> played = robot.replay(arm, q_targets)                # (T, 5) right-arm angles, rad
>>> lifted = robot.drive_lift(arm, controller, lift_arm, observe_human, 100)  # ch. 4

See :mod:`hrijax.robot.backend` for the protocol. ``qi`` is imported only by
:meth:`NaoqiBackend.connect`.
"""

from hrijax.robot.backend import (
    Backend,
    JointLimits,
    Replay,
    SafetyLayer,
    joint_limits,
    replay,
)
from hrijax.robot.lift import Lift, drive_lift
from hrijax.robot.mjx import RIGHT_ARM, MjxBackend
from hrijax.robot.naoqi import NaoqiBackend


def open_robot(spec: str = "mjx", **kwargs):
    """A backend from a string: ``"mjx"`` (the simulated Nao) or a NAOqi URL
    (``"tcp://nao.local:9559"``); ``kwargs`` go to the backend."""
    if spec == "mjx":
        return MjxBackend(**kwargs)
    if spec.startswith(("tcp://", "tcps://")):
        return NaoqiBackend.connect(spec, **kwargs)
    raise ValueError(f"robot must be 'mjx' or a NAOqi URL like tcp://nao.local:9559, got {spec!r}")


__all__ = [
    "RIGHT_ARM",
    "Backend",
    "JointLimits",
    "Lift",
    "MjxBackend",
    "NaoqiBackend",
    "Replay",
    "SafetyLayer",
    "drive_lift",
    "joint_limits",
    "open_robot",
    "replay",
]
