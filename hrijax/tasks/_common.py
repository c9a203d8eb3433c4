"""What the tasks share."""

from __future__ import annotations

import jax
import numpy as np

# the rollout engines of the tasks that execute on the Nao: MJX (jitted, traceable) or
# C MuJoCo on the host (:func:`hrijax.sim.rollout_mujoco`)
ENGINES = ("mjx", "mujoco")


def check_engine(engine: str) -> str:
    """``engine`` if it is one of :data:`ENGINES`, else a ValueError naming it."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    return engine


def pick_subjects(key, config, n_subjects, n_trials, subjects, generators):
    """Validate a ``sample`` call; the first ``n_subjects`` of ``subjects``
    ("default": the thesis' five; None: random ones drawn with ``fold_in(key, 1)``).
    ``generators``: the task's ``(default_subjects, random_subjects)`` functions."""
    default, random = generators
    config.validate()
    if n_trials < 1:
        raise ValueError(f"n_trials must be >= 1, got {n_trials}")
    if subjects is None:
        return random(jax.random.fold_in(key, 1), n_subjects)
    if isinstance(subjects, str):
        if subjects != "default":
            raise ValueError(
                f"subjects must be None, 'default' or stacked subjects, got {subjects!r}"
            )
        subjects = default()
    have = jax.tree.leaves(subjects)[0].shape[0]
    if not 1 <= n_subjects <= have:
        raise ValueError(f"n_subjects must lie in 1..{have} for these subjects, got {n_subjects}")
    return jax.tree.map(lambda a: a[:n_subjects], subjects)


def check_recordings(recordings, n_columns: int, what: str) -> list[np.ndarray]:
    """Two or more recordings ``(T_i >= 2, n_columns)``, NaN allowed, inf not: float64."""
    if len(recordings) < 2:
        raise ValueError(f"learning {what} needs >= 2 recordings, got {len(recordings)}")
    out = []
    for i, rec in enumerate(recordings):
        a = np.asarray(rec, np.float64)
        if a.ndim != 2 or a.shape[1] != n_columns or a.shape[0] < 2:
            raise ValueError(f"recording {i} must have shape (T >= 2, {n_columns}), got {a.shape}")
        if np.isinf(a).any():
            raise ValueError(f"recording {i} contains inf")
        out.append(a)
    return out


def resample_with_gaps(x: np.ndarray, n_steps: int) -> np.ndarray:
    """A recording ``(T, d)`` linearly resampled to ``n_steps`` samples (time
    normalization) on the host; a sample interpolated from a NaN neighbour stays NaN."""
    T = x.shape[0]
    s = np.linspace(0.0, T - 1.0, n_steps)
    lo = np.floor(s).astype(int)
    hi = np.minimum(lo + 1, T - 1)
    f = (s - lo)[:, None]
    return np.where(f == 0, x[lo], (1 - f) * x[lo] + f * x[hi])
