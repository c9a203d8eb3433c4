"""Learning a reaching task in the table's frame (thesis chapter 3) as a task.

1. Calibration (3.2.1, 3.4.1): the Nao waves its right arm through random
   configurations; its wrist plate is captured by motion capture (an unknown rigid
   transform from the robot's frame, plus noise) and its forward kinematics give the
   same point in the robot's frame; ``fit_homogeneous`` (eq. 3.1) gives H
   (:func:`calibrate`).
2. Demonstrations (:func:`sample`): a subject reaches the grasp point of a table with
   the left hand, the table at a random pose each time; the hand marker
   (``marker_offset`` above the fingers) is captured and put in the table's frame
   (3.2), ``n_steps`` samples.
3. Bias (3.3, :func:`estimate_bias`): the human and the robot grasp one fixed object;
   the difference of the captured positions (table frame) is the bias.
4. :func:`evaluate`: mirror to the right hand (y -> -y in the table frame), subtract
   the bias, fit a GMM on (t, x, y, z) and regress the hand path by GMR (eqs.
   3.5-3.9); optionally reproduce it on the Nao at new table poses: table frame ->
   world (3.10-3.12) -> robot frame (H) -> IK per step -> MJX rollout
   (:func:`reproduce`). The Nao is smaller than the subject: the learned path is
   scaled by ``robot_scale`` about the grasp point (a stated retargeting choice).
5. :func:`summarize`: final distance to the grasp point, success rate, GMR spread.

Lengths in metres.
"""

from __future__ import annotations

import dataclasses
import weakref
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import geometry
from hrijax import gmm as G
from hrijax._xla import single_run_jit
from hrijax.series import pchip_fill
from hrijax.sim import forward_kinematics, inverse_kinematics, rollout, rollout_mujoco
from hrijax.sim.subjects import (
    GRASP_POINT,
    default_reach_subjects,
    random_reach_subjects,
    reach,
    table_pose,
)
from hrijax.tasks._common import (
    ENGINES,
    check_engine,
    check_recordings,
    pick_subjects,
    resample_with_gaps,
)

__all__ = [
    "ENGINES",
    "learn",
    "recorded_reach",
    "HUMAN_TABLE",
    "MOCAP_FROM_ROBOT",
    "Calibration",
    "Config",
    "Outcome",
    "Summary",
    "Tables",
    "Trials",
    "calibrate",
    "estimate_bias",
    "evaluate",
    "fit_task",
    "mocap_transform",
    "new_tables",
    "reproduce",
    "Situations",
    "StartOutcome",
    "compare_starts",
    "fit_tp_task",
    "new_situations",
    "retarget",
    "rms_jerk",
    "sample",
    "tp_plan",
    "summarize",
]

# the unknown transform from the robot's frame to the motion-capture frame
# (fixed X-Y-Z angles, rad; position, m)
MOCAP_FROM_ROBOT = (np.array([0.02, -0.03, 0.6]), np.array([1.2, 0.4, 0.45]))
# where the human's tables stand (world, m)
HUMAN_TABLE = np.array([0.45, 0.35, 0.75])


@dataclasses.dataclass(frozen=True)
class Config:
    """The chapter 3 protocol. Lengths in m.

    n_steps: samples per demonstration (the thesis time-normalizes to 100).
    n_components: GMM size (0: BIC with the cap ``max_components``). init, reg:
    EM's initialization and covariance floor (m^2). covariance: GMR's ``"thesis"``
    (eq. 3.9) or ``"total"``. n_calib: arm configurations for eq. 3.1.
    position_noise: capture noise per axis. marker_offset: the human's hand marker
    above the fingers (world). robot_scale: retargeting scale about the grasp point.
    table_yaw_deg: new tables' yaw range (+-). success_radius: a reach counts within it.
    control_dt: the Nao's control period (s).
    """

    n_steps: int = 100
    n_components: int = 0
    max_components: int = 8
    init: str = "time"
    reg: float = 1e-6
    covariance: str = "thesis"
    n_calib: int = 40
    position_noise: float = 0.001
    marker_offset: tuple[float, ...] = (0.0, 0.0, 0.03)
    robot_scale: float = 0.5
    table_yaw_deg: float = 30.0
    success_radius: float = 0.02
    control_dt: float = 0.1

    def validate(self):
        if self.n_calib < 4 or self.n_steps < 2:
            raise ValueError("config keys n_calib >= 4 and n_steps >= 2 required")
        if len(self.marker_offset) != 3:
            raise ValueError("config key 'marker_offset' must have 3 entries (m)")
        if self.covariance not in ("thesis", "total"):
            raise ValueError("config key 'covariance' must be 'thesis' or 'total'")
        if not 0 < self.robot_scale <= 1:
            raise ValueError("config key 'robot_scale' must be in (0, 1]")
        if self.n_components < 0 or self.max_components < 1:
            raise ValueError("config keys n_components >= 0 and max_components >= 1 required")


def mocap_transform():
    """``(R, p)``: the motion-capture frame's pose in the robot's frame (hidden from the
    learner; calibration recovers it)."""
    R = geometry.rotation_from_fixed_xyz(jnp.asarray(MOCAP_FROM_ROBOT[0]))
    return R, jnp.asarray(MOCAP_FROM_ROBOT[1])


def _random_arm(nao, key, n, lo_frac=0.2, hi_frac=0.8):
    """``(n, nq)`` configurations: the right arm uniform in the middle of its ranges."""
    arm = nao.arm_indices("R")
    lo, hi = nao.lower[arm], nao.upper[arm]
    u = jax.random.uniform(key, (n, len(arm)), minval=lo_frac, maxval=hi_frac)
    q = jnp.tile(jnp.asarray(nao.home), (n, 1))
    return q.at[:, arm].set(jnp.asarray(lo)[None] + u * jnp.asarray(hi - lo)[None])


class Calibration(NamedTuple):
    """Eq. 3.1's ``H (4, 4)`` (captured -> robot frame), the ``captured`` and
    ``internal`` points ``(n, 3)`` (m), and the residuals before / after H ``(n,)`` (mm)."""

    H: jax.Array
    captured: jax.Array
    internal: jax.Array
    before_mm: jax.Array
    after_mm: jax.Array


@single_run_jit(static_argnames=("config", "nao"))  # one program, not ~300 eager ops
def calibrate(key, config: Config, nao) -> Calibration:
    """Calibrate the motion capture against the Nao's kinematics (eq. 3.1)."""
    k_q, k_noise = jax.random.split(key)
    q = _random_arm(nao, k_q, config.n_calib, 0.05, 0.95)
    internal = jax.vmap(lambda qq: forward_kinematics(nao, qq, "RWrist_plate"))(q)
    R, p = mocap_transform()
    noise = config.position_noise * jax.random.normal(k_noise, internal.shape)
    captured = geometry.from_frame(internal, R, p) + noise
    H = geometry.fit_homogeneous(captured, internal)
    before = jnp.linalg.norm(captured - internal, axis=1)
    after = jnp.linalg.norm(geometry.apply_homogeneous(H, captured) - internal, axis=1)
    return Calibration(H, captured, internal, 1e3 * before, 1e3 * after)


class Trials(NamedTuple):
    """Left-hand demonstrations of ``S`` subjects x ``N`` reaches.

    demos ``(S, N, T, 3)``: the captured hand marker in the table's frame (m);
    world ``(S, N, T, 3)``: the hand in the world (m).
    """

    demos: jax.Array
    world: jax.Array


def sample(key, config: Config, n_subjects: int, n_trials: int, *, subjects=None) -> Trials:
    """``n_trials`` reaches per subject, each at a random table pose around
    :data:`HUMAN_TABLE` (+-5 cm, +-20 deg yaw).

    ``subjects``: None (random, drawn with ``fold_in(key, 1)``), ``"default"`` or a
    stacked ``ReachSubject``; the first ``n_subjects`` are used. Every subject sees the
    same table poses and noise draws (common random numbers: subjects differ only in
    their own parameters).
    """
    subjects = pick_subjects(
        key, config, n_subjects, n_trials, subjects, (default_reach_subjects, random_reach_subjects)
    )
    return _sample_core(key, subjects, config, n_trials)


@single_run_jit(static_argnames=("config", "n_trials"))
def _sample_core(key, subjects, config: Config, n_trials: int) -> Trials:
    """:func:`sample` after picking the subjects: one program."""
    k_pose, k_reach = jax.random.split(key)
    u = jax.random.uniform(k_pose, (n_trials, 3), minval=-1.0, maxval=1.0)
    offset = jnp.asarray(config.marker_offset)
    keys = jax.random.split(k_reach, n_trials)

    def one(subject, k, uu):
        yaw = jnp.deg2rad(20.0) * uu[2]
        R_t, p_t = table_pose(jnp.asarray(HUMAN_TABLE) + 0.05 * jnp.r_[uu[:2], 0.0], yaw)
        trial = reach(k, subject, R_t, p_t, n_steps=config.n_steps)
        return geometry.to_frame(trial.world + offset[None], R_t, p_t), trial.world

    per_subject = jax.vmap(lambda s: jax.vmap(lambda k, uu: one(s, k, uu))(keys, u))
    return Trials(*per_subject(subjects))


def estimate_bias(key, config: Config, nao, H, subject):
    """Bias (3.3): human marker minus robot hand, both captured grasping one object.

    ``subject``: one ``ReachSubject``. Returns ``(3,)`` the bias in the (mirrored)
    table frame of the object, metres.

    The object's pose, the human's grasp and the robot's IK are one program; the
    robot's grasp (held 20 control periods from rest at ``nao.home``) runs in C MuJoCo
    (:func:`hrijax.sim.rollout_mujoco`: 6 ms, where its MJX program took 9.5 s of the
    bias' 12.5 s to trace and compile on 2 cores; the hand the same to 4e-8 m, float32
    rounding). A call on values, not traceable (the rollout runs on the host).
    """
    human, q_grasp, R_w, p_w = _bias_grasps(key, config, nao, subject)
    grasp = rollout_mujoco(nao, np.tile(np.asarray(q_grasp), (20, 1)), control_dt=config.control_dt)
    return _bias_from(human, jnp.asarray(grasp.site_pos[-1, 0], human.dtype), H, R_w, p_w)


@single_run_jit(static_argnames=("config", "nao"))  # one program, not ~300 eager ops
def _bias_grasps(key, config: Config, nao, subject):
    """:func:`estimate_bias` before the robot moves: the human's mirrored marker ``(3,)``
    (table frame), the robot's IK grasp ``q (nq,)`` and the table's captured pose."""
    # the object at the grasp point of a table the robot can reach
    q_obj = _random_arm(nao, jax.random.fold_in(key, 1), 1, 0.45, 0.55)[0]
    g_int = forward_kinematics(nao, q_obj, "RHand")
    R_int, p_int = table_pose(g_int - jnp.asarray(GRASP_POINT), 0.0)
    R_m, p_m = mocap_transform()
    R_w, p_w = R_m @ R_int, geometry.from_frame(p_int, R_m, p_m)
    # the human grasps it with the left hand (their marker is captured)
    trial = reach(jax.random.fold_in(key, 2), subject, R_w, p_w, n_steps=config.n_steps)
    human = geometry.to_frame(trial.world[-10:] + jnp.asarray(config.marker_offset)[None], R_w, p_w)
    human = geometry.mirror(human.mean(0), axis=1)
    # the robot grasps it with its right hand: IK from home
    ik = inverse_kinematics(nao, g_int, jnp.asarray(nao.home))
    return human, ik.q, R_w, p_w


@jax.jit
def _bias_from(human, robot_hand, H, R_w, p_w):
    """The bias: ``human`` minus the robot's hand (robot frame) as seen through H^-1."""
    robot_world = geometry.apply_homogeneous(jnp.linalg.inv(H), robot_hand)
    return human - geometry.to_frame(robot_world, R_w, p_w)


def fit_task(key, config: Config, demos_table, n_components: int | None = None):
    """GMM on (t, x, y, z) of all demos ``(N, T, 3)``: ``(gmm, selection, data)``.

    ``n_components`` (default ``config.n_components``): 0 chooses K by BIC up to
    ``max_components`` (``selection`` is then the :class:`~hrijax.gmm.Selection`,
    else None).
    """
    K = config.n_components if n_components is None else n_components
    T = demos_table.shape[1]
    t = jnp.tile(jnp.linspace(0.0, 1.0, T), demos_table.shape[0])[:, None]
    data = jnp.concatenate([t, demos_table.reshape(-1, 3)], axis=1)
    kw = dict(init=config.init, reg=config.reg, max_iter=200, tol=1e-6)
    if K == 0:
        sel = G.select_n_components(key, data, config.max_components, **kw)
        return sel.gmm, sel, data
    gmm, _ = G.fit_gmm(key, data, K, **kw)
    return gmm, None, data


class Tables(NamedTuple):
    """New table poses in the robot's frame: ``R (B, 3, 3)``, ``p (B, 3)`` and their
    grasp points ``grasp (B, 3)`` (m), all reachable by the right hand."""

    R: jax.Array
    p: jax.Array
    grasp: jax.Array


@single_run_jit(static_argnames=("config", "nao", "n_tables"))
def new_tables(key, config: Config, nao, n_tables: int) -> Tables:
    """``n_tables`` poses: grasp points at random right-arm configurations, yaw within
    ``+-table_yaw_deg``. Compiled at LLVM's lowest level at the top level
    (:func:`hrijax._xla.single_run_jit`: 2.1 -> 0.7 s, the poses the same to 1e-7 m).
    The reaching task's other programs keep the default: with its sampler, calibration
    and bias at level 0 the demos moved by float rounding and the chapter 3 BIC's
    choice flipped (K = 8 -> 7: EM at K = 8 ends in another local optimum)."""
    k_q, k_yaw = jax.random.split(key)
    q = _random_arm(nao, k_q, n_tables, 0.3, 0.7)
    g = jax.vmap(lambda qq: forward_kinematics(nao, qq, "RHand"))(q)
    yaw = jnp.deg2rad(config.table_yaw_deg) * jax.random.uniform(
        k_yaw, (n_tables,), minval=-1.0, maxval=1.0
    )
    R, _ = jax.vmap(table_pose)(jnp.zeros((n_tables, 3)), yaw)
    p = g - jnp.einsum("bij,j->bi", R, jnp.asarray(GRASP_POINT))
    return Tables(R, p, g)


_EXECUTORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _executor(nao, control_dt: float, engine: str = "mjx"):
    """The execution of plans on ``nao``, one per (Nao, control period, engine), so
    every call with the same shapes reuses one compile:

    ``f(paths (S, B, T, 3), R (B, 3, 3), p (B, 3), q_start (B, nq), from_start, H)
    -> (executed, target)``, each ``(S, B, T, 3)`` in the robot frame: eqs.
    3.10-3.12, then H, IK per step (warm-started), the rollout. The robot starts at
    rest on the path's first IK solution, or (``from_start``, a traced bool) at
    ``q_start`` with the IK warm-started there. ``"mjx"``: one jitted program, MJX
    included; ``"mujoco"``: the jitted IK, then :func:`hrijax.sim.rollout_mujoco` on
    the host (executed in float32, as MJX's)."""
    per_nao = _EXECUTORS.setdefault(nao, {})
    if (control_dt, engine) in per_nao:
        return per_nao[control_dt, engine]
    R_m, p_m = mocap_transform()
    arm = nao.arm_indices("R")
    home = jnp.asarray(nao.home)

    def plan(path_table, R_i, p_i, q_start, from_start, H):
        """One path at one table: its targets ``(T, 3)``, commands ``(T, nq)``, start."""
        R_w, p_w = R_m @ R_i, geometry.from_frame(p_i, R_m, p_m)  # the table as captured
        world = geometry.from_frame(path_table, R_w, p_w)  # eqs. 3.10-3.12
        target = geometry.apply_homogeneous(H, world)  # robot frame via calibration

        def ik_step(q, tgt):
            sol = inverse_kinematics(nao, tgt, q, joints=arm, max_iter=30)
            return sol.q, sol.q

        _, qs = jax.lax.scan(ik_step, jnp.where(from_start, q_start, home), target)
        return target, qs, jnp.where(from_start, q_start, qs[0])

    per_table = jax.vmap(plan, in_axes=(0, 0, 0, 0, None, None))
    per_path = jax.vmap(per_table, in_axes=(0, None, None, None, None, None))

    if engine == "mjx":

        def run(paths, R, p, q_start, from_start, H):
            target, qs, q0 = per_path(paths, R, p, q_start, from_start, H)
            # every (path, table) in one batched MJX simulation
            return rollout(nao, qs, q0=q0, control_dt=control_dt).site_pos[..., 0, :], target

        per_nao[control_dt, engine] = jax.jit(run)
    else:
        planned = jax.jit(per_path)

        def run(paths, R, p, q_start, from_start, H):
            target, qs, q0 = planned(paths, R, p, q_start, from_start, H)
            res = rollout_mujoco(nao, np.asarray(qs), q0=np.asarray(q0), control_dt=control_dt)
            return jnp.asarray(res.site_pos[..., 0, :], target.dtype), target

        per_nao[control_dt, engine] = run
    return per_nao[control_dt, engine]


def _execute_plans(config: Config, nao, H, paths, tables: Tables, q_start=None, engine="mjx"):
    """:func:`_executor` on ``paths (S, B, T, 3)`` (or ``(S, T, 3)``: each path at every
    table), from rest (``q_start`` None) or from ``q_start (B, nq)``."""
    B = tables.R.shape[0]
    if paths.ndim == 3:
        paths = jnp.broadcast_to(paths[:, None], (paths.shape[0], B, *paths.shape[1:]))
    start = jnp.broadcast_to(jnp.asarray(nao.home, paths.dtype), (B, nao.mj.nq))
    q = start if q_start is None else q_start
    run = _executor(nao, config.control_dt, check_engine(engine))
    return run(paths, tables.R, tables.p, q, jnp.asarray(q_start is not None), jnp.asarray(H))


def reproduce(config: Config, nao, H, path_table, tables: Tables, *, engine: str = "mjx"):
    """Executed right-hand paths ``(B, T, 3)`` and the targets ``(B, T, 3)`` (robot
    frame) of ``path_table (T, 3)`` at every table of ``tables``: eqs. 3.10-3.12,
    then H, IK per step (warm-started) and the rollout: ``engine`` ``"mjx"`` (one
    compiled call) or ``"mujoco"`` (C MuJoCo on the host, see :func:`evaluate`)."""
    executed, targets = _execute_plans(
        config, nao, H, jnp.asarray(path_table)[None], tables, engine=engine
    )
    return executed[0], targets[0]


def rms_jerk(path, dt):
    """Root-mean-square jerk of ``(..., T, 3)`` sampled every ``dt`` s (m/s^3)."""
    j = jnp.diff(path, n=3, axis=-2) / dt**3
    return jnp.sqrt(jnp.mean(jnp.sum(j**2, -1), -1))


class Outcome(NamedTuple):
    """Per subject ``S``: the learned right-hand ``path (S, T, 3)`` in the table frame
    (robot-scaled), its GMR ``spread (S, T)`` (sqrt of the covariance trace, m), the
    demos' mean log-likelihood under the GMM ``(S,)``; with a robot, the planned hand
    ``targets (S, B, T, 3)`` and the ``executed`` one (robot frame, m), its
    ``final_distance (S, B)`` to each table's grasp point (m) and ``jerk (S, B)``
    (m/s^3); NaN without one."""

    path: jax.Array
    spread: jax.Array
    log_likelihood: jax.Array
    targets: jax.Array
    executed: jax.Array
    final_distance: jax.Array
    jerk: jax.Array


def evaluate(
    trials: Trials,
    key,
    n_components: int,
    *,
    config: Config = Config(),
    bias=None,
    robot=None,
    engine: str = "mjx",
) -> Outcome:
    """Learn each subject's task from its demos and, given ``robot``, execute it.

    Args:
      trials: :class:`Trials`. key: EM's initialization key (shared by the subjects).
      n_components: GMM size K (static: a sweep over K is a loop, one compile each).
      config: GMR covariance, EM's init and reg, ``robot_scale``, ``control_dt``.
      bias: ``(3,)`` or ``(S, 3)`` bias to subtract (3.3), default none.
      robot: None, or ``(nao, H, tables)``: the Nao, the calibration H and
        :class:`Tables` to reproduce the path at.
      engine: the rollout's: ``"mjx"`` (default; the whole execution is one jitted
        program) or ``"mujoco"``: the IK jitted, the physics in C MuJoCo on the host
        (:func:`hrijax.sim.rollout_mujoco`, float64, then float32): nothing of MJX to
        compile (100 tables: 8-10 s less of tracing and compiling on 2 cores), equal
        to MJX up to float32 rounding (tested); not traceable.
    """
    check_engine(engine)
    demos = jnp.asarray(trials.demos)
    S, T = demos.shape[0], demos.shape[2]
    bias = jnp.zeros(3, demos.dtype) if bias is None else jnp.asarray(bias, demos.dtype)
    bias = jnp.broadcast_to(bias, (S, 3))
    path, spread, ll = _learn_paths(key, config, demos, bias, n_components)
    if robot is None:
        nan = jnp.full((S, 1), jnp.nan, demos.dtype)
        paths = jnp.full((S, 1, T, 3), jnp.nan, demos.dtype)
        return Outcome(path, spread, ll, paths, paths, nan, nan)
    nao, H, tables = robot
    # (S, B, T, 3) each: every subject at every table in one compiled call
    executed, targets = _execute_plans(config, nao, H, path, tables, engine=engine)
    final, jerk = _hand_measures(executed, tables.grasp, config.control_dt)
    return Outcome(path, spread, ll, targets, executed, final, jerk)


@single_run_jit(static_argnames=("config", "n_components"))
def _learn_paths(key, config: Config, demos, bias, n_components: int):
    """:func:`evaluate`'s learning, one program: each subject's demos ``(S, N, T, 3)``
    mirrored, ``bias (S, 3)`` subtracted, GMM and GMR -> ``(path, spread, ll)`` (eagerly,
    the glue around EM and GMR compiled a few dozen small programs per shape)."""
    demos = geometry.mirror(demos, axis=1) - bias[:, None, None]  # y -> -y (table frame)
    t = jnp.linspace(0.0, 1.0, demos.shape[2])
    g = jnp.asarray(GRASP_POINT, demos.dtype)

    def learn(d):
        gmm, _, data = fit_task(key, config, d, n_components)
        res = G.gmr(gmm, t, [0], [1, 2, 3], covariance=config.covariance)
        path = g[None] + config.robot_scale * (res.mean - g[None])
        spread = jnp.sqrt(jnp.trace(res.covariance, axis1=1, axis2=2))
        return path, spread, G.log_likelihood(gmm, data)

    return jax.vmap(learn)(demos)


@partial(jax.jit, static_argnames=("dt",))
def _hand_measures(executed, grasp, dt: float):
    """Executed hands ``(..., B, T, 3)`` -> the final distance to each table's
    ``grasp (B, 3)`` point (m) and the RMS jerk (m/s^3), each ``(..., B)``."""
    end = executed[..., -1, :]
    final = jnp.linalg.norm(end - grasp.reshape((1,) * (end.ndim - 2) + grasp.shape), axis=-1)
    return final, rms_jerk(executed, dt)


class Summary(NamedTuple):
    """Per subject ``(S,)``: ``success`` (% of tables reached within
    ``success_radius``), ``median_mm`` and ``p90_mm`` final distance, and the GMR
    spread at the start / middle / end ``spread_mm (S, 3)``."""

    success: jax.Array
    median_mm: jax.Array
    p90_mm: jax.Array
    spread_mm: jax.Array


def summarize(outcome: Outcome, success_radius: float = 0.02) -> Summary:
    """Chapter 3's measures from an :class:`Outcome` (NaN entries without a robot)."""
    d = 1e3 * jnp.asarray(outcome.final_distance)
    T = outcome.spread.shape[-1]
    spread = 1e3 * outcome.spread[:, jnp.array([0, T // 2, T - 1])]
    success = jnp.where(
        jnp.isnan(d).all(-1), jnp.nan, 100 * jnp.mean(d <= 1e3 * success_radius, -1)
    )
    return Summary(success, jnp.median(d, -1), jnp.percentile(d, 90, axis=-1), spread)


# ---- beyond the thesis: new hand starts, and a TP-GMM (frames: table, start) ----


def retarget(config: Config, demos_table, bias=None):
    """The human's left-hand paths ``(..., T, 3)`` (table frame) as the robot's right
    hand should move: mirrored (y -> -y), ``bias`` ``(3,)`` subtracted, scaled by
    ``robot_scale`` about the grasp point (the retargeting of :func:`evaluate`)."""
    d = geometry.mirror(jnp.asarray(demos_table), axis=1)
    lead = (1,) * (d.ndim - 1)
    if bias is not None:
        d = d - jnp.asarray(bias, d.dtype).reshape(*lead, 3)
    g = jnp.asarray(GRASP_POINT, d.dtype).reshape(*lead, 3)
    return g + config.robot_scale * (d - g)


class Situations(NamedTuple):
    """New situations for the robot: ``tables`` (:class:`Tables`, robot frame), the
    arm's start ``q_start (B, nq)`` and its hand there ``start (B, 3)`` (robot frame,
    m), the ``reference (B, T, 3)`` path (robot frame): the demonstrator's own
    tremor-free reach from that start, retargeted; ``n_candidates``, how many were
    drawn, and ``n_reachable``, how many of those the Nao reaches (the first ``B``
    are kept)."""

    tables: Tables
    q_start: jax.Array
    start: jax.Array
    reference: jax.Array
    n_candidates: int
    n_reachable: int


def new_situations(
    key, config: Config, nao, subject, n: int, *, max_rounds: int = 20, start_tol: float = 0.002
) -> Situations:
    """``n`` new table poses (as :func:`new_tables`) each with a new hand start.

    The start comes from a fresh reach of ``subject`` (one ``ReachSubject``, its own
    start spread) to a table at a random pose (as in :func:`sample`), retargeted
    (:func:`retarget`, without bias: the true hand, not the marker); the Nao's arm is
    put there by IK from ``home`` and starts at rest. The reference is that reach
    without tremor. Candidates are drawn in rounds of ``n`` (one compiled call each,
    keys ``fold_in(key, round)``) and kept in order while the arm reaches their start
    within ``start_tol`` (m): a start outside the Nao's workspace would give a
    reference it cannot follow.
    """
    calm = subject._replace(tremor=jnp.zeros_like(jnp.asarray(subject.tremor)))
    draw = single_run_jit(lambda k: _candidates(k, config, nao, calm, n))
    kept, found = [], 0
    for r in range(max_rounds):
        # (tables, q_start, start, reference), kept in NumPy: a JAX gather per round
        # would compile for every count of reachable starts (52 small programs)
        cand = jax.tree.map(np.asarray, draw(jax.random.fold_in(key, r)))
        gap = np.linalg.norm(cand[2] - cand[3][:, 0], axis=-1)
        ok = np.flatnonzero(gap < start_tol)
        kept.append(jax.tree.map(lambda a, ok=ok: a[ok], cand))
        found += int(ok.size)
        if found >= n:
            break
    else:
        raise ValueError(
            f"only {found} of {max_rounds * n} drawn starts are reachable by the Nao within "
            f"start_tol={start_tol} m; raise max_rounds (now {max_rounds}) to get n={n}"
        )
    joined = jax.tree.map(lambda *a: jax.device_put(np.concatenate(a)[:n]), *kept)
    return Situations(*joined, (r + 1) * n, found)


def _candidates(key, config, nao, subject, n):
    k_tab, k_pose, k_reach = jax.random.split(key, 3)
    tables = new_tables(k_tab, config, nao, n)
    u = jax.random.uniform(k_pose, (n, 3), minval=-1.0, maxval=1.0)

    def human(k, uu):
        R_t, p_t = table_pose(
            jnp.asarray(HUMAN_TABLE) + 0.05 * jnp.r_[uu[:2], 0.0], jnp.deg2rad(20.0) * uu[2]
        )
        return reach(k, subject, R_t, p_t, n_steps=config.n_steps).table

    reference_table = retarget(config, jax.vmap(human)(jax.random.split(k_reach, n), u))
    reference = jax.vmap(geometry.from_frame)(reference_table, tables.R, tables.p)
    arm = nao.arm_indices("R")
    home = jnp.asarray(nao.home)
    q_start = jax.vmap(lambda tgt: inverse_kinematics(nao, tgt, home, joints=arm, max_iter=100).q)(
        reference[:, 0]
    )
    start = jax.vmap(lambda q: forward_kinematics(nao, q, "RHand"))(q_start)
    return tables, q_start, start, reference


def fit_tp_task(key, config: Config, demos_table, n_components: int, bias=None):
    """TP-GMM of the retargeted demos ``(N, T, 3)`` in two frames, the table and the
    hand's start (origin at each demo's first sample, the table's axes), on
    ``(t, x, y, z)``: :func:`hrijax.gmm.fit_tpgmm` with the config's EM settings."""
    d = retarget(config, demos_table, bias)
    N, T, _ = d.shape
    t = jnp.broadcast_to(jnp.linspace(0.0, 1.0, T, dtype=d.dtype)[None, :, None], (N, T, 1))
    table = jnp.concatenate([t, d], -1)
    start = jnp.concatenate([t, d - d[:, :1]], -1)
    data = jnp.stack([table, start]).reshape(2, N * T, 4)
    kw = dict(init=config.init, reg=config.reg, max_iter=200, tol=1e-6)
    return G.fit_tpgmm(key, data, n_components, **kw)[0]


def tp_plan(tp, start_table, n_steps: int):
    """The TP-GMR hand path ``(n_steps, 3)`` (table frame) from ``start_table (3,)``
    (the hand's start in the table frame) to the grasp point."""
    dtype = tp.means.dtype
    origins = jnp.stack([jnp.zeros(3, dtype), jnp.asarray(start_table, dtype)])
    A, b = G.task_frames(jnp.broadcast_to(jnp.eye(3, dtype=dtype), (2, 3, 3)), origins)
    t = jnp.linspace(0.0, 1.0, n_steps, dtype=dtype)
    return G.tp_gmr(tp, A, b, t, [0], [1, 2, 3]).mean


class StartOutcome(NamedTuple):
    """Per method (axis 0: the thesis' table-frame GMM, then the TP-GMM) and
    situation ``B``: ``reach_error (2, B)`` (final hand to grasp point, m),
    ``path_error (2, B)`` (RMS over time of executed minus reference, m),
    ``plan_error (2, B)`` (the same for the planned path), the executed hand's RMS
    ``jerk (2, B)`` (m/s^3) and the ``executed (2, B, T, 3)`` paths (robot frame)."""

    reach_error: jax.Array
    path_error: jax.Array
    plan_error: jax.Array
    jerk: jax.Array
    executed: jax.Array


def compare_starts(
    key,
    config: Config,
    demos_table,
    n_components: int,
    bias,
    nao,
    H,
    situations: Situations,
    *,
    engine: str = "mjx",
) -> StartOutcome:
    """The thesis' table-frame GMM (with bias) against the TP-GMM at new tables AND
    new hand starts, both executed on the Nao from ``situations.q_start``.

    ``demos_table (N, T, 3)``: one subject's demos (as :class:`Trials`' ``demos[s]``);
    both models have ``n_components`` components; ``engine``: the rollout's, as
    :func:`evaluate`'s. Returns :class:`StartOutcome`.
    """
    tabs = situations.tables
    plans = _start_plans(
        key, config, jnp.asarray(demos_table), n_components,
        None if bias is None else jnp.asarray(bias), situations.start, tabs.R, tabs.p,
    )  # fmt: skip
    # (2, B, T, 3) each, one method at a time: the (1, B) shape of evaluate's call
    runs = [
        _execute_plans(config, nao, H, plan[None], tabs, situations.q_start, engine)
        for plan in np.asarray(plans)  # host rows: iterating a jax.Array unstacks it
    ]
    executed, targets = (
        jax.device_put(np.concatenate(parts)) for parts in zip(*runs, strict=True)
    )  # joined on the host: an eager concatenate compiles a program
    return StartOutcome(
        *_start_measures(executed, targets, situations.reference, tabs.grasp, config.control_dt),
        executed,
    )


@single_run_jit(static_argnames=("config", "n_components"))
def _start_plans(key, config: Config, demos_table, n_components: int, bias, start, R, p):
    """:func:`compare_starts`' two plans ``(2, B, T, 3)`` (table frame), one program:
    the table-frame GMR path at every table, and the TP-GMR path from each ``start
    (B, 3)`` (robot frame; the tables ``R (B, 3, 3)``, ``p (B, 3)``). Eagerly, the
    TP-GMM's EM and the glue compiled about a hundred small programs."""
    T = demos_table.shape[1]
    gmm, _, _ = fit_task(key, config, retarget(config, demos_table, bias), n_components)
    t = jnp.linspace(0.0, 1.0, T, dtype=demos_table.dtype)
    table_plan = G.gmr(gmm, t, [0], [1, 2, 3], covariance=config.covariance).mean
    tp = fit_tp_task(key, config, demos_table, n_components, bias)
    start_table = jax.vmap(geometry.to_frame)(start, R, p)
    tp_plans = jax.vmap(lambda h: tp_plan(tp, h, T))(start_table)  # (B, T, 3)
    return jnp.stack([jnp.broadcast_to(table_plan, tp_plans.shape), tp_plans])


@partial(jax.jit, static_argnames=("dt",))
def _start_measures(executed, targets, reference, grasp, dt: float):
    """:class:`StartOutcome`'s measures of ``executed`` and ``targets`` ``(2, B, T,
    3)`` against ``reference (B, T, 3)`` and the ``grasp (B, 3)`` points: reach error,
    path and plan RMS error (m), jerk (m/s^3), each ``(2, B)``."""

    def rms(a):
        return jnp.sqrt(jnp.mean(jnp.sum((a - reference[None]) ** 2, -1), -1))

    reach_error, jerk = _hand_measures(executed, grasp, dt)
    return reach_error, rms(executed), rms(targets), jerk


# ---------------------------------------------------------------- real recordings


def recorded_reach(markers, table, hand: str, *, layout=None) -> np.ndarray:
    """A recorded reach in the table's frame (eqs. 3.1-3.2): ``(T, 3)`` metres.

    The table's frame is :func:`hrijax.geometry.plate_frame` of its first three
    markers (origin on marker 1, x towards marker 2, z its normal), fitted per frame to
    all of them (:func:`hrijax.geometry.plate_rotation`); ``hand`` is the hand's marker.
    Frames where the hand or the table is unseen are NaN.

    Args:
      markers: :class:`hrijax.io.Markers`. table: >= 3 labels (a list or "A,B,C").
      hand: one label. layout: optional ``(K, 3)`` table layout (default: from the
        recording, :func:`hrijax.geometry.plate_layout`).
    """
    labels = [s for s in table.split(",") if s] if isinstance(table, str) else list(table)
    if len(labels) < 3:
        raise ValueError(f"the table needs >= 3 markers, got {labels}")
    x = markers.select(labels)
    try:
        ref = geometry.plate_layout(x) if layout is None else layout
    except ValueError as err:
        raise ValueError(f"{markers.path or 'markers'}: table: {err}") from None
    pose = geometry.plate_rotation(x, ref)
    return np.asarray(geometry.to_frame(markers.select([hand])[:, 0], pose.R, pose.origin))


def learn(key, recordings, config: Config = Config(), n_components: int | None = None):
    """Fit the chapter 3 model to recorded reaches: each ``(T_i, 3)`` path (table frame,
    metres; NaN where unseen) is resampled to ``config.n_steps``, its gaps filled by
    PCHIP (:func:`hrijax.series.pchip_fill`), and :func:`fit_task` fits the GMM on
    ``(t, x, y, z)`` (K by BIC when ``n_components`` is 0).

    Returns:
      ``(gmm, selection, demos (N, n_steps, 3))``.
    """
    config.validate()
    demos = []
    for i, a in enumerate(check_recordings(recordings, 3, "a reach")):
        if np.isnan(a).any(axis=1).mean() > 0.5:
            raise ValueError(f"recording {i}: the hand or the table is unseen in most frames")
        demos.append(np.asarray(pchip_fill(resample_with_gaps(a, config.n_steps))))
    demos = jnp.asarray(np.stack(demos))
    gmm, selection, _ = fit_task(key, config, demos, n_components)
    return gmm, selection, demos
