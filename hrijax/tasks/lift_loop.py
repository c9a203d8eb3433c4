"""The closed-loop table lift (thesis 4.4-4.5): Kalman prediction, confidence, Q policy.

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

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax import kalman as K
from hrijax._checks import is_concrete
from hrijax.control import TableLiftEnv, mix_actions
from hrijax.sim import (
    default_substeps,
    forward_kinematics,
    servo_setpoints,
    step_period,
    step_period_mujoco,
)
from hrijax.sim._mjx import mjx, mjx_promotion
from hrijax.sim.subjects import human_hand_step
from hrijax.tasks._common import check_engine

__all__ = [
    "LiftArm",
    "LiftCommand",
    "LiftController",
    "LiftParams",
    "LiftTrace",
    "arm_height",
    "height_pitch",
    "lift_arm",
    "lift_controller",
    "lift_trial",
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
    ``q_rest`` is the arm's configuration at the table's rest height. ``engine``:
    its physics, ``"mjx"`` (MJX, differentiable) or ``"mujoco"`` (C MuJoCo on the
    host, :func:`hrijax.sim.step_period_mujoco`).
    """

    nao: object
    height_grid: np.ndarray
    pitch_grid: np.ndarray
    pitch_index: int
    hand_site: int
    rest_height: float
    q_rest: np.ndarray
    engine: str = "mjx"


_HAND = ("RHand",)  # the site whose height is the robot's end of the table


def lift_arm(nao, *, pitch_range=(1.5, -1.2), n_grid: int = 200, engine: str = "mjx") -> LiftArm:
    """Tabulate hand height vs right shoulder pitch (other joints at rest, elbow straight).

    ``pitch_range[0]`` is the rest (table down); heights are mm above it. ``engine``:
    the arm's physics in :func:`lift_trial`: ``"mjx"`` (default; traced into the
    loop, differentiable) or ``"mujoco"``: each period one host call for the whole
    batch of trials (:func:`hrijax.sim.step_period_mujoco`, float64): no MJX step to
    trace and compile (Table 4.1's program: 4-5 s less of tracing and 6-7 s less of
    compiling on 2 cores), equal to MJX up to float32 rounding; not differentiable.
    """
    check_engine(engine)
    j = nao.joint_index("RShoulderPitch")
    q0 = np.array(nao.home)
    q0[nao.joint_index("RShoulderRoll")] = 0.0
    q0[nao.joint_index("RElbowRoll")] = float(nao.lower[nao.joint_index("RElbowRoll")])
    q0[nao.joint_index("RElbowYaw")] = 0.0
    pitch = np.linspace(*pitch_range, n_grid)
    qs = np.tile(q0, (n_grid, 1))
    qs[:, j] = pitch
    z = np.asarray(jax.vmap(lambda q: forward_kinematics(nao, q, _HAND[0]))(jnp.asarray(qs)))[:, 2]
    if np.any(np.diff(z) <= 0):
        raise ValueError("pitch_range must make the hand rise monotonically")
    return LiftArm(
        nao, 1e3 * (z - z[0]), pitch, j, nao.site_id(_HAND[0]), float(z[0]), qs[0], engine
    )


def _arm_period(arm: LiftArm, d, ctrl, target_mm, substeps):
    """One control period of the arm towards the height ``target_mm``: the servo
    setpoints of :func:`hrijax.sim.servo_setpoints` (rate limit, joint ranges), the
    physics in MJX (``d`` its data) or C MuJoCo (``d`` the ``(qpos, qvel)``)."""
    cmd = ctrl.at[arm.pitch_index].set(height_pitch(arm, target_mm))
    setpoints = servo_setpoints(arm.nao, cmd[None], ctrl, substeps)  # (substeps, nu)
    if arm.engine == "mujoco":  # d: (qpos, qvel)
        qpos, qvel, hand = step_period_mujoco(arm.nao, *d, setpoints, _HAND)
        d, z_hand = (qpos, qvel), hand[0, 2]
    else:
        with mjx_promotion():
            d = step_period(arm.nao, d, setpoints)
        z_hand = d.site_xpos[arm.hand_site, 2]
    return d, setpoints[-1], 1e3 * (z_hand - arm.rest_height)


def height_pitch(arm: LiftArm, height_mm):
    """The right shoulder pitch (rad) that puts the hand ``height_mm`` above rest."""
    return jnp.interp(height_mm, jnp.asarray(arm.height_grid), jnp.asarray(arm.pitch_grid))


def arm_height(arm: LiftArm, pitch):
    """The hand's height (mm above rest) at right shoulder ``pitch`` (rad), by the table."""
    return jnp.interp(pitch, jnp.asarray(arm.pitch_grid[::-1]), jnp.asarray(arm.height_grid[::-1]))


class LiftCommand(NamedTuple):
    """One period's output of the controller: ``target`` the robot's commanded height
    (mm), the ``action`` (mm) that moved it, the ``confidence`` (4.9) and the
    ``prediction`` (mm) that this period's observation was scored against."""

    target: jax.Array
    action: jax.Array
    confidence: jax.Array
    prediction: jax.Array


class LiftController(NamedTuple):
    """The thesis' table-lift controller as two pure functions of the observations:
    ``init(z1_start) -> state`` and ``step(state, z1_obs, z2) -> (state, LiftCommand)``
    (heights in mm; jit-able). :func:`lift_trial` runs it in a ``lax.scan``;
    :func:`hrijax.robot.drive_lift` runs it on any robot backend."""

    init: object
    step: object


def lift_controller(
    q_table,
    params: LiftParams,
    *,
    env: TableLiftEnv | None = None,
    predict: bool = True,
    relax: float = 0.0,
    z_max: float = 1e9,
    confidence_kind: str = "thesis",
    dtype=None,
) -> LiftController:
    """Steps 2-3 of a period (module docstring): the Kalman filter and confidence on
    the observed human height ``z1_obs``, then the mixed action (eq. 4.10, or reactive
    only) added to the commanded height, clipped to ``[0, z_max]``. Args as
    :func:`lift_trial`."""
    predictive = _predictive_switch(confidence_kind)
    K.check_phi(params.phi)
    env = TableLiftEnv() if env is None else env
    dtype = jnp.result_type(float) if dtype is None else dtype
    model = K.constant_acceleration_model(1.0, params.q, params.r)
    policy_moves = env.moves(dtype)[jnp.argmax(q_table, axis=1)]
    phi = jnp.asarray(params.phi, dtype)

    def init(z1_start):
        z1_start = jnp.asarray(z1_start, dtype)
        zero = jnp.zeros((), dtype)
        return (zero, K.kf_init(model, z1_start), z1_start, model.R[0, 0], (zero, zero))

    def step(state, z_obs, z2):
        cmd, kf, prev_pred, prev_var, sums = state
        # confidence: likelihood of this observation under last step's prediction (4.8, 4.9)
        lik = _switch(
            predictive,
            lambda: K.predictive_confidence(z_obs, prev_pred, prev_var, model.R[0, 0]),
            lambda: K.likelihood(z_obs, prev_pred, prev_var),
        )
        sums, conf = K.confidence_step(sums, lik, phi)
        kf, step_out = K.kf_step(model, kf, z_obs)
        pred, var = step_out.prediction, step_out.pred_variance
        proactive = pred[0] - z2
        reactive = _soft_reactive(env, policy_moves, z2 - z_obs, relax)
        action = _switch(predict, lambda: mix_actions(conf, proactive, reactive), lambda: reactive)
        if relax <= 0:
            action = env.step * jnp.round(action / env.step)
        cmd = jnp.clip(cmd + action, 0.0, z_max)
        return (cmd, kf, pred[0], var[0, 0], sums), LiftCommand(cmd, action, conf, prev_pred)

    return LiftController(init, step)


def _switch(flag, if_true, if_false):
    """``if_true()`` or ``if_false()``: chosen in Python for a static bool, by
    ``jnp.where`` for a traced one (one compiled loop serves both variants)."""
    if isinstance(flag, bool):
        return if_true() if flag else if_false()
    return jnp.where(flag, if_true(), if_false())


def _predictive_switch(confidence_kind):
    """``"thesis"`` -> False, ``"predictive"`` -> True; a bool array (True:
    predictive) stays traced."""
    if isinstance(confidence_kind, str):
        if confidence_kind not in ("thesis", "predictive"):
            raise ValueError(
                f"confidence_kind must be 'thesis' or 'predictive', got {confidence_kind!r}"
            )
        return confidence_kind == "predictive"
    kind = jnp.asarray(confidence_kind)
    if kind.shape != () or kind.dtype != jnp.bool_:
        raise TypeError(
            "confidence_kind must be 'thesis', 'predictive' or a scalar bool array (True: "
            f"predictive), got {kind.dtype} of shape {kind.shape}"
        )
    return kind


def _soft_reactive(env: TableLiftEnv, policy_moves, incline, relax):
    """Reactive move for an incline: hard state lookup, or soft memberships (relax mm)."""
    if relax <= 0:
        return policy_moves[env.state(incline)]
    edges = jnp.asarray(env.edges, incline.dtype)
    above = jax.nn.sigmoid((incline - edges) / relax)  # P(state > k)
    member = jnp.concatenate([1 - above[:1], above[:-1] - above[1:], above[-1:]])
    return jnp.sum(member * policy_moves)


def _check_delay(actuation_delay, max_delay) -> int:
    """The static queue length for ``actuation_delay`` (validated where concrete)."""
    if max_delay is not None and (not isinstance(max_delay, (int, np.integer)) or max_delay < 0):
        raise ValueError(f"max_delay must be None or an int >= 0 periods, got {max_delay!r}")
    if isinstance(actuation_delay, (int, np.integer)):
        if actuation_delay < 0 or (max_delay is not None and actuation_delay > max_delay):
            raise ValueError(
                f"actuation_delay must be an int in [0, max_delay = {max_delay}] periods, got "
                f"{actuation_delay!r}"
            )
        return int(actuation_delay if max_delay is None else max_delay)
    if max_delay is None:
        raise ValueError("a traced actuation_delay needs a static max_delay (int >= 0)")
    d = jnp.asarray(actuation_delay)
    if d.ndim != 0 or not jnp.issubdtype(d.dtype, jnp.integer):
        raise ValueError(f"actuation_delay must be an int scalar, got {actuation_delay!r}")
    if is_concrete(d) and not 0 <= int(d) <= max_delay:
        raise ValueError(f"actuation_delay must lie in [0, {max_delay}], got {int(d)}")
    return int(max_delay)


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
    actuation_delay: int = 0,
    oracle: bool = False,
    max_delay: int | None = None,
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
      actuation_delay: periods (int >= 0) between a command and the arm acting on it
        (the thesis' robot is slow and jerky lifting against gravity, about one 100 ms
        step). A traced int needs ``max_delay``.
      oracle: replace the controller by one that knows the human's intended profile:
        the command is the height the human means to reach this period, rounded to
        the 2 cm step (what a perfect prediction could reach with this arm).
      max_delay: the longest ``actuation_delay`` (static int; default
        ``actuation_delay`` itself).

    ``predict``, ``oracle``, ``actuation_delay`` and ``confidence_kind`` (a bool,
    True for ``"predictive"``) may also be traced (a bool or int array, e.g. jit
    arguments): then one compiled loop serves every variant, with the numbers of the
    static ones.
    """
    max_delay = _check_delay(actuation_delay, max_delay)
    env = TableLiftEnv() if env is None else env
    intended = jnp.asarray(intended_mm)
    dtype = intended.dtype
    subject = jax.tree.map(lambda a: jnp.asarray(a, dtype), subject)  # one float width
    top = z_max if z_max is not None else (float(arm.height_grid[-1]) if arm else 1e9)
    controller = lift_controller(
        q_table,
        params,
        env=env,
        predict=predict,
        relax=relax,
        z_max=top,
        confidence_kind=confidence_kind,
        dtype=dtype,
    )
    T = intended.shape[0]
    noise = obs_noise * jax.random.normal(key, (T,), dtype)

    if arm is not None:
        substeps = default_substeps(arm.nao, control_dt)
        q0 = jnp.asarray(arm.q_rest, dtype)
        if arm.engine == "mujoco":
            d0 = (q0, jnp.zeros(arm.nao.mj.nv, dtype))
        else:
            with mjx_promotion():  # at rest: each mjx.step begins with its own mjx.forward
                d0 = mjx.make_data(arm.nao.mjx).replace(qpos=q0, ctrl=q0)
        robot0 = (d0, q0)
    else:
        robot0 = ()

    def period(carry, inp):
        z1, z2, state, robot, queue = carry
        z_int, n = inp
        z_obs = z1 + n
        state, c = controller.step(state, z_obs, z2)
        if oracle is not False:  # knows the intended profile: where the hand goes, 2 cm steps
            target = jnp.clip(env.step * jnp.round(z_int / env.step), 0.0, top)
            c = c._replace(
                target=jnp.where(oracle, target, c.target),
                action=jnp.where(oracle, target - z2, c.action),
            )
        if max_delay:  # the arm acts on the command of `actuation_delay` periods ago
            late = queue[jnp.clip(max_delay - actuation_delay, 0, max_delay - 1)]
            acting = jnp.where(actuation_delay == 0, c.target, late)
            queue = jnp.concatenate([queue[1:], c.target[None]])
        else:
            acting = c.target
        if arm is not None:
            d, ctrl = robot
            d, ctrl, z2_new = _arm_period(arm, d, ctrl, acting, substeps)
            robot = (d, ctrl)
        else:
            z2_new = acting
        z1_new = human_hand_step(z_int, z1, z2_new, subject)
        out = (z1, z2, z_obs, c.prediction, c.confidence, c.action)
        return (z1_new, z2_new, state, robot, queue), out

    zero = jnp.zeros((), dtype)
    queue = jnp.zeros((max_delay,), dtype)
    carry = (intended[0], zero, controller.init(intended[0]), robot0, queue)
    _, out = lax.scan(period, carry, (intended, noise))
    return LiftTrace(*out)
