"""hrijax: learning from and collaborating with humans through their motion, in JAX.

``geometry``, ``soft_dtw``, ``gmm``, ``kalman`` and ``intent`` load with the package;
``hrijax.sim`` and ``hrijax.control`` (which drive MuJoCo MJX) are imported explicitly.
"""

from hrijax import geometry, gmm, intent, kalman, soft_dtw

__version__ = "0.1.0"
__all__ = ["geometry", "gmm", "intent", "kalman", "soft_dtw"]
