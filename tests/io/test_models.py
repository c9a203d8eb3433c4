"""Saved models: a round trip for every kind, the header, and broken files."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import control, gmm, io, kalman, soft_dtw
from hrijax.tasks.lift_loop import LiftParams


def _models():
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (60, 3))
    g, _ = gmm.fit_gmm(key, x, 2, max_iter=5)
    tp, _ = gmm.fit_tpgmm(key, jnp.stack([x, x + 1.0]), 2, max_iter=5)
    demos = jnp.stack([jnp.sin(jnp.linspace(0, 3, 20) + 0.1 * i)[:, None] for i in range(3)])
    learned = control.guided_q_learning(key, control.TableLiftEnv(), 20)
    return {
        "gmm": g,
        "tpgmm": tp,
        "gmr": gmm.gmr(g, jnp.linspace(-1, 1, 5), [0], [1, 2]),
        "generalized_trajectory": soft_dtw.generalize(demos),
        "kalman_model": kalman.constant_acceleration_model(dt=1.0, q=1.0, r=70.0),
        "q_learning": learned,
        "lift_params": LiftParams(jnp.asarray(0.45), jnp.asarray(1.0), jnp.asarray(70.0)),
    }


@dataclasses.dataclass(frozen=True)
class _Config:
    n_components: int = 2
    reg: float = 1e-6


def test_round_trip_every_kind(tmp_path):
    for kind, obj in _models().items():
        path = io.save(tmp_path / kind, obj, config=_Config(), units="m")
        assert path.suffix == ".npz"
        back, header = io.load_with_header(path, kind)
        assert type(back) is type(obj), kind
        for a, b in zip(back, obj, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            assert np.asarray(a).dtype == np.asarray(b).dtype
        assert header["kind"] == kind and header["format_version"] == io.FORMAT_VERSION
        assert header["config"] == {"n_components": 2, "reg": 1e-6} and header["units"] == "m"
    q = _models()["q_learning"].q
    io.save(tmp_path / "q.npz", q, kind="q_table", units={"q": "reward"})
    np.testing.assert_array_equal(io.load(tmp_path / "q.npz", "q_table"), q)


def test_saving_wrong_things_raises(tmp_path):
    q = jnp.zeros((3, 3))
    with pytest.raises(TypeError, match="pass kind="):
        io.save(tmp_path / "q", q)
    with pytest.raises(ValueError, match="kind must be one of"):
        io.save(tmp_path / "q", q, kind="tabel")
    with pytest.raises(TypeError, match="saves a GMM"):
        io.save(tmp_path / "q", _models()["tpgmm"], kind="gmm")
    with pytest.raises(TypeError, match="JSON-serializable"):
        io.save(tmp_path / "q", q, kind="q_table", config={"f": object()})


def test_broken_files_name_the_file(tmp_path):
    good = io.save(tmp_path / "g", _models()["gmm"])
    with pytest.raises(ValueError, match=r"holds a 'gmm', not the 'tpgmm'"):
        io.load(good, "tpgmm")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file at all" * 10)
    with pytest.raises(ValueError, match="corrupt.npz is not a readable hrijax model"):
        io.load(corrupt)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated.npz"):
        io.load(truncated)
    plain = tmp_path / "plain.npz"
    np.savez(plain, weights=np.ones(2))
    with pytest.raises(ValueError, match="no hrijax header"):
        io.load(plain)
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays["__header__"]))
    newer = dict(arrays, __header__=np.asarray(json.dumps(dict(header, format_version=99))))
    np.savez(tmp_path / "newer.npz", **newer)
    with pytest.raises(ValueError, match="format version 99.*upgrade hrijax"):
        io.load(tmp_path / "newer.npz")
    arrays.pop("means")
    np.savez(tmp_path / "missing.npz", **arrays)
    with pytest.raises(ValueError, match=r"missing.npz is missing the field\(s\) \['means'\]"):
        io.load(tmp_path / "missing.npz")
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        io.load(tmp_path / "nowhere.npz")


def test_a_loaded_model_predicts_like_the_saved_one(tmp_path):
    g = _models()["gmm"]
    back = io.load(io.save(tmp_path / "g", g), "gmm")
    q = jnp.linspace(-1, 1, 7)
    np.testing.assert_array_equal(
        gmm.gmr(back, q, [0], [1, 2]).mean, gmm.gmr(g, q, [0], [1, 2]).mean
    )
