"""Files in and out: marker recordings read, fitted models saved and loaded.

``read_markers(path)`` reads C3D (the ``mocap`` extra, ezc3d), Vicon CSV and OpenSim
TRC recordings into :class:`Markers` (metres, NaN where unseen); ``write_markers``
writes them (:mod:`hrijax.io.markers`). ``save(path, obj)`` / ``load(path)`` keep every
fitted thing a user keeps (GMMs, TP-GMMs, GMR results, generalized trajectories,
Kalman models, Q-learning results and Q-tables, tuned ``LiftParams``) as ``.npz`` with
a JSON header (:mod:`hrijax.io.models`).
"""

from hrijax.io.markers import UNIT_SCALE, Markers, read_markers, write_markers
from hrijax.io.models import FORMAT_VERSION, KINDS, load, load_with_header, save

__all__ = [
    "FORMAT_VERSION",
    "KINDS",
    "UNIT_SCALE",
    "Markers",
    "load",
    "load_with_header",
    "read_markers",
    "save",
    "write_markers",
]
