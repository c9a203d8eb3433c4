"""The demonstrations the chapter 2 experiments share: one default subject's captures."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from hrijax.sim.subjects import default_gesture_subjects
from hrijax.tasks import gestures as task


@dataclasses.dataclass(frozen=True)
class DemoSettings(task.Config):
    """The gesture protocol plus which demonstrations: ``seed``, the default
    ``subject`` (0..4) and ``n_demos`` repetitions per gesture."""

    seed: int = 0
    subject: int = 0
    n_demos: int = 5

    def validate(self):
        super().validate()
        if not 0 <= self.subject < 5:
            raise ValueError(f"config key 'subject' must be 0..4, got {self.subject}")
        if self.n_demos < 2:
            raise ValueError(f"config key 'n_demos' must be >= 2, got {self.n_demos}")


def captured_demos(config: DemoSettings, gesture: str):
    """``(raw, filtered)``, each ``(n_demos, T, 4)``: the chosen subject's captured
    joint angles of ``gesture`` (eqs. 2.1-2.3), before and after the moving average."""
    # host slices: eager ones compile a program each
    subjects = jax.tree.map(
        lambda a: np.asarray(a)[config.subject : config.subject + 1], default_gesture_subjects()
    )
    key = task.gesture_key(config.seed, gesture)
    trials = task.sample(key, config, 1, config.n_demos, gesture=gesture, subjects=subjects)
    return jax.device_put((np.asarray(trials.raw)[0], np.asarray(trials.filtered)[0]))
