"""Cooperative cooking (thesis chapter 5) as a task: bowl prediction and its lead time.

A trial: a subject picks an ingredient (holds ``hold`` s at its spot), carries it to
one of the three bowls along a curved minimum-jerk path and drops it (Fig. 5.6,
setups 1 and 2). The line-fit predictor (5.3.2) runs on the captured hand path from
the pick on; a trial ends in a correct, a wrong or no prediction. Lead time
``t_finish - t_predict`` (eq. 5.1) and lead ``100 (t_finish - t_predict) / t_finish``
(eq. 5.2), with ``t = 0`` at the start of the trial and ``t_finish`` the drop, over
correct predictions only (as the thesis).

- :class:`Config`: the protocol; :func:`sample` -> :class:`Trials` ``(S, N, ...)``;
- :func:`evaluate` ``(trials, d_thresh)`` -> :class:`Outcome`: pure in ``d_thresh``, so
  ``jax.vmap(lambda d: evaluate(trials, d))(thresholds)`` is a sweep compiled once
  (a ``(K,)`` ``d_thresh`` does the same and shares the line fits);
  :func:`evaluate_bayes` the same for the Bayesian goal posterior (beyond the thesis);
  :func:`evaluate_many` runs either on any number of trials and thresholds through the
  programs compiled for a fixed chunk of trials and a few threshold blocks;
- :func:`summarize` -> :class:`Summary`: eqs. 5.1/5.2 and the outcome shares (Tables
  5.1/5.2), per subject and across subjects.

Positions in metres, times in seconds.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random
from hrijax import intent as I
from hrijax._parallel import in_chunks
from hrijax._xla import single_run_jit
from hrijax.sim.subjects import SETUPS, default_cook_subjects, random_cook_subjects, transfer
from hrijax.tasks._common import pick_subjects

__all__ = [
    "Config",
    "Measures",
    "Outcome",
    "Summary",
    "Trials",
    "drop_point",
    "evaluate",
    "evaluate_bayes",
    "evaluate_many",
    "sample",
    "summarize",
]


@dataclasses.dataclass(frozen=True)
class Config:
    """The cooking protocol (5.3-5.5). Lengths in m, times in s.

    n_steps: samples per trial at ``dt`` (20 Hz capture). hold: the pick's hold at the
    ingredient. capture_noise: std per axis. drop_height / drop_spread: the hand
    releases above the bowl's opening, not at its centre (our reading; the thesis
    does not say). min_motion: "significant motion" over the ``window`` (3) positions.
    dims: where the line fit measures the bowl's distance: ``(0, 1)`` the table plane
    (default; the thesis' bowls sit on a table) or ``(0, 1, 2)`` in 3-D.

    Ours, not the thesis': ``drop_height``, ``drop_spread``, ``min_motion``, the
    per-bowl "ahead" test (the thesis' "directional constraint"), ``dt`` (20 Hz) and
    ``hold``.
    """

    n_steps: int = 120
    dt: float = 0.05
    hold: float = 1.0
    capture_noise: float = 0.001
    drop_height: float = 0.10
    drop_spread: float = 0.03
    min_motion: float = 0.01
    window: int = 3
    dims: tuple[int, ...] = (0, 1)

    def validate(self):
        if tuple(self.dims) not in ((0, 1), (0, 1, 2)):
            raise ValueError(f"config key 'dims' must be [0, 1] or [0, 1, 2], got {self.dims}")
        if self.n_steps < self.window or self.window < 2:
            raise ValueError("config keys window >= 2 and n_steps >= window required")
        if self.dt <= 0 or self.hold < 0:
            raise ValueError("config keys dt > 0 and hold >= 0 (s) required")
        if min(self.capture_noise, self.drop_height, self.drop_spread, self.min_motion) < 0:
            raise ValueError(
                "config keys capture_noise, drop_height, drop_spread, min_motion must be >= 0"
            )


class Trials(NamedTuple):
    """Transfers of ``S`` subjects x ``N`` trials.

    paths ``(S, N, T, 3)`` captured hand positions (m); target ``(S, N)`` the bowl
    the hand drops into; pick / drop ``(S, N)`` the first moving step and the step
    after the last (the drop); bowls ``(S, N, B, 3)`` the bowl positions (m); dt
    ``(S, N)`` the sampling period (s).
    """

    paths: jax.Array
    target: jax.Array
    pick: jax.Array
    drop: jax.Array
    bowls: jax.Array
    dt: jax.Array


def drop_point(config: Config, key, bowl):
    """Where the hand releases: ``drop_height`` above ``bowl (3,)``, ``drop_spread``
    (std per horizontal axis) around it."""
    return _drop(key, bowl, config.drop_spread, config.drop_height)


def _drop(key, bowl, spread, height):
    xy = spread * _random.normal(key, (2,))
    return bowl + jnp.concatenate([xy, jnp.reshape(jnp.asarray(height, xy.dtype), (1,))])


def sample(
    key, config: Config, n_subjects: int, n_trials: int, *, setup: int = 1, subjects=None
) -> Trials:
    """Random transfers (ingredient spot and bowl uniform) in kitchen ``setup`` (Fig. 5.6).

    ``subjects``: None (random, drawn with ``fold_in(key, 1)``), ``"default"`` (the
    five default subjects) or a stacked ``CookSubject``; the first ``n_subjects`` are
    used.
    """
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {sorted(SETUPS)}, got {setup!r}")
    subjects = pick_subjects(
        key, config, n_subjects, n_trials, subjects, (default_cook_subjects, random_cook_subjects)
    )
    bowls = jnp.asarray(SETUPS[setup]["bowls"])
    shape = (n_subjects, n_trials)
    M = n_subjects * n_trials
    keys = _random.split(key, M)  # trial (s, n) is row s * n_trials + n
    # the glue on the host (NumPy): as eager JAX ops each compiled a program per shape
    trial_subjects = jax.tree.map(lambda a: np.repeat(np.asarray(a), n_trials, axis=0), subjects)
    settings = (
        config.n_steps, config.dt, config.hold, jnp.asarray(config.drop_spread),
        jnp.asarray(config.drop_height), jnp.asarray(config.capture_noise),
    )  # fmt: skip
    spots = jnp.asarray(SETUPS[setup]["ingredients"])
    # every trial-set size through the one program compiled for _CHUNK trials
    paths, target, pick, drop = (
        np.asarray(a).reshape(*shape, *a.shape[1:])
        for a in in_chunks(
            lambda k, s: _sample_chunk(k, s, bowls, spots, *settings),
            _CHUNK,
            keys,
            trial_subjects,
        )
    )
    host = np.broadcast_to(np.asarray(bowls), (*shape, *bowls.shape))
    return Trials(
        *jax.device_put((paths, target, pick, drop, host)),
        jax.device_put(np.full(shape, config.dt, paths.dtype)),
    )


_CHUNK = 256  # trials per call of the compiled sampler


@partial(jax.jit, static_argnums=(4, 5, 6))
def _sample_chunk(keys, subjects, bowls, spots, n_steps, dt, hold, spread, height, noise):
    """:func:`sample`'s trials for ``keys (C, 2)`` and each trial's subject (a
    ``CookSubject`` with leading axis ``C``): one compile per timing; the layout and
    the release and capture settings traced (both setups and a drop-height sweep
    reuse it)."""

    def one(k, s):
        k_spot, k_bowl, k_move, k_cap, k_drop = jax.random.split(k, 5)
        spot = jax.random.randint(k_spot, (), 0, spots.shape[0])
        bowl = jax.random.randint(k_bowl, (), 0, bowls.shape[0])
        goal = _drop(k_drop, bowls[bowl], spread, height)
        tr = transfer(k_move, s, spots[spot], goal, n_steps=n_steps, dt=dt, hold=hold)
        path = tr.path + noise * jax.random.normal(k_cap, tr.path.shape)
        T = tr.moving.shape[0]
        return path, bowl, jnp.argmax(tr.moving), T - jnp.argmax(tr.moving[::-1])

    return jax.vmap(one)(keys, subjects)


class Outcome(NamedTuple):
    """Per trial ``(S, N)`` (``(S, N, K)`` for ``K`` thresholds evaluated together):

    step: the first prediction's step (-1: none); bowl: its bowl (-1: none);
    correct, wrong: bool; lead: eq. 5.1 lead time (s), NaN unless correct;
    lead_pct: eq. 5.2 (%), NaN unless correct.
    """

    step: jax.Array
    bowl: jax.Array
    correct: jax.Array
    wrong: jax.Array
    lead: jax.Array
    lead_pct: jax.Array


def _score(step, bowl, target, drop, dt):
    """Outcome of one trial's first prediction(s) ``step, bowl`` (scalars or ``(K,)``)."""
    made = step >= 0
    correct = made & (bowl == target)
    t_finish = drop.astype(dt.dtype) * dt  # t = 0 at the trial start
    lead = jnp.where(correct, (drop - step).astype(dt.dtype) * dt, jnp.nan)
    return Outcome(step, bowl, correct, made & ~correct, lead, 100 * lead / t_finish)


def _per_trial(fn, trials: Trials):
    def one(path, target, pick, drop, bowls, dt):
        step, bowl = fn(path, bowls, pick, drop)
        return _score(step, bowl, target, drop, dt)

    return jax.vmap(jax.vmap(one))(*trials)


def evaluate(
    trials: Trials, d_thresh, *, min_motion: float = 0.01, window: int = 3, dims=(0, 1)
) -> Outcome:
    """The line-fit predictor (5.3.2) on every trial, predictions from the pick to the drop.

    Args:
      trials: :class:`Trials`. d_thresh: distance threshold (m), a scalar (traceable:
        vmap over it) or ``(K,)`` thresholds sharing the line fits.
      min_motion: "significant motion" (m over the window). window: positions per fit.
      dims: ``(0, 1)`` distances in the table plane (default) or ``(0, 1, 2)`` in 3-D.
    """

    def fn(path, bowls, pick, drop):
        fp = I.first_prediction(
            path, bowls, d_thresh, start=pick, stop=drop, min_motion=min_motion, window=window,
            dims=dims,
        )  # fmt: skip
        return fp.step, fp.bowl

    return _per_trial(fn, trials)


def evaluate_bayes(
    trials: Trials, threshold, *, beta: float = 50.0, dims=(0, 1, 2), model: str = "direction"
) -> Outcome:
    """The Bayesian goal posterior (:func:`~hrijax.intent.bowl_posterior`, beyond the
    thesis): the first step whose posterior exceeds ``threshold`` (scalar or ``(K,)``)."""
    th = jnp.asarray(threshold)

    def fn(path, bowls, pick, drop):
        post = I.bowl_posterior(path, bowls, beta=beta, start=pick, dims=dims, model=model)
        first = lambda t: I.first_confident(post, t, stop=drop)  # noqa: E731
        return jax.vmap(first)(th) if th.ndim == 1 else first(th)

    return _per_trial(fn, trials)


PREDICTORS = ("line", "bayes")
EVAL_CHUNK = 256  # trials per call of evaluate_many's program
MIN_THRESHOLDS = 8  # thresholds per call at least (padded to a power of two)


def evaluate_many(
    trials: Trials,
    thresholds,
    *,
    predictor: str = "line",
    chunk: int = EVAL_CHUNK,
    min_block: int = MIN_THRESHOLDS,
    **settings,
) -> Outcome:
    """:func:`evaluate` (``predictor="line"``) or :func:`evaluate_bayes` (``"bayes"``)
    at ``thresholds`` (a scalar or ``(K,)``), called on ``chunk`` trials at a time with
    the thresholds padded (by repeating the last) to the next power of two, at least
    ``min_block``: every trial set runs through the one program compiled for its
    ``settings`` (the predictor's keywords: ``min_motion``, ``window``, ``dims``;
    ``beta``, ``dims``, ``model``; ``beta`` is traced) and its threshold block, and any
    number of thresholds through a few blocks (1-8, 9-16, 17-32, ...: a block costs
    its size in the run, so they stay small). A trial's outcome at a threshold depends
    on nothing else, so this is one call's outcome, the padding dropped again. Not
    traceable (a loop of calls); for a sweep inside your own program use the
    predictors themselves.

    Returns the :class:`Outcome` as NumPy arrays, ``(S, N)`` for a scalar threshold,
    else ``(S, N, K)``.
    """
    if predictor not in PREDICTORS:
        raise ValueError(f"predictor must be one of {PREDICTORS}, got {predictor!r}")
    for name, v in (("chunk", chunk), ("min_block", min_block)):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    th = np.asarray(thresholds, dtype=jnp.result_type(float))
    if th.ndim > 1 or th.size == 0:
        raise ValueError(f"thresholds must be a scalar or (K,) with K >= 1, got shape {th.shape}")
    flat = th.reshape(-1)
    block = max(int(min_block), 1 << (flat.size - 1).bit_length())
    padded = np.concatenate([flat, np.repeat(flat[-1:], block - flat.size)])
    if predictor == "line" and "beta" in settings:
        raise ValueError("beta is the Bayesian predictor's setting, not the line fit's")
    beta = np.asarray(settings.pop("beta", 50.0), dtype=th.dtype)
    S, N = np.shape(trials.target)
    rows = [np.asarray(a).reshape(S * N, *np.shape(a)[2:]) for a in trials]
    static = (predictor, tuple(sorted((k, _hashable(v)) for k, v in settings.items())))
    outcome = in_chunks(lambda *r: _chunk_outcome(Trials(*r), padded, beta, *static), chunk, *rows)
    shape = (S, N) if th.ndim == 0 else (S, N, flat.size)
    index = (slice(None), 0) if th.ndim == 0 else (slice(None), slice(0, flat.size))
    return Outcome(*(np.asarray(a)[index].reshape(shape) for a in outcome))


def _hashable(v):
    return tuple(v) if isinstance(v, (list, tuple, np.ndarray)) else v


@partial(jax.jit, static_argnums=(3, 4))
def _chunk_outcome(rows: Trials, thresholds, beta, predictor: str, settings: tuple):
    """:func:`evaluate_many`'s program: the outcomes ``(C, K)`` of ``rows`` (trials
    with one leading axis ``C``)."""
    trials = jax.tree.map(lambda a: a[None], rows)
    if predictor == "line":
        out = evaluate(trials, thresholds, **dict(settings))
    else:
        out = evaluate_bayes(trials, thresholds, beta=beta, **dict(settings))
    return jax.tree.map(lambda a: a[0], out)


class Measures(NamedTuple):
    """Tables 5.1/5.2's columns: correct / none / wrong (% of trials), lead (s, eq. 5.1)
    and lead (%, eq. 5.2) over correct predictions (NaN where there is none)."""

    correct: jax.Array
    none: jax.Array
    wrong: jax.Array
    lead: jax.Array
    lead_pct: jax.Array


class Summary(NamedTuple):
    """``per_subject`` :class:`Measures` ``(S, ...)``; their ``mean`` and ``std`` across
    subjects (NaN-skipping for the lead)."""

    per_subject: Measures
    mean: Measures
    std: Measures


# one program per shape, not one per eager op (each compiles on its own); a few means
# a call: LLVM's lowest level (hrijax._xla.single_run_jit) compiles it in half the time
@single_run_jit
def summarize(outcome: Outcome) -> Summary:
    """Pool an :class:`Outcome` with leading ``(S, N)`` axes over trials, then subjects.

    For a vmapped sweep (leading axis ``K``), ``jax.vmap(summarize)(outcomes)``.
    """
    correct, wrong = jnp.asarray(outcome.correct), jnp.asarray(outcome.wrong)
    none = ~(correct | wrong)
    per = Measures(
        100 * jnp.mean(correct, 1),
        100 * jnp.mean(none, 1),
        100 * jnp.mean(wrong, 1),
        jnp.nanmean(outcome.lead, 1),
        jnp.nanmean(outcome.lead_pct, 1),
    )
    return Summary(
        per,
        Measures(*(jnp.nanmean(m, 0) for m in per)),
        Measures(*(jnp.nanstd(m, 0) for m in per)),
    )
