"""What the tasks share."""

from __future__ import annotations

import jax


def pick_subjects(key, n_subjects, subjects, default, random):
    """The first ``n_subjects`` of ``subjects`` ("default": the thesis' five; None:
    random ones drawn with ``key``)."""
    if subjects is None:
        return random(key, n_subjects)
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
