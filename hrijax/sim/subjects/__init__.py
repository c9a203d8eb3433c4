"""Simulated human subjects: pure functions of (key, subject parameters), vmappable.

Each task has five named default subjects (``default_*_subjects()``, stacked along a
leading axis of 5) and a generator of N random ones (``random_*_subjects(key, n)``).
"""

from hrijax.sim.subjects.cooking import (
    INGREDIENTS,
    SETUPS,
    CookSubject,
    Transfer,
    default_cook_subjects,
    random_cook_subjects,
    transfer,
)
from hrijax.sim.subjects.gestures import (
    GESTURES,
    GestureSubject,
    GestureTrial,
    default_gesture_subjects,
    perform_gesture,
    random_gesture_subjects,
)
from hrijax.sim.subjects.reaching import (
    GRASP_POINT,
    ReachSubject,
    ReachTrial,
    default_reach_subjects,
    random_reach_subjects,
    reach,
    table_pose,
)
from hrijax.sim.subjects.table_lift import (
    LiftSubject,
    default_lift_subjects,
    human_hand_step,
    intended_lift,
    random_lift_subjects,
)

__all__ = [
    "GESTURES",
    "GRASP_POINT",
    "INGREDIENTS",
    "SETUPS",
    "CookSubject",
    "GestureSubject",
    "GestureTrial",
    "LiftSubject",
    "ReachSubject",
    "ReachTrial",
    "Transfer",
    "default_cook_subjects",
    "default_gesture_subjects",
    "default_lift_subjects",
    "default_reach_subjects",
    "human_hand_step",
    "intended_lift",
    "perform_gesture",
    "random_cook_subjects",
    "random_gesture_subjects",
    "random_lift_subjects",
    "random_reach_subjects",
    "reach",
    "table_pose",
    "transfer",
]
