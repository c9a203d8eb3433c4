"""Files in and out: fitted models saved and loaded (``.npz`` with a JSON header).

``save(path, obj)`` / ``load(path)`` keep every fitted thing a user keeps (GMMs,
TP-GMMs, GMR results, generalized trajectories, Kalman models, Q-learning results and
Q-tables, tuned ``LiftParams``); see :mod:`hrijax.io.models`.
"""

from hrijax.io.models import FORMAT_VERSION, KINDS, load, load_with_header, save

__all__ = ["FORMAT_VERSION", "KINDS", "load", "load_with_header", "save"]
