"""hrijax: learning from and collaborating with humans through their motion, in JAX.

``geometry``, ``series``, ``soft_dtw``, ``metrics``, ``gmm``, ``kalman``, ``intent`` and
``control`` load with the package; ``hrijax.sim`` (the MuJoCo MJX Nao), ``hrijax.tasks``
(the thesis' trial protocols, which drive it), ``hrijax.io`` (recordings and saved
models), ``hrijax.robot`` (the MJX Nao or a real one behind one interface) and
``hrijax.runner`` load on first use, so ``import hrijax`` stays light and ``hrijax.sim``
works without its own import.

On a CPU, ``import hrijax`` lowers ``jax.random``'s Threefry hash to one C call
(``hrijax._threefry``): the same bits, compiled once instead of in every program that
draws; ``HRIJAX_NATIVE=0`` keeps JAX's own lowering.
"""

import importlib

from hrijax import _threefry, control, geometry, gmm, intent, kalman, metrics, series, soft_dtw

_threefry.install()

__version__ = "0.1.0"
_LAZY = ("io", "robot", "runner", "sim", "tasks")
__all__ = [
    "control",
    "geometry",
    "gmm",
    "intent",
    "io",
    "kalman",
    "metrics",
    "robot",
    "runner",
    "series",
    "sim",
    "soft_dtw",
    "tasks",
]


def __getattr__(name):
    if name in _LAZY:
        return importlib.import_module(f"hrijax.{name}")
    raise AttributeError(f"module 'hrijax' has no attribute {name!r}")
