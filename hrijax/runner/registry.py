"""Where experiments live: ``experiments/<name>.py`` and ``configs/<name>.toml``.

Experiments are scripts outside the library (as mujoco_playground keeps its training
scripts); the runner finds them in the source checkout that ``pip install -e .``
installed. Each module defines ``Config`` (a frozen dataclass), ``DESCRIPTION`` and
``run(config, store) -> str`` (a summary to print).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

__all__ = ["EXPERIMENTS", "checkout_root", "load_experiment"]

# name -> one-line description (order = the order `reproduce` runs them in)
EXPERIMENTS = {
    "gestures": "Table 2.1: gesture imitation on the simulated Nao (v5 and v3.2)",
    "missing_data": "Tables 2.2/2.3: learning with missing data (gestures and LASA handwriting)",
    "task_gmr": "Chapter 3: GMM/GMR reaching in the table frame, calibration, mirroring (+ LASA)",
    "table_lift": "Chapter 4: table lift with Kalman prediction, confidence and guided Q-learning",
    "cooking": "Chapter 5: cooperative cooking: bowl prediction from hand motion, plan inference",
}


def checkout_root() -> Path:
    root = Path(__file__).resolve().parents[2]
    if not (root / "experiments").is_dir() or not (root / "configs").is_dir():
        raise RuntimeError(
            f"experiments/ and configs/ not found next to the hrijax package ({root}); "
            "run `hrijax reproduce` from a source checkout installed with `pip install -e .`"
        )
    return root


def load_experiment(name: str):
    """``(module, config_path)`` of an experiment by name."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    root = checkout_root()
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    module = importlib.import_module(f"experiments.{name}")
    return module, root / "configs" / f"{name}.toml"
