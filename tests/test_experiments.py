"""Experiment plumbing: configs load and validate, the registry finds every script."""

import pytest

from experiments import cooking, table_lift
from hrijax.runner.config import ConfigError, apply_overrides, load_config
from hrijax.runner.registry import EXPERIMENTS, load_experiment


def test_every_experiment_loads_with_its_config():
    for name in EXPERIMENTS:
        module, path = load_experiment(name)
        assert path.exists(), name
        load_config(module.Config, path)
        load_config(module.Config, path, quick=True)


def test_toml_files_hold_only_overrides():
    """The dataclass defaults are the protocol: a TOML key restating a default is noise."""
    import dataclasses
    import tomllib

    for name in EXPERIMENTS:
        module, path = load_experiment(name)
        with open(path, "rb") as f:
            data = tomllib.load(f)
        data.pop("quick", None)
        defaults = module.Config()
        for key, value in data.items():
            default = getattr(defaults, key)
            restated = (list(default) if isinstance(default, tuple) else default) == value
            assert not restated, f"{path}: {key} = {value!r} restates the default"
        assert dataclasses.is_dataclass(defaults)


def test_cooking_config_errors():
    with pytest.raises(ConfigError, match="setups"):
        apply_overrides(cooking.Config(), {"setups": [3]})
    with pytest.raises(ConfigError, match="cannot be served"):
        apply_overrides(cooking.Config(), {"order": ["FR", "FN", "SP", "FR"]})
    with pytest.raises(ConfigError, match="thresholds_mm"):
        apply_overrides(cooking.Config(), {"thresholds_mm": [0.0]})
    with pytest.raises(ConfigError, match="'thresholds_mm' must not be empty"):
        apply_overrides(cooking.Config(), {"thresholds_mm": []})


def test_table_lift_config_errors():
    with pytest.raises(ConfigError, match="phi"):
        apply_overrides(table_lift.Config(), {"phi": 1.5})
    with pytest.raises(ConfigError, match="q >= 0"):
        apply_overrides(table_lift.Config(), {"r": -0.7})


def test_cli_config_error_exits_2_but_a_bug_raises(tmp_path, capsys, monkeypatch):
    from hrijax import cli

    assert cli.main(["reproduce", "cooking", "--set", "setups=[9]", "--out", str(tmp_path)]) == 2
    assert "setups" in capsys.readouterr().err
    assert cli.main(["reproduce", "nosuch", "--out", str(tmp_path)]) == 2

    def broken(config, store):
        raise ValueError("a bug inside the run")

    monkeypatch.setattr(cooking, "run", broken)
    with pytest.raises(ValueError, match="a bug inside the run"):
        cli.main(["reproduce", "cooking", "--quick", "--out", str(tmp_path)])


def test_paired_win():
    import numpy as np

    from experiments.missing_data import paired_win

    base = np.linspace(1.0, 3.0, 20)
    assert paired_win(base - 0.1, base)  # always a bit lower: a win despite the spread
    assert not paired_win(base + 0.1, base)
    noisy = base + np.where(np.arange(20) % 2, 0.5, -0.5)
    assert not paired_win(noisy, base)  # lower and higher in turn: no win


def test_missing_data_grid_compiles_each_method_once_per_data_shape():
    """Cells of one data shape (other gaps and fractions) reuse every method's program;
    every method but the soft barycenter shares one program and gives the errors of
    each on its own, and the soft barycenter's start is that program's interpolation
    result: its errors equal those of the method computing its own start."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from experiments import missing_data as md

    config = md.Config(
        n_steps=40, gestures=("letter_N",), gap_lengths=(5,), fractions=(0.2,), draws=2,
        lasa_shapes=(), sdtw_iters=2, sensitivity_steps=(40,),
    )  # fmt: skip
    demos = jnp.cumsum(0.05 * jax.random.normal(jax.random.PRNGKey(0), (1, 4, 40, 2)), axis=2)
    truth = demos.mean(1)
    evaluator = md.Evaluator(config)
    for i, (gap, fraction) in enumerate([(5, 0.2), (8, 0.4)]):
        holey = md._damage(jax.random.PRNGKey(i), demos, gap, fraction, config.draws)
        errors, gens = evaluator(holey, truth)
    assert list(errors) == list(config.methods)
    assert evaluator.hard._cache_size() == evaluator.soft._cache_size() == 1
    fns = md.method_fns(config)
    for m in config.methods:  # soft_barycenter: computes its own start, all dimensions at once
        direct = [fns[m](h) for h in holey[0]]
        assert gens[m].shape == (1, config.draws, 40, 2)
        np.testing.assert_allclose(gens[m][0], np.stack(direct), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(
            errors[m][0], [md._error(g, truth[0]) for g in direct], rtol=1e-5
        )


def test_missing_data_padded_evaluator_gives_the_unpadded_errors():
    """The sensitivity's buckets: one program for two demo lengths padded to one, the
    errors those of the unpadded demos (float32 rounding), a length required."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import pytest

    from experiments import missing_data as md

    config = md.Config(
        n_steps=40, gestures=("letter_N",), gap_lengths=(5,), fractions=(0.2,), draws=2,
        lasa_shapes=(), sensitivity_steps=(40,), methods=md.THESIS_METHODS,
    )  # fmt: skip
    plain, padded = md.Evaluator(config), md.Evaluator(config, padded=True)
    for T in (30, 40):
        demos = jnp.cumsum(0.05 * jax.random.normal(jax.random.PRNGKey(T), (1, 4, T, 2)), axis=2)
        holey = md._damage(jax.random.PRNGKey(1), demos, 5, 0.2, config.draws)
        ref, _ = plain(holey, np.asarray(md._truth(config, demos[0]))[None])
        truth = np.asarray(md._truth(config, demos[0], 48))[None]
        got, _ = padded(md._pad(holey, 48), truth, length=T)
        for m in md.THESIS_METHODS:
            np.testing.assert_allclose(got[m], ref[m], rtol=1e-5)
    assert padded.hard._cache_size() == 1
    with pytest.raises(ValueError, match="length"):
        padded(md._pad(holey, 48), truth)
    with pytest.raises(ValueError, match="thesis' two|methods"):
        md.Evaluator(md.Config(), padded=True)


def test_lasa_peers_in_a_child_process_give_the_inline_numbers(tmp_path):
    """DMP and ProMP run in a spawned child beside our fits: the same paths as inline."""
    pytest.importorskip("movement_primitives")
    pytest.importorskip("pytransform3d")
    import numpy as np

    from experiments import lasa
    from hrijax.runner import ResultStore
    from tests.tasks.test_lasa import CONFIG, _demos

    f = lasa.task.folds(_demos())
    store = ResultStore(tmp_path, "lasa", {"seed": 0})
    peers = lasa._Peers(CONFIG, store, f, ["a", "b"])
    try:
        assert set(peers.futures) == {"dmp", "promp"}
        for method in ("dmp", "promp"):
            inline, _ = lasa._peer_paths(method, *(np.asarray(a) for a in f), CONFIG)
            child, seconds = peers.result(method, lambda: pytest.fail("not in the child"))
            np.testing.assert_array_equal(child, inline)
            assert seconds > 0
        assert peers.result("dmp", lambda: "inline") == "inline"  # taken once
    finally:
        peers.close()
    assert lasa._Peers(CONFIG, ResultStore(tmp_path, "x", {}, process=(0, 2)), f, []).pool is None
