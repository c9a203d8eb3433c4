"""The simulated world: an MJX Nao, kinematics, rollouts; mocap in ``hrijax.sim.mocap`` and
simulated human subjects in ``hrijax.sim.subjects``."""

from hrijax.sim._mjx import mjx_jit
from hrijax.sim.kinematics import (
    IKResult,
    forward_kinematics,
    inverse_kinematics,
    site_jacobian,
    site_pose,
)
from hrijax.sim.nao import ARM_JOINTS, THESIS_TO_NAO, VELOCITY_LIMITS, Nao, load_nao
from hrijax.sim.rollout import (
    RolloutResult,
    default_substeps,
    rollout,
    rollout_mujoco,
    servo_setpoints,
    step_period,
    step_period_mujoco,
)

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
    "mjx_jit",
    "rollout",
    "rollout_mujoco",
    "servo_setpoints",
    "site_jacobian",
    "site_pose",
    "step_period",
    "step_period_mujoco",
]
