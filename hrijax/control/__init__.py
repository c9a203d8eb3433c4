"""Reactive (Q-learned) and proactive control of the table lift (thesis 4.4).

Pure learning and control math: guided Q-learning (Algorithm 1), its epsilon-greedy
baseline, convergence, and the behaviour gain (4.10). The closed-loop lift with the
simulated Nao is a task: :mod:`hrijax.tasks.table_lift`.
"""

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
