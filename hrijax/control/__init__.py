"""Reactive (Q-learned) and proactive control of the table lift (thesis 4.4)."""

from hrijax.control.q_learning import (
    LearningResult,
    TableLiftEnv,
    convergence_iteration,
    epsilon_greedy_q_learning,
    guided_q_learning,
    mix_actions,
)

__all__ = [
    "LearningResult",
    "TableLiftEnv",
    "convergence_iteration",
    "epsilon_greedy_q_learning",
    "guided_q_learning",
    "mix_actions",
]
from hrijax.control.lift import LiftArm, LiftParams, LiftTrace, lift_arm, lift_trial  # noqa: E402

__all__ += ["LiftArm", "LiftParams", "LiftTrace", "lift_arm", "lift_trial"]
