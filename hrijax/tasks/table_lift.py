"""The human-robot table lift (thesis chapter 4) as a task: trials, the closed loop, RMSE.

The task API (as every module of :mod:`hrijax.tasks`):

- :class:`Config`: the thesis protocol (100 ms periods, phi 0.45, R = 70 mm^2, ...).
- :func:`sample` ``(key, config, n_subjects, n_trials) -> Trials``: intended lifts of
  simulated subjects, ``(S, N, T)`` mm.
- :func:`evaluate` ``(trials, q_table, params, ...) -> Outcome``: the closed loop run
  on every trial; pure, so ``jax.vmap`` over ``params`` is a phi / Q / R sweep.
- :func:`summarize` ``(outcome) -> Summary``: RMSE per subject (Table 4.1), spreads.

One trial (:func:`lift_trial`) is one ``lax.scan`` over 100 ms control periods. Each
period:

1. the human's end ``Z1`` is captured (noise ``obs_noise`` mm, NaN frames allowed);
2. the Kalman filter (eqs. 4.2-4.7) updates and predicts ``Z1`` one step ahead; the
   likelihood of the observation under the previous prediction (4.8) feeds the
   confidence ``C`` with forgetting factor ``phi`` (4.9, two running sums);
3. proactive action = the move that brings the robot's end level with the human's
   *predicted* position (``prediction - Z2``: "the predictor estimates the position
   of the human in the next time-step, which decides the robot's proactive action",
   4.3); reactive action = the Q policy's move for the observed incline ``Z2 - Z1``;
   composite = eq. 4.10 (or the reactive action alone, ``predict=False``), rounded
   to ``step`` mm (2 cm);
4. the robot's hand (``Z2``) moves: either the Nao's right arm in MJX tracking the
   commanded height with its shoulder pitch (``arm`` given, one
   :func:`hrijax.sim.step_period` per period), or an ideal arm that reaches the
   command (``arm=None``);
5. the human's hand follows their intended lift and yields to the tilt
   (:func:`hrijax.sim.subjects.human_hand_step`).

Heights in mm. ``relax > 0`` (mm) gives a smooth variant for gradients: soft state
memberships for the reactive policy and no rounding of the composite action.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax

from hrijax import kalman as K
from hrijax.control import (
    TableLiftEnv,
    convergence_iteration,
    epsilon_greedy_q_learning,
    guided_q_learning,
    mix_actions,
)
from hrijax.sim import default_substeps, forward_kinematics, servo_setpoints, step_period
from hrijax.sim._mjx import mjx, mjx_promotion
from hrijax.sim.subjects import (
    LiftSubject,
    default_lift_subjects,
    human_hand_step,
    intended_lift,
    random_lift_subjects,
)
from hrijax.tasks._common import pick_subjects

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
    "human_human",
    "learn_policy",
    "lift_arm",
    "lift_trial",
    "sample",
    "summarize",
    "trace",
    "tune",
]


class LiftParams(NamedTuple):
    """Tunable (traceable) parameters: forgetting factor ``phi`` in (0, 1], the filter's
    process noise ``q`` (mm^2/step^4) and measurement noise ``r`` (mm^2)."""

    phi: jax.Array
    q: jax.Array
    r: jax.Array


class LiftTrace(NamedTuple):
    """Per period ``(T,)``: human ``z1``, robot ``z2`` (mm), observed ``z1_obs``,
    one-step ``prediction`` of ``z1``, ``confidence``, ``action`` (mm)."""

    z1: jax.Array
    z2: jax.Array
    z1_obs: jax.Array
    prediction: jax.Array
    confidence: jax.Array
    action: jax.Array


class LiftArm(NamedTuple):
    """The Nao's right arm as a 1-D height actuator.

    ``height_grid`` (mm above the rest height, increasing) and ``pitch_grid`` (the
    right shoulder pitch, rad, giving each height) tabulate the hand's height;
    ``q_rest`` is the arm's configuration at the table's rest height.
    """

    nao: object
    height_grid: np.ndarray
    pitch_grid: np.ndarray
    pitch_index: int
    hand_site: int
    rest_height: float
    q_rest: np.ndarray


def lift_arm(nao, *, pitch_range=(1.5, -1.2), n_grid: int = 200) -> LiftArm:
    """Tabulate hand height vs right shoulder pitch (other joints at rest, elbow straight).

    ``pitch_range[0]`` is the rest (table down); heights are mm above it.
    """
    j = nao.joint_index("RShoulderPitch")
    q0 = np.array(nao.home)
    q0[nao.joint_index("RShoulderRoll")] = 0.0
    q0[nao.joint_index("RElbowRoll")] = float(nao.lower[nao.joint_index("RElbowRoll")])
    q0[nao.joint_index("RElbowYaw")] = 0.0
    pitch = np.linspace(*pitch_range, n_grid)
    qs = np.tile(q0, (n_grid, 1))
    qs[:, j] = pitch
    z = np.asarray(jax.vmap(lambda q: forward_kinematics(nao, q, "RHand"))(jnp.asarray(qs)))[:, 2]
    if np.any(np.diff(z) <= 0):
        raise ValueError("pitch_range must make the hand rise monotonically")
    return LiftArm(nao, 1e3 * (z - z[0]), pitch, j, nao.site_id("RHand"), float(z[0]), qs[0])


def _arm_period(arm: LiftArm, d, ctrl, target_mm, substeps):
    """One control period of the MJX arm towards the height ``target_mm``: the servo
    setpoints of :func:`hrijax.sim.servo_setpoints` (rate limit, joint ranges)."""
    pitch = jnp.interp(target_mm, jnp.asarray(arm.height_grid), jnp.asarray(arm.pitch_grid))
    cmd = ctrl.at[arm.pitch_index].set(pitch)
    setpoints = servo_setpoints(arm.nao, cmd[None], ctrl, substeps)  # (substeps, nu)
    d = step_period(arm.nao, d, setpoints)
    z2 = 1e3 * (d.site_xpos[arm.hand_site, 2] - arm.rest_height)
    return d, setpoints[-1], z2


def _soft_reactive(env: TableLiftEnv, policy_moves, incline, relax):
    """Reactive move for an incline: hard state lookup, or soft memberships (relax mm)."""
    if relax <= 0:
        return policy_moves[env.state(incline)]
    edges = jnp.asarray(env.edges, incline.dtype)
    above = jax.nn.sigmoid((incline - edges) / relax)  # P(state > k)
    member = jnp.concatenate([1 - above[:1], above[:-1] - above[1:], above[-1:]])
    return jnp.sum(member * policy_moves)


def lift_trial(
    key,
    intended_mm,
    subject,
    q_table,
    params: LiftParams,
    *,
    env: TableLiftEnv | None = None,
    arm: LiftArm | None = None,
    predict: bool = True,
    obs_noise: float = 1.0,
    relax: float = 0.0,
    control_dt: float = 0.1,
    z_max: float | None = None,
    confidence_kind: str = "thesis",
) -> LiftTrace:
    """Run one human-robot lift.

    Args:
      key: ``jax.random`` key (capture noise). intended_mm: ``(T,)`` the human's
        intended height (mm), e.g. ``1e3 * intended_lift(...)``.
      subject: a :class:`~hrijax.sim.subjects.LiftSubject` (its ``compliance`` couples
        the hands). q_table: ``(S, A)`` learned Q; its greedy policy is the reactive
        controller. params: :class:`LiftParams`.
      env: the quantization and action set. arm: :func:`lift_arm` for the MJX Nao, or
        None for an ideal arm. predict: eq. 4.10 if True, reactive only if False.
      obs_noise: capture noise std, mm. relax: smooth variant temperature, mm.
      z_max: the robot's highest reachable height (mm; default the arm's range).
      confidence_kind: ``"thesis"`` (eq. 4.8 likelihood) or ``"predictive"`` (the
        p-value of :func:`~hrijax.kalman.predictive_confidence`, R included).
    """
    if confidence_kind not in ("thesis", "predictive"):
        raise ValueError(
            f"confidence_kind must be 'thesis' or 'predictive', got {confidence_kind!r}"
        )
    K.check_phi(params.phi)
    env = TableLiftEnv() if env is None else env
    intended = jnp.asarray(intended_mm)
    dtype = intended.dtype
    subject = jax.tree.map(lambda a: jnp.asarray(a, dtype), subject)  # one float width
    model = K.constant_acceleration_model(1.0, params.q, params.r)
    policy_moves = env.moves(dtype)[jnp.argmax(q_table, axis=1)]
    step = env.step
    top = z_max if z_max is not None else (float(arm.height_grid[-1]) if arm else 1e9)
    T = intended.shape[0]
    noise = obs_noise * jax.random.normal(key, (T,), dtype)
    phi = jnp.asarray(params.phi, dtype)

    if arm is not None:
        substeps = default_substeps(arm.nao, control_dt)
        q0 = jnp.asarray(arm.q_rest, dtype)
        with mjx_promotion():
            d0 = mjx.forward(arm.nao.mjx, mjx.make_data(arm.nao.mjx).replace(qpos=q0, ctrl=q0))
        robot0 = (d0, q0)
    else:
        robot0 = ()

    def period(carry, inp):
        z1, z2, cmd, kf, prev_pred, prev_var, sums, robot = carry
        z_int, n = inp
        z_obs = z1 + n
        # confidence: likelihood of this observation under last step's prediction (4.8, 4.9)
        if confidence_kind == "thesis":
            lik = K.likelihood(z_obs, prev_pred, prev_var)
        else:
            lik = K.predictive_confidence(z_obs, prev_pred, prev_var, model.R[0, 0])
        sums, conf = K.confidence_step(sums, lik, phi)
        kf, step_out = K.kf_step(model, kf, z_obs)
        pred, var = step_out.prediction, step_out.pred_variance
        proactive = pred[0] - z2
        reactive = _soft_reactive(env, policy_moves, z2 - z_obs, relax)
        action = mix_actions(conf, proactive, reactive) if predict else reactive
        if relax <= 0:
            action = step * jnp.round(action / step)
        cmd = jnp.clip(cmd + action, 0.0, top)
        if arm is not None:
            d, ctrl = robot
            with mjx_promotion():
                d, ctrl, z2_new = _arm_period(arm, d, ctrl, cmd, substeps)
            robot = (d, ctrl)
        else:
            z2_new = cmd
        z1_new = human_hand_step(z_int, z1, z2_new, subject)
        out = (z1, z2, z_obs, prev_pred, conf, action)
        carry = (z1_new, z2_new, cmd, kf, pred[0], var[0, 0], sums, robot)
        return carry, out

    kf0 = K.kf_init(model, intended[0])
    zero = jnp.zeros((), dtype)
    carry = (intended[0], zero, zero, kf0, intended[0], model.R[0, 0], (zero, zero), robot0)
    _, out = lax.scan(period, carry, (intended, noise))
    return LiftTrace(*out)


# --- the task API -------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Config:
    """The table-lift protocol (thesis 4.4-4.5). Heights in mm, one step per period.

    n_steps: 100 ms control periods per trial. phi: forgetting factor of eq. 4.9
    (thesis 0.45). q: the filter's process noise, mm^2/step^4 (the thesis gives none;
    our choice). r: its measurement noise, mm^2 (the thesis' 0.7 read as cm^2).
    obs_noise: capture noise std, mm. irregular: trials pause mid-lift (Fig. 4.7).
    alpha, gamma: Q-learning (4.4.1). q_iterations: Q-learning steps per run.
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

    def validate(self):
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


def sample(key, config: Config, n_subjects: int, n_trials: int, *, subjects=None) -> Trials:
    """Intended lifts for ``n_subjects`` x ``n_trials`` (thesis Table 4.1: 5 x 10).

    Args:
      key: ``jax.random`` key. config: :class:`Config` (``n_steps``, ``irregular``,
        ``obs_noise``).
      subjects: None (random subjects from ``random_lift_subjects(fold_in(key, 1))``),
        ``"default"`` (the five of Table 4.1) or a stacked ``LiftSubject``; the
        first ``n_subjects`` are used.
    Each trial's key makes its intended lift and, in :func:`evaluate`, its capture noise.
    """
    subjects = pick_subjects(
        key, config, n_subjects, n_trials, subjects, (default_lift_subjects, random_lift_subjects)
    )
    keys = jax.random.split(key, n_subjects * n_trials).reshape(n_subjects, n_trials, -1)

    def one(k, s):
        return 1e3 * intended_lift(k, s, n_steps=config.n_steps, irregular=config.irregular)

    z = jax.vmap(lambda ks, s: jax.vmap(lambda k: one(k, s))(ks))(keys, subjects)
    noise = jnp.full((n_subjects, n_trials), config.obs_noise, z.dtype)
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
) -> Outcome:
    """Run the closed loop (:func:`lift_trial`) on every trial.

    Pure in ``q_table`` and ``params``: ``jax.vmap(lambda p: evaluate(trials, q,
    LiftParams(p, 1.0, 70.0)))(phis)`` is a phi sweep compiled once. ``arm``:
    :func:`lift_arm` for the Nao in MJX, None for an ideal arm. ``predict=False``:
    the reactive controller alone (Table 4.1's "without prediction").
    """

    def trial(k, z, s, noise):
        tr = lift_trial(
            k,
            z,
            s,
            q_table,
            params,
            arm=arm,
            predict=predict,
            obs_noise=noise,
            relax=relax,
            confidence_kind=confidence_kind,
        )
        return _outcome(tr.z1, tr.z2)

    per_subject = jax.vmap(trial, in_axes=(0, 0, None, 0))
    return jax.vmap(per_subject)(trials.keys, trials.intended, trials.subjects, trials.obs_noise)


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

    return jax.vmap(jax.vmap(trial, in_axes=(0, 0, None)))(
        trials.keys, trials.intended, trials.subjects
    )


class Policies(NamedTuple):
    """Q-learning runs: ``guided`` and ``epsilon`` :class:`~hrijax.control.LearningResult`
    (leading axis = runs) and the iteration at which each run's greedy policy settles
    on the optimal one (``-1``: never), ``(runs,)`` each."""

    guided: object
    epsilon: object
    guided_iterations: jax.Array
    epsilon_iterations: jax.Array


def learn_policy(key, config: Config, n_runs: int, *, epsilon: float = 0.2) -> Policies:
    """Guided Q-learning (Algorithm 1) and the epsilon-greedy baseline, ``n_runs`` seeds."""
    env = TableLiftEnv()
    keys = jax.random.split(key, n_runs)
    n, a, g = config.q_iterations, config.alpha, config.gamma
    guided = jax.jit(jax.vmap(lambda k: guided_q_learning(k, env, n, a, g)))(keys)
    eps = jax.jit(jax.vmap(lambda k: epsilon_greedy_q_learning(k, env, n, a, g, epsilon)))(keys)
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

    def unpack(theta):
        return LiftParams(jax.nn.sigmoid(theta[0]), jnp.exp(theta[1]), jnp.exp(theta[2]))

    def loss(theta):
        rm = evaluate(trials, q_table, unpack(theta), arm=arm, predict=True, relax=relax).rmse
        return jnp.mean(rm**2)

    p = float(init.phi)
    theta = jnp.array([np.log(p / (1 - p)) if p < 1 else 5.0, np.log(init.q), np.log(init.r)])
    opt = optax.adam(lr)
    state = opt.init(theta)

    @jax.jit
    def step(theta, state):
        value, g = jax.value_and_grad(loss)(theta)
        updates, state = opt.update(g, state)
        return optax.apply_updates(theta, updates), state, value

    history = []
    for _ in range(steps):
        theta, state, value = step(theta, state)
        history.append(float(value))
    return unpack(theta), history


def confidence_drop(confidence, pause_step: int, threshold: float = 0.5):
    """Steps from ``pause_step`` until ``confidence (T,)`` first falls below
    ``threshold`` (None if it never does), and whether it rises above it again."""
    c = np.asarray(confidence)
    below = np.nonzero(c[pause_step:] < threshold)[0]
    if below.size == 0:
        return None, False
    first = pause_step + int(below[0])
    return int(below[0]), bool((c[first:] >= threshold).any())
