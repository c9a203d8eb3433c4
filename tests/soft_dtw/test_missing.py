"""Missing data (section 2.5): removal, PCHIP vs scipy, both approaches."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from hrijax import _native
from hrijax.soft_dtw import (
    dtw_distance,
    generalize,
    generalize_interpolated,
    generalize_mdtw,
    generalize_missing,
    missing_mask,
    pchip_fill,
    remove_segments,
)

from .test_pipeline import warped_demos


def runs(mask):
    m = np.r_[0, np.asarray(mask).astype(int), 0]
    d = np.diff(m)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


@pytest.mark.parametrize(
    "T,gap,frac", [(100, 10, 0.2), (100, 20, 0.6), (200, 50, 0.4), (97, 7, 0.33)]
)
def test_missing_mask_exact_fraction_and_largest_gap(T, gap, frac):
    for seed in range(10):
        m = missing_mask(jax.random.PRNGKey(seed), T, gap, frac)
        assert int(m.sum()) == round(frac * T)
        r = runs(m)
        assert r.max() == gap and (r == gap).sum() >= len(r) - 1


def test_missing_mask_deterministic_and_varies_with_key():
    a = missing_mask(jax.random.PRNGKey(1), 100, 10, 0.4)
    b = missing_mask(jax.random.PRNGKey(1), 100, 10, 0.4)
    c = missing_mask(jax.random.PRNGKey(2), 100, 10, 0.4)
    assert bool((a == b).all()) and not bool((a == c).all())


@pytest.mark.parametrize("T,gap,frac", [(250, 50, 0.2), (100, 3, 0.33), (37, 1, 0.5)])
def test_missing_mask_equals_jax_random_choice_and_permutation(T, gap, frac):
    # the mask is compiled once per length (counts traced) but draws the numbers of
    # jax.random.choice / permutation with static counts (the path for long series)
    from hrijax.series import _mask_static

    keys = jax.random.split(jax.random.PRNGKey(T + gap), 64)
    ours = jax.vmap(lambda k: missing_mask(k, T, gap, frac))(keys)
    ref = jax.vmap(lambda k: _mask_static(k, T, round(frac * T), gap))(keys)
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(ref))


def test_remove_segments_blanks_whole_frames(rng):
    x = rng.normal(size=(60, 3)).astype(np.float32)
    y = np.asarray(remove_segments(jax.random.PRNGKey(0), x, 10, 0.5))
    rows = np.isnan(y).any(1)
    assert rows.sum() == 30 and (np.isnan(y).all(1) == rows).all()
    np.testing.assert_array_equal(y[~rows], x[~rows])


def test_pchip_fill_matches_scipy(x64, rng):
    t = np.arange(120)
    for trial in range(5):
        y = np.cumsum(rng.normal(size=120)) + np.sin(t / 7.0)
        y = np.where(np.asarray(missing_mask(jax.random.PRNGKey(trial), 120, 9, 0.4)), np.nan, y)
        known = ~np.isnan(y)
        filled = np.asarray(pchip_fill(y))
        ref = PchipInterpolator(t[known], y[known])(t)
        inner = (t >= t[known][0]) & (t <= t[known][-1])
        np.testing.assert_allclose(filled[inner], ref[inner], atol=1e-10)
        # leading / trailing gaps are held at the nearest known value
        assert np.all(filled[t < t[known][0]] == y[known][0])
        assert np.all(filled[t > t[known][-1]] == y[known][-1])


def test_pchip_fill_small_cases(x64):
    y = np.array([np.nan, 2.0, np.nan, np.nan])
    np.testing.assert_array_equal(np.asarray(pchip_fill(y)), [2.0, 2.0, 2.0, 2.0])
    y = np.array([1.0, np.nan, np.nan, 4.0])
    np.testing.assert_allclose(np.asarray(pchip_fill(y)), [1.0, 2.0, 3.0, 4.0])
    full = np.arange(5.0)
    np.testing.assert_array_equal(np.asarray(pchip_fill(full)), full)
    with pytest.raises(ValueError, match="no known sample"):
        pchip_fill(np.array([[np.nan, 1.0], [np.nan, 2.0]]))


def test_both_approaches_reduce_to_generalize_without_gaps(rng):
    _, demos = warped_demos(rng, n=4, T=40)
    demos = demos.astype(np.float32)
    ref = generalize(demos).trajectory
    np.testing.assert_allclose(generalize_interpolated(demos).trajectory, ref, atol=1e-6)
    np.testing.assert_allclose(generalize_mdtw(demos).trajectory, ref, atol=1e-6)


def holey(demos, gap, frac, seed=0):
    keys = jax.random.split(jax.random.PRNGKey(seed), len(demos))
    return jnp.stack([remove_segments(k, d, gap, frac) for k, d in zip(keys, demos, strict=True)])


def test_error_grows_with_missing_fraction(rng):
    # one draw is noisy (a gap at an end, a changed template); the median of 16 is not
    _, demos = warped_demos(rng, n=5, T=100)
    demos = jnp.asarray(demos.astype(np.float32))
    truth = generalize(demos).trajectory

    def median_error(frac):
        keys = jax.random.split(jax.random.PRNGKey(0), 16 * 5).reshape(16, 5, -1)
        remove = jax.vmap(jax.vmap(lambda k, d: remove_segments(k, d, 10, frac)), (0, None))
        err = jax.jit(
            jax.vmap(lambda h: dtw_distance(generalize_interpolated(h).trajectory, truth))
        )
        return float(jnp.median(err(remove(keys, demos))))

    assert median_error(0.1) < median_error(0.5)


def test_mdtw_output_is_complete_and_aligned_keeps_gaps(rng):
    _, demos = warped_demos(rng, n=4, T=60)
    h = holey(demos.astype(np.float32), 10, 0.4)
    res = generalize_mdtw(h)
    assert np.isfinite(np.asarray(res.trajectory)).all()
    assert np.isnan(np.asarray(res.aligned)).any()
    truth = generalize(demos.astype(np.float32)).trajectory
    assert float(dtw_distance(res.trajectory, truth)) < float(
        dtw_distance(jnp.zeros_like(truth), truth)
    )


@pytest.mark.parametrize("per_dim", [True, False])
def test_generalize_missing_is_both_approaches(rng, per_dim):
    # one template and one set of paths for both: the numbers of the two functions
    _, demos = warped_demos(rng, n=4, T=50)
    h = holey(demos.astype(np.float32), 8, 0.3)
    both = generalize_missing(h, per_dim=per_dim, band=6)
    for ours, ref in (
        (both.interpolation, generalize_interpolated(h, per_dim=per_dim, band=6)),
        (both.mdtw, generalize_mdtw(h, per_dim=per_dim, band=6)),
    ):
        for a, b in zip(ours, ref, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)
    assert np.isnan(np.asarray(both.mdtw.aligned)).any()  # M-DTW keeps the gaps
    assert not np.isnan(np.asarray(both.interpolation.aligned)).any()


def _padded(x, T_pad, value=np.nan):
    pad = np.full((x.shape[0], T_pad - x.shape[1], x.shape[2]), value, x.dtype)
    return np.concatenate([x, pad], 1)


def test_padded_demos_give_the_unpadded_generalizations(rng):
    """``length``: one compile for every demo length up to the padded one; the first
    ``length`` samples those of the unpadded demos (to float32 rounding: XLA may round
    the weighted average's sums differently at another shape), NaN after, the same
    templates; whatever the padding holds."""
    _, demos = warped_demos(rng, n=4, T=40)
    demos = demos.astype(np.float32)
    h = holey(demos, 6, 0.3)
    both = jax.jit(lambda x, n: generalize_missing(x, length=n))
    complete = jax.jit(lambda x, n: generalize(x, length=n))
    tol = {"rtol": 1e-5, "atol": 1e-6}
    for T, fill in ((40, np.nan), (31, np.nan), (24, 7.0)):
        out, ref = both(_padded(h[:, :T], 48, fill), T), generalize_missing(h[:, :T])
        for name in ("interpolation", "mdtw"):
            a, b = getattr(out, name), getattr(ref, name)
            np.testing.assert_allclose(np.asarray(a.trajectory)[:T], b.trajectory, **tol)
            assert np.isnan(np.asarray(a.trajectory)[T:]).all()
            np.testing.assert_array_equal(a.template_index, b.template_index)
        a, b = complete(_padded(demos[:, :T], 48, fill), T), generalize(demos[:, :T])
        np.testing.assert_allclose(np.asarray(a.trajectory)[:T], b.trajectory, **tol)
        np.testing.assert_allclose(np.asarray(a.aligned)[:, :T], b.aligned, **tol)
        np.testing.assert_array_equal(a.template_index, b.template_index)
    assert both._cache_size() == complete._cache_size() == 1
    one = generalize_interpolated(_padded(h[:, :31], 48), length=31).trajectory
    np.testing.assert_allclose(one, both(_padded(h[:, :31], 48), 31).interpolation.trajectory)
    one = generalize_mdtw(_padded(h[:, :31], 48), length=31).trajectory
    np.testing.assert_allclose(one, both(_padded(h[:, :31], 48), 31).mdtw.trajectory)


def test_bad_lengths(rng):
    _, demos = warped_demos(rng, n=3, T=20)
    padded = _padded(demos.astype(np.float32), 24)
    for f in (generalize, generalize_missing, generalize_interpolated, generalize_mdtw):
        for bad in (0, 25, 2.5, np.array([3, 4])):
            with pytest.raises(ValueError, match="length"):
                f(padded, length=bad)
    with pytest.raises(ValueError, match="NaN"):  # NaN before the length: missing data
        generalize(padded, length=21)
    with pytest.raises(ValueError, match="NaN"):  # without a length NaN is not padding
        generalize(padded)
    assert np.isfinite(np.asarray(generalize(padded, length=20).trajectory[:20])).all()


def test_jit_vmap_over_trials(rng):
    _, demos = warped_demos(rng, n=3, T=30)
    batch = jnp.stack([holey(demos.astype(np.float32), 5, 0.3, s) for s in range(3)])
    for f in (generalize_interpolated, generalize_mdtw):
        out = jax.jit(jax.vmap(lambda d, f=f: f(d).trajectory))(batch)
        assert out.shape == (3, 30, 2) and np.isfinite(np.asarray(out)).all()


def test_bad_inputs():
    with pytest.raises(ValueError, match="fraction must lie in"):
        missing_mask(jax.random.PRNGKey(0), 10, 2, 1.0)
    with pytest.raises(ValueError, match="cannot remove"):
        missing_mask(jax.random.PRNGKey(0), 10, 1, 0.9)
    # the thesis' gap-50 row at 20 % needs 250 samples: at 100 the largest gap would be 20
    with pytest.raises(ValueError, match="fewer than one gap of gap_length=50.*at least 250"):
        missing_mask(jax.random.PRNGKey(0), 100, 50, 0.2)
    with pytest.raises(ValueError, match="gap_length=50"):
        remove_segments(jax.random.PRNGKey(0), np.zeros((240, 2)), 50, 0.2)
    assert runs(missing_mask(jax.random.PRNGKey(0), 250, 50, 0.2)).tolist() == [50]
    with pytest.raises(ValueError, match="gap_length must be >= 1"):
        remove_segments(jax.random.PRNGKey(0), np.zeros(10), 0, 0.2)
    with pytest.raises(ValueError, match="no known sample"):
        generalize_interpolated(np.full((3, 5, 1), np.nan))
    demos = np.zeros((3, 12, 1))
    for fn in (generalize_interpolated, generalize_mdtw, generalize_missing):
        with pytest.raises(ValueError, match="smooth_window must be odd"):
            fn(demos, smooth_window=4)


def test_missing_mask_compiles_once_per_bucket_of_lengths():
    from hrijax.series import _mask_core

    before = _mask_core._cache_size()
    for T, gap, frac in [(61, 3, 0.2), (127, 1, 0.1), (250, 50, 0.2), (511, 10, 0.6)]:
        mask = missing_mask(jax.random.PRNGKey(gap), T, gap, frac)
        assert mask.shape == (T,) and int(mask.sum()) == round(frac * T)
        assert runs(mask).max() == gap
    assert _mask_core._cache_size() - before <= 1  # lengths up to 511: one program


def test_banded_generalization_is_the_same_traced_or_static(rng):
    """A Python int band lets the kernel skip the rows outside the band; a traced band
    (under vmap over bands) sweeps them all: the same generalization bit for bit."""
    from hrijax import soft_dtw as sd

    demos = np.cumsum(rng.normal(size=(4, 80, 2)), 1).astype(np.float32)
    demos[1, 20:35] = np.nan
    static = sd.generalize_interpolated(demos, band=6).trajectory
    traced = jax.vmap(lambda b: sd.generalize_interpolated(demos, band=b).trajectory)(
        jnp.asarray([6])
    )[0]
    np.testing.assert_array_equal(static, traced)
    both = sd.generalize_missing(demos, band=6)
    np.testing.assert_allclose(both.interpolation.trajectory, static, rtol=1e-5, atol=1e-6)


def test_dp_runs_change_no_value(rng, monkeypatch):
    """``dp_runs`` (the hard DTWs' runs of anti-diagonals in the XLA loops) is a
    compile/run trade-off only: each run is a loop of its own in the program, and every
    count gives bitwise the same generalizations and distances (float32, the library's
    default); a bad count is an error naming the argument. With the C kernels off (they
    take no runs)."""
    monkeypatch.setattr(_native, "available", lambda *a, **k: False)
    jax.clear_caches()  # programs traced with the C kernels
    demos = jnp.asarray(warped_demos(rng, n=4, T=30)[1], jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    holey = jnp.stack([remove_segments(k, d, 5, 0.3) for k, d in zip(keys, demos, strict=True)])
    x, y = demos[0], demos[1]

    def results(runs):
        return {
            "generalize": generalize(demos, dp_runs=runs).trajectory,
            "mdtw": generalize_mdtw(holey, dp_runs=runs).trajectory,
            "missing": generalize_missing(holey, dp_runs=runs).interpolation.trajectory,
            "distance": dtw_distance(x, y, metric="sqeuclidean", dp_runs=runs),
        }

    def loops(runs):
        program = jax.jit(lambda h: generalize_missing(h, dp_runs=runs).mdtw.trajectory)
        return program.lower(holey).as_text().count("stablehlo.while")

    assert loops(1) < loops(None) < loops(7)
    ref = results(None)
    for runs in (1, 7):
        got = results(runs)
        for name in ref:
            np.testing.assert_array_equal(got[name], ref[name], err_msg=f"{name}, {runs} runs")
    for bad in (0, -2, 1.5, True, "4"):
        with pytest.raises(ValueError, match="dp_runs must be None or an int >= 1"):
            generalize(demos, dp_runs=bad)
        with pytest.raises(ValueError, match="dp_runs"):
            generalize_missing(holey, dp_runs=bad)
    jax.clear_caches()  # and those traced with the XLA loops, for the tests after


@pytest.mark.parametrize(
    "T,gap,frac", [(250, 50, 0.2), (100, 3, 0.33), (12, 3, 0.0), (1700, 40, 0.1)]
)
def test_missing_masks_on_host_are_the_vmapped_masks(T, gap, frac):
    # the grid's batched masks: sliced on the host, the same as a vmap of missing_mask
    # (no mask, the padded program, and the static path past its one sorting round)
    from hrijax.series import _missing_masks_on_host

    keys = jax.random.split(jax.random.PRNGKey(T), 6)
    ours = _missing_masks_on_host(keys, T, gap, frac)
    ref = jax.vmap(lambda k: missing_mask(k, T, gap, frac))(keys)
    assert isinstance(ours, np.ndarray) and ours.shape == (6, T) and ours.dtype == bool
    np.testing.assert_array_equal(ours, np.asarray(ref))
    with pytest.raises(ValueError, match="gap_length"):
        _missing_masks_on_host(keys, 10, 11, 0.2)


def test_missing_mask_without_partitionable_threefry_is_the_static_draw():
    # the padded program relies on draws being prefixes of longer draws; without
    # partitionable threefry the mask falls back to jax.random.choice / permutation
    from hrijax.series import _mask_static, _missing_masks_on_host

    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    with jax.threefry_partitionable(False):
        ours = jax.vmap(lambda k: missing_mask(k, 120, 10, 0.3))(keys)
        ref = jax.vmap(lambda k: _mask_static(k, 120, 36, 10))(keys)
        host = _missing_masks_on_host(keys, 120, 10, 0.3)
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(ref))
    np.testing.assert_array_equal(host, np.asarray(ref))
