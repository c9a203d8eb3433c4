"""Experiment plumbing on tiny inputs: configs, outcome bookkeeping (eqs. 5.1, 5.2)."""

import dataclasses

import jax
import numpy as np
import pytest

from experiments import cooking, table_lift
from hrijax.runner.config import apply_overrides
from hrijax.runner.registry import EXPERIMENTS, load_experiment


def test_every_experiment_loads_with_its_config():
    from hrijax.runner.config import load_config

    for name in EXPERIMENTS:
        module, path = load_experiment(name)
        assert path.exists(), name
        load_config(module.Config, path)
        load_config(module.Config, path, quick=True)


def test_cooking_config_errors():
    with pytest.raises(ValueError, match="setups"):
        apply_overrides(cooking.Config(), {"setups": [3]})
    with pytest.raises(ValueError, match="cannot be served"):
        apply_overrides(cooking.Config(), {"order": ["FR", "FN", "SP", "FR"]})
    with pytest.raises(ValueError, match="thresholds_mm"):
        apply_overrides(cooking.Config(), {"thresholds_mm": [0.0]})


def test_table_lift_config_errors():
    with pytest.raises(ValueError, match="phi"):
        apply_overrides(table_lift.Config(), {"phi": 1.5})
    with pytest.raises(ValueError, match="q >= 0"):
        apply_overrides(table_lift.Config(), {"r": -0.7})


def test_summarize_outcomes_and_lead():
    config = cooking.Config()  # dt 0.05 s
    steps = np.array([[[30], [-1], [20]]])  # (S=1, N=3, K=1)
    bowls = np.array([[[1], [-1], [0]]])
    target = np.array([[1, 2, 2]])
    picks = np.array([[20, 20, 20]])
    drops = np.array([[50, 50, 40]])
    s = cooking.summarize(config, steps, bowls, target, picks, drops)[0, 0]
    np.testing.assert_allclose(s[:3], [100 / 3, 100 / 3, 100 / 3])
    lead = (50 - 30) * 0.05  # eq. 5.1, correct predictions only
    np.testing.assert_allclose(s[3], lead)
    np.testing.assert_allclose(s[4], 100 * lead / (50 * 0.05))  # eq. 5.2


def test_cooking_trials_and_predictions_small():
    config = dataclasses.replace(cooking.Config(), n_steps=80)
    subjects = jax.tree.map(lambda a: a[:2], cooking.default_cook_subjects())
    paths, target, picks, drops = cooking.make_trials(config, jax.random.PRNGKey(0), 1, subjects, 3)
    assert paths.shape == (2, 3, 80, 3) and target.shape == (2, 3)
    assert np.all(np.asarray(picks) == round(config.hold / config.dt) + 1)  # first moving sample
    assert np.all(np.asarray(drops) > np.asarray(picks))
    steps, bowls = cooking.line_outcomes(config, 1, paths, picks, drops, np.array([0.1, 0.15]))
    assert steps.shape == (2, 3, 2)
    made = np.asarray(steps) >= 0
    assert np.all(
        np.asarray(steps)[made] < np.broadcast_to(np.asarray(drops)[..., None], made.shape)[made]
    )


def test_irregular_drop():
    irr = {"confidence": [1.0, 1.0, 0.9, 0.6, 0.4, 0.3, 0.6, 0.8]}
    assert table_lift.irregular_drop(irr, 2) == (2, True)
    assert table_lift.irregular_drop({"confidence": [1.0] * 5}, 1) == (None, False)


def test_paired_win():
    from experiments.missing_data import paired_win

    base = np.linspace(1.0, 3.0, 20)
    assert paired_win(base - 0.1, base)  # always a bit lower: a win despite the spread
    assert not paired_win(base + 0.1, base)
    noisy = base + np.where(np.arange(20) % 2, 0.5, -0.5)
    assert not paired_win(noisy, base)  # lower and higher in turn: no win
