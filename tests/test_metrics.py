"""Trajectory measures against similaritymeasures (DTW, Frechet) and by hand (SEA, RMSE)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import metrics, soft_dtw


def _curves(rng, T=40, d=2):
    t = np.linspace(0, 1, T)[:, None]
    a = np.concatenate([np.cos(3 * t), np.sin(2 * t), t], 1)[:, :d] + 0.05 * rng.normal(size=(T, d))
    b = a + 0.2 * rng.normal(size=(T, d)).cumsum(0) / np.sqrt(T)
    return a, b


def _shoelace_sea(r, y):
    total = 0.0
    for t in range(len(r) - 1):
        pts = [r[t], r[t + 1], y[t + 1], y[t]]
        s = sum(pts[i][0] * pts[(i + 1) % 4][1] - pts[(i + 1) % 4][0] * pts[i][1] for i in range(4))
        total += abs(s) / 2
    return total


def test_dtw_and_frechet_match_similaritymeasures(x64, rng):
    sm = pytest.importorskip("similaritymeasures")
    for d in (2, 3):
        a, b = _curves(rng, d=d)
        np.testing.assert_allclose(metrics.dtw_distance(a, b), sm.dtw(a, b)[0], rtol=1e-12)
        np.testing.assert_allclose(
            metrics.frechet_distance(a, b), sm.frechet_dist(a, b), rtol=1e-12
        )
    a, b = _curves(rng, T=25)
    c = b[:17]  # unequal lengths
    np.testing.assert_allclose(metrics.frechet_distance(a, c), sm.frechet_dist(a, c), rtol=1e-12)


def test_sea_and_rmse_by_hand(x64, rng):
    a, b = _curves(rng)
    np.testing.assert_allclose(metrics.swept_error_area(a, b), _shoelace_sea(a, b), rtol=1e-12)
    np.testing.assert_allclose(
        metrics.rmse(a, b), np.sqrt(np.mean(np.sum((a - b) ** 2, 1))), rtol=1e-12
    )
    # a unit square swept by two parallel unit segments
    r = np.array([[0.0, 0.0], [1.0, 0.0]])
    y = np.array([[0.0, 1.0], [1.0, 1.0]])
    np.testing.assert_allclose(metrics.swept_error_area(r, y), 1.0)
    assert float(metrics.swept_error_area(a, a)) == 0.0


def test_trajectory_errors_vmaps_and_agrees(x64, rng):
    pairs = [_curves(np.random.default_rng(s)) for s in range(4)]
    R = jnp.asarray(np.stack([p[0] for p in pairs]))
    Y = jnp.asarray(np.stack([p[1] for p in pairs]))
    out = jax.jit(jax.vmap(metrics.trajectory_errors))(R, Y)
    for i, (a, b) in enumerate(pairs):
        np.testing.assert_allclose(out.rmse[i], metrics.rmse(a, b), rtol=1e-12)
        np.testing.assert_allclose(out.sea[i], metrics.swept_error_area(a, b), rtol=1e-12)
        np.testing.assert_allclose(out.dtw[i], soft_dtw.dtw_distance(a, b), rtol=1e-12)
        np.testing.assert_allclose(out.frechet[i], metrics.frechet_distance(a, b), rtol=1e-12)
    three = metrics.trajectory_errors(*_curves(rng, d=3))
    assert np.isnan(float(three.sea)) and np.isfinite(float(three.frechet))


def test_frechet_properties(x64, rng):
    a, b = _curves(rng)
    f = float(metrics.frechet_distance(a, b))
    assert f == pytest.approx(float(metrics.frechet_distance(b, a)))
    assert float(metrics.frechet_distance(a, a)) == 0.0
    # at least the end-point gaps, at most the time-aligned maximum gap
    assert f >= max(np.linalg.norm(a[0] - b[0]), np.linalg.norm(a[-1] - b[-1])) - 1e-12
    assert f <= np.max(np.linalg.norm(a - b, axis=1)) + 1e-12


def test_bad_inputs(rng):
    a, b = _curves(rng)
    with pytest.raises(ValueError, match="same shape"):
        metrics.rmse(a, b[:-1])
    with pytest.raises(ValueError, match="2-D curves"):
        metrics.swept_error_area(np.c_[a, a[:, :1]], np.c_[b, b[:, :1]])
    with pytest.raises(ValueError, match="NaN"):
        metrics.trajectory_errors(a, np.where(b > 0.5, np.nan, b))
    with pytest.raises(ValueError, match="same number of dimensions"):
        metrics.frechet_distance(a, b[:, :1])
