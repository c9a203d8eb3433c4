"""What the tasks share."""

from __future__ import annotations

import jax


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
