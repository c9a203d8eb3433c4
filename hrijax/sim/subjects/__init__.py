"""Simulated human subjects: pure functions of (key, subject parameters), vmappable."""

from hrijax.sim.subjects.gestures import (
    GESTURES,
    GestureSubject,
    GestureTrial,
    default_gesture_subjects,
    perform_gesture,
    random_gesture_subjects,
)

__all__ = [
    "GESTURES",
    "GestureSubject",
    "GestureTrial",
    "default_gesture_subjects",
    "perform_gesture",
    "random_gesture_subjects",
]
