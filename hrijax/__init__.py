"""hrijax: learning from and collaborating with humans through their motion, in JAX."""

from hrijax import geometry, gmm, soft_dtw

__version__ = "0.1.0"
__all__ = ["geometry", "gmm", "soft_dtw"]
