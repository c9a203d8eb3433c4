"""The human-robot table lift (thesis chapter 4) as a task: trials, the closed loop, RMSE.

The task API (as every module of :mod:`hrijax.tasks`):

- :class:`Config`: the thesis protocol (100 ms periods, phi 0.45, R = 70 mm^2, ...).
- :func:`sample` ``(key, config, n_subjects, n_trials) -> Trials``: intended lifts of
  simulated subjects, ``(S, N, T)`` mm.
- :func:`evaluate` ``(trials, q_table, params, ...) -> Outcome``: the closed loop run
  on every trial; pure, so ``jax.vmap`` over ``params`` is a phi / Q / R sweep.
- :func:`summarize` ``(outcome) -> Summary``: RMSE per subject (Table 4.1), spreads.

The closed loop itself (:func:`lift_trial`, :func:`lift_arm`) is
:mod:`hrijax.tasks.lift_loop`, re-exported here. Heights in mm.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax

from hrijax import _random
from hrijax import kalman as K
from hrijax._xla import single_run_jit
from hrijax.control import (
    LearningResult,
    TableLiftEnv,
    convergence_iteration,
    epsilon_greedy_q_learning,
    guided_q_learning,
)
from hrijax.sim.subjects import (
    LiftSubject,
    default_lift_subjects,
    human_hand_step,
    intended_lift,
    random_lift_subjects,
)
from hrijax.tasks._common import pick_subjects
from hrijax.tasks.lift_loop import LiftArm, LiftParams, LiftTrace, lift_arm, lift_trial

__all__ = [
    "Config",
    "LiftArm",
    "LiftParams",
    "LiftTrace",
    "Outcome",
    "Policies",
    "Summary",
    "Trials",
    "confidence_drop",
    "evaluate",
    "calibrate_speed",
    "human_human",
    "learn_policy",
    "lift_arm",
    "lift_trial",
    "outcome",
    "sample",
    "summarize",
    "trace",
    "traces",
    "tune",
]


@dataclasses.dataclass(frozen=True)
class Config:
    """The table-lift protocol (thesis 4.4-4.5). Heights in mm, one step per period.

    n_steps: 100 ms control periods per trial. phi: forgetting factor of eq. 4.9
    (thesis 0.45). q: the filter's process noise, mm^2/step^4 (the thesis gives none;
    our choice). r: its measurement noise, mm^2 (the thesis' 0.7 read as cm^2).
    obs_noise: capture noise std, mm. irregular: trials pause mid-lift (Fig. 4.7).
    alpha, gamma: Q-learning (4.4.1). q_iterations: Q-learning steps per run.
    speed: how fast the subjects lift, a factor on their lift rate (their
      ``lift_time`` divided by it); :func:`calibrate_speed` sets it so that two
      simulated humans match a measured human-human RMSE (the thesis': 6.531 mm).
    actuation_delay: periods between the robot's command and its arm acting on it.
    """

    n_steps: int = 120
    phi: float = 0.45
    q: float = 1.0
    r: float = 70.0
    obs_noise: float = 1.0
    irregular: bool = False
    alpha: float = 0.9
    gamma: float = 0.2
    q_iterations: int = 200
    speed: float = 1.0
    actuation_delay: int = 0

    def validate(self):
        if not self.speed > 0:
            raise ValueError(f"config key 'speed' must be > 0, got {self.speed}")
        if not isinstance(self.actuation_delay, int) or self.actuation_delay < 0:
            raise ValueError(
                f"config key 'actuation_delay' must be an int >= 0 periods, got "
                f"{self.actuation_delay!r}"
            )
        K.check_phi(self.phi)
        if self.q < 0 or self.r <= 0:
            raise ValueError("config keys q >= 0 and r > 0 required (mm^2)")
        if self.n_steps < 2 or self.q_iterations < 1:
            raise ValueError("config keys n_steps >= 2 and q_iterations >= 1 required")
        if self.obs_noise < 0:
            raise ValueError(f"config key 'obs_noise' must be >= 0 mm, got {self.obs_noise}")

    @property
    def params(self) -> LiftParams:
        """The hand-tuned :class:`LiftParams` ``(phi, q, r)`` of this protocol."""
        return LiftParams(self.phi, self.q, self.r)


class Trials(NamedTuple):
    """Lift trials of ``S`` subjects x ``N`` trials.

    intended: ``(S, N, T)`` each subject's intended height, mm.
    keys: ``(S, N, 2)`` the per-trial ``jax.random`` keys (capture noise).
    subjects: the stacked :class:`~hrijax.sim.subjects.LiftSubject`, leaves ``(S,)``.
    obs_noise: ``(S, N)`` capture noise std, mm.
    """

    intended: jax.Array
    keys: jax.Array
    subjects: LiftSubject
    obs_noise: jax.Array


def sample(
    key, config: Config, n_subjects: int, n_trials: int, *, subjects=None, speed=None
) -> Trials:
    """Intended lifts for ``n_subjects`` x ``n_trials`` (thesis Table 4.1: 5 x 10).

    Args:
      key: ``jax.random`` key. config: :class:`Config` (``n_steps``, ``irregular``,
        ``obs_noise``).
      subjects: None (random subjects from ``random_lift_subjects(fold_in(key, 1))``),
        ``"default"`` (the five of Table 4.1) or a stacked ``LiftSubject``; the
        first ``n_subjects`` are used.
      speed: overrides ``config.speed`` (may be traced, e.g. by :func:`calibrate_speed`).
    Each trial's key makes its intended lift and, in :func:`evaluate`, its capture noise.
    """
    subjects = pick_subjects(
        key, config, n_subjects, n_trials, subjects, (default_lift_subjects, random_lift_subjects)
    )
    speed = config.speed if speed is None else speed
    shape = (n_subjects, n_trials)
    profile = (config.n_steps, config.irregular)
    return _sample_core(key, subjects, speed, config.obs_noise, shape, *profile)


@single_run_jit(static_argnames=("shape", "n_steps", "irregular"))
def _sample_core(key, subjects, speed, obs_noise, shape, n_steps, irregular) -> Trials:
    """:func:`sample` after picking the subjects: one program (eagerly, hundreds of ops;
    only the shapes and the profile are static, so every speed shares it), compiled at
    LLVM's lowest level (:func:`hrijax._xla.single_run_jit`; the table lift's three
    sampler programs 8.0 -> 2.6 s; nested in a jit, as in :func:`calibrate_speed`, it
    is part of that program)."""
    subjects = subjects._replace(lift_time=subjects.lift_time / speed)
    keys = jax.random.split(key, shape[0] * shape[1]).reshape(*shape, -1)

    def one(k, s):
        return 1e3 * intended_lift(k, s, n_steps=n_steps, irregular=irregular)

    z = jax.vmap(lambda ks, s: jax.vmap(lambda k: one(k, s))(ks))(keys, subjects)
    noise = jnp.full(shape, obs_noise, z.dtype)
    return Trials(z, keys, subjects, noise)


class Outcome(NamedTuple):
    """Per trial ``(S, N)``: ``rmse`` of ``|Z1 - Z2|`` (mm) and its ``max_error`` (mm)."""

    rmse: jax.Array
    max_error: jax.Array


def _outcome(z1, z2):
    err = jnp.abs(z1 - z2)
    return Outcome(jnp.sqrt(jnp.mean(err**2, -1)), jnp.max(err, -1))


def evaluate(
    trials: Trials,
    q_table,
    params: LiftParams,
    *,
    arm: LiftArm | None = None,
    predict: bool = True,
    relax: float = 0.0,
    confidence_kind: str = "thesis",
    actuation_delay: int = 0,
    oracle: bool = False,
    max_delay: int | None = None,
) -> Outcome:
    """Run the closed loop (:func:`lift_trial`) on every trial.

    Pure in ``q_table`` and ``params``: ``jax.vmap(lambda p: evaluate(trials, q,
    LiftParams(p, 1.0, 70.0)))(phis)`` is a phi sweep compiled once. ``arm``:
    :func:`lift_arm` for the Nao in MJX, None for an ideal arm. ``predict=False``:
    the reactive controller alone (Table 4.1's "without prediction").
    ``actuation_delay``, ``oracle``, ``max_delay``, ``confidence_kind``: as
    :func:`lift_trial` (``predict``, ``oracle``, ``actuation_delay`` and
    ``confidence_kind`` may be traced: one compile for every variant). The whole
    traces of the same loops: :func:`traces`.
    """
    return outcome(
        traces(
            trials, q_table, params, arm=arm, predict=predict, relax=relax,
            confidence_kind=confidence_kind, actuation_delay=actuation_delay, oracle=oracle,
            max_delay=max_delay,
        )
    )  # fmt: skip


def traces(trials: Trials, q_table, params: LiftParams, **kw) -> LiftTrace:
    """The whole :class:`LiftTrace` of every trial, each field ``(S, N, T)``: the
    closed loops of :func:`evaluate` (keyword arguments as :func:`lift_trial`), whose
    :class:`Outcome` is :func:`outcome` of these. One compiled program gives a sweep's
    measures and any trial's trace (:func:`trace` compiles the loop of one trial).

    The ``S x N`` trials run as one batch (:func:`_per_trial`): Table 4.1's program (5
    x 10 trials, the MJX arm) traced and lowered in 3.1-3.2 s instead of 5.8-6.2 (a
    ``vmap`` per axis batched the scan's body, the MJX step inside, twice), compiled in
    5.2-5.4 instead of 4.6-4.7 s and ran in 0.43 instead of 0.49 s a call; its RMSEs the
    same to 1e-6 mm."""

    def trial(k, z, s, noise):
        return lift_trial(k, z, s, q_table, params, obs_noise=noise, **kw)

    return _per_trial(trial, trials, trials.obs_noise)


def _per_trial(fn, trials: Trials, *extra):
    """``fn(key, intended, subject, *extra)`` on every trial, outputs ``(S, N, ...)``,
    as one ``vmap`` over the ``S x N`` trials (each subject repeated for its trials;
    ``extra`` leaves ``(S, N, ...)``), not a ``vmap`` per axis: each level of ``vmap``
    batches the body of a scan in ``fn`` once more."""
    S, N = trials.intended.shape[:2]
    flat = lambda a: a.reshape(S * N, *a.shape[2:])  # noqa: E731
    subjects = jax.tree.map(lambda a: jnp.repeat(jnp.asarray(a), N, axis=0), trials.subjects)
    args = (flat(trials.keys), flat(trials.intended), subjects, *map(flat, extra))
    return jax.tree.map(lambda a: a.reshape(S, N, *a.shape[1:]), jax.vmap(fn)(*args))


def outcome(trace: LiftTrace) -> Outcome:
    """Table 4.1's measures of :class:`LiftTrace` ``(..., T)``: ``rmse`` and
    ``max_error`` of ``|Z1 - Z2|`` over the last axis (mm)."""
    return _outcome(trace.z1, trace.z2)


def trace(trials: Trials, q_table, params: LiftParams, subject: int = 0, trial: int = 0, **kw):
    """The whole :class:`LiftTrace` of one trial of ``trials`` (for figures): the same
    closed loop :func:`evaluate` runs, keyword arguments as :func:`lift_trial`."""
    s = jax.tree.map(lambda a: a[subject], trials.subjects)
    return lift_trial(
        trials.keys[subject, trial],
        trials.intended[subject, trial],
        s,
        q_table,
        params,
        obs_noise=trials.obs_noise[subject, trial],
        **kw,
    )


class Summary(NamedTuple):
    """Table 4.1's measure: per subject ``rmse (S,)`` (mean over trials, mm) and
    ``rmse_std (S,)`` (std over trials); ``mean`` and ``std`` across subjects."""

    rmse: jax.Array
    rmse_std: jax.Array
    mean: jax.Array
    std: jax.Array


def summarize(outcome: Outcome) -> Summary:
    """Pool an :class:`Outcome` with leading ``(S, N)`` axes (extra leading sweep axes
    stay in front)."""
    r = jnp.asarray(outcome.rmse)
    per = jnp.mean(r, -1)
    return Summary(per, jnp.std(r, -1), jnp.mean(per, -1), jnp.std(per, -1))


def human_human(trials: Trials, gain: float = 0.5) -> Outcome:
    """Two simulated humans lift together (the thesis' human-human reference team).

    The follower tracks the leader's end with velocity feed-forward,
    ``z2 += gain (z1 - z2) + (z1 - z1_prev)`` plus the subject's tremor; the leader
    yields to the tilt (:func:`~hrijax.sim.subjects.human_hand_step`).
    """

    def trial(k, z_int, s):
        tremor = 1e3 * s.tremor * jax.random.normal(k, z_int.shape)

        def step(c, inp):
            z1, z1_prev, z2 = c
            zi, n = inp
            z2n = z2 + gain * (z1 - z2) + (z1 - z1_prev) + n
            return (human_hand_step(zi, z1, z2n, s), z1, z2n), (z1, z2)

        _, (z1, z2) = lax.scan(step, (z_int[0], z_int[0], z_int[0]), (z_int, tremor))
        return _outcome(z1, z2)

    return _per_trial(trial, trials)


def calibrate_speed(
    key, config: Config, target_mm: float, n_subjects: int, n_trials: int, *,
    subjects="default", bounds=(0.1, 10.0), iters: int = 40,
):  # fmt: skip
    """The lift ``speed`` at which two simulated humans (:func:`human_human`) reach a
    mean RMSE of ``target_mm`` on ``n_subjects x n_trials`` trials drawn with ``key``.

    Bisection on log speed over ``bounds`` (the RMSE grows with the speed). This
    calibrates the simulated human against an independent measurement (the thesis'
    human-human team, 6.531 mm), not against the human-robot results under test.

    Returns:
      ``(speed, rmse_at_speed)`` floats.
    """
    if not target_mm > 0:
        raise ValueError(f"target_mm must be > 0, got {target_mm!r}")

    @single_run_jit  # a few calls of a short run: LLVM's lowest level compiles faster
    def level(log_speed):
        trials = sample(key, config, n_subjects, n_trials, subjects=subjects,
                        speed=jnp.exp(log_speed))  # fmt: skip
        return jnp.mean(human_human(trials).rmse)

    lo, hi = (float(np.log(b)) for b in bounds)
    f_lo, f_hi = float(level(lo)), float(level(hi))
    if not f_lo <= target_mm <= f_hi:
        raise ValueError(
            f"target_mm={target_mm} lies outside the human-human RMSE over speeds "
            f"{bounds} ({f_lo:.2f}-{f_hi:.2f} mm)"
        )
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if float(level(mid)) < target_mm:
            lo = mid
        else:
            hi = mid
    speed = float(np.exp(0.5 * (lo + hi)))
    return speed, float(level(float(np.log(speed))))  # a Python float, as above: one compile


class Policies(NamedTuple):
    """Q-learning runs: ``guided`` and ``epsilon`` :class:`~hrijax.control.LearningResult`
    (leading axis = runs) and the iteration at which each run's greedy policy settles
    on the optimal one (``-1``: never), ``(runs,)`` each."""

    guided: LearningResult
    epsilon: LearningResult
    guided_iterations: jax.Array
    epsilon_iterations: jax.Array


def learn_policy(key, config: Config, n_runs: int, *, epsilon: float = 0.2) -> Policies:
    """Guided Q-learning (Algorithm 1) and the epsilon-greedy baseline, ``n_runs`` seeds."""
    env = TableLiftEnv()
    keys = _random.split(key, n_runs)
    n, a, g = config.q_iterations, config.alpha, config.gamma
    guided = single_run_jit(jax.vmap(lambda k: guided_q_learning(k, env, n, a, g)))(keys)
    eps = single_run_jit(jax.vmap(lambda k: epsilon_greedy_q_learning(k, env, n, a, g, epsilon)))(
        keys
    )
    opt = env.optimal_policy()
    return Policies(
        guided,
        eps,
        convergence_iteration(guided.greedy, opt),
        convergence_iteration(eps.greedy, opt),
    )


def tune(
    trials: Trials,
    q_table,
    init: LiftParams,
    *,
    steps: int = 150,
    lr: float = 0.05,
    relax: float = 5.0,
    arm: LiftArm | None = None,
):
    """Gradient descent (Adam) on ``(logit phi, log q, log r)`` through the smooth
    closed loop (soft policy, no rounding; the MJX arm when given, else an ideal arm).

    Minimizes the mean squared per-trial RMSE over ``trials``. Returns the tuned
    :class:`LiftParams` and the loss history (one value per step).
    """

    def loss(theta):
        rm = evaluate(trials, q_table, _unpack(theta), arm=arm, predict=True, relax=relax).rmse
        return jnp.mean(rm**2)

    p = float(init.phi)
    theta = jnp.array([np.log(p / (1 - p)) if p < 1 else 5.0, np.log(init.q), np.log(init.r)])
    opt = optax.adam(lr)
    state = opt.init(theta)

    @jax.jit
    def step(theta, state):
        value, g = jax.value_and_grad(loss)(theta)
        with jax.numpy_dtype_promotion("standard"):  # optax's bias correction promotes
            updates, state = opt.update(g, state)
        return optax.apply_updates(theta, updates), state, value

    history = []
    for _ in range(steps):
        theta, state, value = step(theta, state)
        history.append(float(value))
    return _unpack(theta), history


@jax.jit  # one program (compiled once per process), not three eager ops
def _unpack(theta):
    """:func:`tune`'s ``(logit phi, log q, log r)`` -> :class:`LiftParams`."""
    return LiftParams(jax.nn.sigmoid(theta[0]), jnp.exp(theta[1]), jnp.exp(theta[2]))


def confidence_drop(confidence, pause_step: int, threshold: float = 0.5):
    """Steps from ``pause_step`` until ``confidence (T,)`` first falls below
    ``threshold`` (None if it never does), and whether it rises above it again."""
    c = np.asarray(confidence)
    below = np.nonzero(c[pause_step:] < threshold)[0]
    if below.size == 0:
        return None, False
    first = pause_step + int(below[0])
    return int(below[0]), bool((c[first:] >= threshold).any())
