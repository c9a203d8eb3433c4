"""The chapter 2 pipeline: template, warp, eq. 2.8, low-pass filter, generalize."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax.soft_dtw import (
    dtw,
    dtw_distance,
    generalize,
    moving_average,
    select_template,
    time_normalize,
    warp_to,
    weighted_average,
)


def warped_demos(rng, n=5, T=80, d=2):
    """Demos of one base curve under random monotone time warps and small noise."""
    t = np.linspace(0, 1, T)
    base = np.stack([np.sin(2 * np.pi * t), np.cos(np.pi * t) * t], -1)[:, :d]
    demos = []
    for _ in range(n):
        a = rng.uniform(0.6, 1.6)
        warp = t**a
        demos.append(np.stack([np.interp(warp, t, base[:, k]) for k in range(d)], -1))
    demos = np.stack(demos) + rng.normal(scale=0.005, size=(n, T, d))
    return base, demos


def test_select_template_is_argmin_of_summed_distances(x64, rng):
    xs = rng.normal(size=(6, 12, 2))
    sums = [sum(float(dtw_distance(xs[i], xs[j])) for j in range(6)) for i in range(6)]
    assert int(select_template(xs)) == int(np.argmin(sums))


def test_warp_to_averages_many_to_one(x64):
    template = np.zeros((3, 1))
    x = np.array([[1.0], [2.0], [3.0], [10.0]])
    path = np.array([[0, 0], [0, 1], [1, 2], [2, 3], [-1, -1]])
    np.testing.assert_allclose(np.asarray(warp_to(template, x, path))[:, 0], [1.5, 3.0, 10.0])


def test_warp_to_identity_on_self(rng):
    x = rng.normal(size=(20, 2)).astype(np.float32)
    res = dtw(x, x)
    np.testing.assert_allclose(np.asarray(warp_to(x, x, res.path)), x)


def test_weighted_average_is_eq_2_8(x64, rng):
    a = rng.normal(size=(5, 30, 2))
    mu = a.mean(0)
    w = 1.0 / ((a - mu) ** 2 + 1e-3)
    ref = (w * a).sum(0) / w.sum(0)
    np.testing.assert_allclose(np.asarray(weighted_average(a, eps=1e-3)), ref, rtol=1e-12)
    # two demos sit symmetrically around the mean: eps keeps it finite and it is the mean
    two = a[:2]
    np.testing.assert_allclose(np.asarray(weighted_average(two)), two.mean(0), rtol=1e-9)
    # identical demos: the mean exactly, no NaN
    same = np.repeat(a[:1], 4, axis=0)
    np.testing.assert_allclose(np.asarray(weighted_average(same)), a[0], rtol=1e-12)


def test_weighted_average_skips_missing(x64, rng):
    a = rng.normal(size=(3, 10, 1))
    a[0, 2] = np.nan
    a[:, 5] = np.nan
    out = np.asarray(weighted_average(a))
    ref = np.asarray(weighted_average(a[1:]))
    assert out[2, 0] == pytest.approx(ref[2, 0])
    assert np.isnan(out[5, 0]) and np.isfinite(np.delete(out, 5, axis=0)).all()


def test_moving_average_matches_numpy(x64, rng):
    x = rng.normal(size=(25, 2))
    w = 5
    ones = np.ones(w)
    counts = np.convolve(np.ones(25), ones, mode="same")
    ref = np.stack([np.convolve(x[:, k], ones, mode="same") / counts for k in range(2)], -1)
    np.testing.assert_allclose(np.asarray(moving_average(x, w)), ref, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(moving_average(x[:, 0], 1)), x[:, 0])
    c = np.full((9, 1), 3.0)
    np.testing.assert_allclose(np.asarray(moving_average(c, 7)), c)  # ends not pulled to 0


def test_moving_average_of_a_padded_series_is_the_short_ones(rng):
    """``_moving_average(x, w, length)`` (the padded samplers' filter, ``length``
    traced): its first ``length`` samples are ``moving_average(x[:length], w)``."""
    from hrijax.series import _moving_average

    x = jnp.asarray(rng.normal(size=(40, 3)), jnp.float32)
    padded = jax.jit(_moving_average, static_argnums=1)
    for n, w in ((40, 5), (23, 5), (7, 9), (2, 3)):
        out = np.asarray(padded(x, w, n))
        assert np.isfinite(out).all()
        np.testing.assert_allclose(out[:n], moving_average(x[:n], w), rtol=1e-5, atol=1e-6)


def test_time_normalize_matches_interp(x64, rng):
    x = rng.normal(size=(37, 2))
    out = np.asarray(time_normalize(x, 100))
    s = np.linspace(0, 36, 100)
    ref = np.stack([np.interp(s, np.arange(37), x[:, k]) for k in range(2)], -1)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    padded = np.concatenate([x, np.zeros((10, 2))])
    np.testing.assert_allclose(np.asarray(time_normalize(padded, 100, length=37)), ref, atol=1e-12)


@pytest.mark.parametrize("per_dim", [True, False])
def test_generalize_recovers_base_better_than_plain_mean(rng, per_dim):
    base, demos = warped_demos(rng)
    res = generalize(demos.astype(np.float32), per_dim=per_dim, smooth_window=3)
    assert res.trajectory.shape == base.shape
    assert res.aligned.shape == demos.shape
    assert res.template_index.shape == ((2,) if per_dim else (1,))
    ours = float(dtw_distance(res.trajectory, base))
    plain = float(dtw_distance(demos.mean(0), base))
    assert ours < 0.6 * plain
    # aligned demos are closer to each other than the raw ones (Fig. 2.6 vs 2.4)
    assert float(jnp.var(res.aligned, axis=0).mean()) < 0.5 * float(demos.var(0).mean())


def test_generalize_jit_vmap_over_sets(rng):
    sets = np.stack([warped_demos(rng, n=3, T=30)[1] for _ in range(4)]).astype(np.float32)
    f = jax.jit(jax.vmap(lambda d: generalize(d).trajectory))
    out = f(sets)
    assert out.shape == (4, 30, 2)
    np.testing.assert_allclose(out[1], generalize(sets[1]).trajectory, atol=1e-6)


def test_bad_inputs():
    with pytest.raises(ValueError, match="at least 2 series"):
        generalize(np.zeros((1, 10, 2)))
    with pytest.raises(ValueError, match="smooth_window must be odd"):
        generalize(np.zeros((3, 10, 2)), smooth_window=4)
    with pytest.raises(ValueError, match="eps must be > 0"):
        weighted_average(np.zeros((3, 10, 2)), eps=0.0)
    with pytest.raises(ValueError, match="window must be an integer"):
        moving_average(np.zeros(10), 2.5)
    with pytest.raises(ValueError, match="demos contains NaN"):
        generalize(np.full((3, 10, 2), np.nan))
    with pytest.raises(ValueError, match="path must have shape"):
        warp_to(np.zeros((3, 1)), np.zeros((3, 1)), np.zeros(4, int))
