"""The simulated world: an MJX Nao, kinematics, rollouts (and, next, mocap and subjects)."""

from hrijax.sim.kinematics import (
    IKResult,
    forward_kinematics,
    inverse_kinematics,
    site_jacobian,
    site_pose,
)
from hrijax.sim.nao import ARM_JOINTS, THESIS_TO_NAO, VELOCITY_LIMITS, Nao, load_nao
from hrijax.sim.rollout import RolloutResult, default_substeps, rollout, servo_setpoints

__all__ = [
    "ARM_JOINTS",
    "IKResult",
    "Nao",
    "RolloutResult",
    "THESIS_TO_NAO",
    "VELOCITY_LIMITS",
    "default_substeps",
    "forward_kinematics",
    "inverse_kinematics",
    "load_nao",
    "rollout",
    "servo_setpoints",
    "site_jacobian",
    "site_pose",
]
