"""Where experiments live: ``experiments/<name>.py`` and ``configs/<name>.toml``.

Experiments are scripts outside the library (as mujoco_playground keeps its training
scripts). In a source checkout (``pip install -e .``) the runner uses the checkout's
top-level ``experiments/`` and ``configs/``; a built wheel (``pip install .``)
carries copies of both under ``hrijax/_reproduction/``, which the runner uses when
there is no checkout. Each experiment module defines ``Config`` (a frozen
dataclass), ``DESCRIPTION`` and ``run(config, store) -> str`` (a summary to print).
"""

from __future__ import annotations

import functools
import importlib
import sys
from pathlib import Path
from typing import NamedTuple

__all__ = ["EXPERIMENTS", "Sources", "checkout_root", "load_experiment", "sources"]

# name -> one-line description (order = the order `reproduce` runs them in)
EXPERIMENTS = {
    "gestures": "Table 2.1: gesture imitation on the simulated Nao (v5 and v3.2)",
    "missing_data": "Tables 2.2/2.3: learning with missing data (gestures and LASA handwriting)",
    "task_gmr": "Chapter 3: GMM/GMR reaching in the table frame, calibration, mirroring, TP-GMM",
    "lasa": "Beyond ch. 3: LASA benchmark, GMR and TP-GMM vs DMP and ProMP (4 measures)",
    "table_lift": "Chapter 4: table lift with Kalman prediction, confidence and guided Q-learning",
    "cooking": "Chapter 5: cooperative cooking: bowl prediction from hand motion, plan inference",
}


class Sources(NamedTuple):
    """``package``: the import name of the experiments package; ``configs``: the folder
    of the TOML configs (and ``thesis_tables.toml``); ``path``: a folder to put on
    ``sys.path`` for ``package`` (None: importable as it is)."""

    package: str
    configs: Path
    path: Path | None


@functools.cache
def sources() -> Sources:
    """The checkout's experiments and configs, else the copies inside the package."""
    here = Path(__file__).resolve()
    root = here.parents[2]
    if (root / "experiments" / "__init__.py").is_file() and (root / "configs").is_dir():
        return Sources("experiments", root / "configs", root)
    bundled = here.parents[1] / "_reproduction"
    if (bundled / "experiments" / "__init__.py").is_file() and (bundled / "configs").is_dir():
        return Sources("hrijax._reproduction.experiments", bundled / "configs", None)
    raise RuntimeError(
        f"hrijax's experiments/ and configs/ were found neither in a source checkout "
        f"({root}) nor inside the installed package ({bundled}); reinstall hrijax from "
        "its source or a wheel built from it"
    )


def checkout_root() -> Path:
    """The folder holding ``configs/`` (a checkout, or the installed package's copy)."""
    return sources().configs.parent


def load_experiment(name: str):
    """``(module, config_path)`` of an experiment by name."""
    if name not in EXPERIMENTS:
        from hrijax.runner.config import ConfigError

        raise ConfigError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    src = sources()
    if src.path is not None and str(src.path) not in sys.path:
        sys.path.insert(0, str(src.path))
    module = importlib.import_module(f"{src.package}.{name}")
    return module, src.configs / f"{name}.toml"
