"""The thesis' trial protocols as importable, sweepable tasks.

One module per task, each with the same four names (as mujoco_playground's
environments share ``reset``/``step``):

- ``Config``: a frozen dataclass whose defaults are the thesis protocol;
- ``sample(key, config, n_subjects, n_trials) -> Trials``: simulated subjects'
  trials, arrays with leading axes ``(n_subjects, n_trials)``;
- ``evaluate(trials, ...) -> Outcome``: a pure function of the trials and the
  method's parameters, per-trial metrics; ``jax.jit`` and ``jax.vmap`` over the
  parameters make a sweep one compiled call;
- ``summarize(outcome) -> Summary``: the thesis' measures with their spreads.

Tasks: :mod:`~hrijax.tasks.gestures` (ch. 2, imitation on the Nao),
:mod:`~hrijax.tasks.reaching` (ch. 3, GMM/GMR in the table frame),
:mod:`~hrijax.tasks.table_lift` (ch. 4) and :mod:`~hrijax.tasks.cooking` (ch. 5).
They drive the simulated Nao, so importing one imports MuJoCo MJX. Beyond the thesis,
:mod:`~hrijax.tasks.lasa` is the LASA handwriting benchmark (leave one demonstration
out; GMR, TP-GMM, DMP, ProMP; no robot): it takes recorded demonstrations, not
simulated subjects, so it has ``folds`` where the others have ``sample``.
"""

import importlib

__all__ = ["cooking", "gestures", "lasa", "reaching", "table_lift"]


def __getattr__(name):
    if name in __all__:
        return importlib.import_module(f"hrijax.tasks.{name}")
    raise AttributeError(f"module 'hrijax.tasks' has no attribute {name!r}")
