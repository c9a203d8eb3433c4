"""Learning arm gestures from demonstrations (thesis 2.3-2.4, Table 2.1) as a task.

Per gesture: demonstrations of a subject -> motion-capture plates (noisy) -> joint
angles (eqs. 2.1-2.3) -> moving-average filter (:func:`sample`) -> per-joint DTW to
the template -> weighted average (eq. 2.8) -> low-pass filter -> optionally the
generalized angles played on the Nao's right arm in MJX (thesis angle -> Nao joint as
``hrijax.sim.THESIS_TO_NAO``, joint ranges clip) -> the robot's plates captured the
same way -> its joint angles (:func:`evaluate`, :func:`play`). Table 2.1 is the MSE
(rad^2) between the generalized and the executed trajectories (:func:`summarize`).

Angles in rad, the four thesis angles in the order of :data:`JOINTS`.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random, geometry
from hrijax import soft_dtw as sd
from hrijax._xla import single_run_jit
from hrijax.series import _moving_average
from hrijax.sim import THESIS_TO_NAO, rollout, rollout_mujoco
from hrijax.sim.mocap import MocapNoise, capture_plate
from hrijax.sim.subjects import GESTURES, default_gesture_subjects, random_gesture_subjects
from hrijax.sim.subjects.gestures import padded_keyframes, perform_keyframes
from hrijax.tasks._common import (
    ENGINES,
    check_engine,
    check_recordings,
    pick_subjects,
    resample_with_gaps,
)

__all__ = [
    "ENGINES",
    "JOINTS",
    "PLATES",
    "arm_targets",
    "learn",
    "recorded_angles",
    "Config",
    "Outcome",
    "Played",
    "Summary",
    "Trials",
    "evaluate",
    "gesture_key",
    "play",
    "robot_commands",
    "sample",
    "summarize",
]

JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow_yaw", "elbow_roll")
#: the three marker plates of the chapter 2 set-up (section 2.2.1), in eq. 2.1-2.3 order
PLATES = ("torso", "upper", "lower")
_SITES = ("torso_plate", "RUpperArm_plate", "RLowerArm_plate")


@dataclasses.dataclass(frozen=True)
class Config:
    """The chapter 2 protocol.

    n_steps: samples per demonstration (100 ms each). prefilter_window: the moving
    average applied to the captured angles; smooth_window: the low-pass filter after
    averaging (odd, samples). eps: eq. 2.8's sigma^2 floor (rad^2). position_noise
    (m) and angle_noise_deg: the capture noise of a marker plate. control_dt: the
    Nao's control period (s).
    """

    n_steps: int = 100
    prefilter_window: int = 5
    smooth_window: int = 5
    eps: float = 1e-6
    position_noise: float = 0.001
    angle_noise_deg: float = 0.5
    control_dt: float = 0.1

    def validate(self):
        for w in ("prefilter_window", "smooth_window"):
            if getattr(self, w) < 1 or getattr(self, w) % 2 == 0:
                raise ValueError(f"config key {w!r} must be an odd integer >= 1")
        if self.n_steps < 2 or self.eps < 0:
            raise ValueError("config keys n_steps >= 2 and eps >= 0 required")

    @property
    def noise(self) -> MocapNoise:
        return MocapNoise(self.position_noise, float(np.deg2rad(self.angle_noise_deg)))


def gesture_key(seed: int, gesture: str):
    """The key the thesis reproduction uses for one gesture's demonstrations."""
    if gesture not in GESTURES:
        raise ValueError(f"unknown gesture {gesture!r}; known: {sorted(GESTURES)}")
    return jax.random.fold_in(jax.random.PRNGKey(seed), sorted(GESTURES).index(gesture))


def _captured_angles(key, rotations, positions, noise):
    """Angles from captured torso / upper / lower plates: ``(3, T, 3, 3)`` -> ``(T, 4)``."""
    keys = _random.split(key, 3)
    tracks = [capture_plate(keys[i], rotations[i], positions[i], noise) for i in range(3)]
    return geometry.arm_joint_angles(*(t.rotation for t in tracks)).stack()


@single_run_jit(static_argnames=("noise",))
def _executed_angles(key, site_rot, site_pos, noise):
    """The robot's arm as captured, one program: sites ``(B, T, 3, 3, 3)`` and ``(B,
    T, 3, 3)`` -> ``(B, T, 4)`` angles, trajectory ``i`` with key ``fold_in(key, i)``
    (op by op, the capture compiled a few dozen small programs)."""

    def one(i, rot, pos):  # (T, 3 sites, ...) -> plates first
        k = jax.random.fold_in(key, i)
        return _captured_angles(k, jnp.moveaxis(rot, 1, 0), jnp.moveaxis(pos, 1, 0), noise)

    return jax.vmap(one)(jnp.arange(site_rot.shape[0]), site_rot, site_pos)


class Trials(NamedTuple):
    """Captured demonstrations of ``S`` subjects x ``N`` repetitions: ``raw (S, N, T, 4)``
    joint angles from the plates (eqs. 2.1-2.3) and ``filtered`` (moving average)."""

    raw: jax.Array
    filtered: jax.Array


def sample(
    key, config: Config, n_subjects: int, n_trials: int, *, gesture: str, subjects=None
) -> Trials:
    """``n_trials`` captured demonstrations of ``gesture`` per subject.

    ``subjects``: None (random, drawn with ``fold_in(key, 1)``), ``"default"`` or a
    stacked ``GestureSubject``; the first ``n_subjects`` are used. Subjects share the
    repetition and capture-noise draws (common random numbers).
    """
    if gesture not in GESTURES:
        raise ValueError(f"unknown gesture {gesture!r}; known: {sorted(GESTURES)}")
    subjects = pick_subjects(
        key,
        config,
        n_subjects,
        n_trials,
        subjects,
        (default_gesture_subjects, random_gesture_subjects),
    )
    keys, n_keys = padded_keyframes(gesture)
    n_steps = config.n_steps
    size = _length_bucket(n_steps, config.noise)
    out = _sample_core(
        key, subjects, keys, n_keys, n_steps, n_trials, size, config.noise, config.prefilter_window
    )
    return out if size == n_steps else Trials(*(_random.prefix(a, n_steps, 2) for a in out))


def _length_bucket(n_steps: int, noise: MocapNoise) -> int:
    """The padded length the sampler runs at (:func:`hrijax._random.padded_length`:
    every length up to 512, chapter 2's 100-500 samples, in one program instead of one
    each, 1.6-2.0 s of compiling a length on this project's 2-core CPU; a call takes
    milliseconds). Only where the padded demos' first ``n_steps`` samples are the
    unpadded ones: every random draw is a prefix of the longer one
    (:func:`hrijax._random.draws_are_prefixes`) and no plate drops out
    (``missing_mask`` places its gaps over the whole recording); else ``n_steps``."""
    if noise.dropout_fraction > 0 or not _random.draws_are_prefixes():
        return n_steps
    return _random.padded_length(n_steps)


@single_run_jit(static_argnames=("n_trials", "size", "noise", "window"))
def _sample_core(key, subjects, keys, n_keys, n_steps, n_trials, size, noise, window) -> Trials:
    """:func:`sample` after validation, padded to ``size`` samples: one program for every
    gesture (the keyframes padded, their count traced) and every demo length
    ``n_steps <= size`` (traced; the first ``n_steps`` samples are the demos, the same
    numbers as unpadded). Op by op, each new length compiled about 150 small programs
    (6-7 s on this project's 2-core CPU). Compiled at LLVM's lowest level
    (:func:`hrijax._xla.single_run_jit`): 2.1 instead of 4.4 s for a run of 20-34
    instead of 6-8 ms, the angles the same up to float rounding."""
    k_demo, k_cap = jax.random.split(key)
    demo_keys = jax.random.split(k_demo, n_trials)
    cap_keys = jax.random.split(k_cap, n_trials)

    def one_subject(subject):
        perform = jax.vmap(lambda k: perform_keyframes(k, subject, keys, n_keys, size, n_steps))
        trials = perform(demo_keys)
        return jax.vmap(lambda k, r, p: _captured_angles(k, r, p, noise))(
            cap_keys, trials.rotations, trials.positions
        )

    raw = jax.vmap(one_subject)(subjects)
    filtered = jax.vmap(jax.vmap(lambda a: _moving_average(a, window, n_steps)))(raw)
    return Trials(raw, filtered)


def robot_commands(nao, generalized):
    """``(T, 4)`` thesis angles -> ``(T, nu)`` Nao commands (right arm, rest at home)."""
    generalized = np.asarray(generalized)
    q = np.tile(nao.home, (generalized.shape[0], 1))
    for j, name in enumerate(JOINTS):
        q[:, nao.joint_index("R" + THESIS_TO_NAO[name])] = generalized[:, j]
    q[:, nao.joint_index("RWristYaw")] = 0.0
    return q


class Played(NamedTuple):
    """``executed (B, T, 4)``: the robot's joint angles from its captured plates;
    ``clipped (B, 4)``: the share of commanded samples outside the joint ranges."""

    executed: jax.Array
    clipped: np.ndarray


def _robot_arrays(nao):
    """What :func:`_playback`'s program takes as arguments: the MJX model and the joint
    ranges (the arrays in which the Nao versions differ)."""
    return nao.mjx, jnp.asarray(nao.lower), jnp.asarray(nao.upper)


_PLAYBACKS: dict = {}


def _playback(nao, control_dt: float):
    """``roll(commands (B, T, nu), q0 (B, nq), model, lower, upper)``: the batched
    rollout of :func:`play` with the robot as arguments, one function (so one compiled
    program) for every Nao of the same structure: V5 and V3.2 differ only in link
    lengths, geom sizes and joint ranges, and Table 2.1's second version then costs no
    second trace and compile of the MJX step (7-10 s on 2 cores). The function is kept
    per structure (the MJX model's static fields), physics step, speed limits and
    control period."""
    key = (
        jax.tree.structure(nao.mjx),
        float(nao.mj.opt.timestep),
        nao.velocity_limit.tobytes(),
        tuple(nao.site_id(s) for s in _SITES),
        float(control_dt),
    )
    if key not in _PLAYBACKS:
        template = nao

        def roll(c, q, model, lower, upper):
            robot = dataclasses.replace(template, mjx=model, lower=lower, upper=upper)
            return rollout(robot, c, q0=q, control_dt=control_dt, sites=_SITES)

        _PLAYBACKS[key] = roll
    return _PLAYBACKS[key]


def play(key, config: Config, nao, generalized, *, batch_map=None, engine: str = "mjx") -> Played:
    """Play ``generalized (B, T, 4)`` trajectories on the Nao's right arm and capture
    them as the demonstrations were (row ``i`` with ``fold_in(key, i)``).

    ``engine``: ``"mjx"`` (default) runs the batch as one jitted MJX rollout;
    ``batch_map(fn, *args, broadcast=(...))`` runs it as ``fn(*args, *broadcast)``,
    ``args`` batched along their leading axis and ``broadcast`` (the robot's model
    and joint ranges) whole (default ``jax.jit(fn)(*args, *broadcast)``;
    :func:`hrijax.runner.sharding.sharded_map` spreads the batch over devices). The
    program is shared by every Nao version of the same structure (:func:`_playback`).
    ``"mujoco"`` plays the batch in C MuJoCo on the host
    (:func:`hrijax.sim.rollout_mujoco`, float64, threaded; ``batch_map`` unused): nothing to
    compile, for a few trajectories (Table 2.1's 4 gestures x 100 periods: 0.3 s,
    where the MJX program took 10 s to trace and compile on 2 cores); the same
    physics, equal to MJX up to float32 rounding.
    """
    check_engine(engine)
    gens = np.asarray(generalized)
    commands = np.stack([robot_commands(nao, g) for g in gens])
    if engine == "mujoco":
        res = rollout_mujoco(
            nao, commands, q0=commands[:, 0], control_dt=config.control_dt, sites=_SITES
        )
    else:
        batch_map = batch_map or (lambda fn, *a, broadcast=(): jax.jit(fn)(*a, *broadcast))
        res = batch_map(
            _playback(nao, config.control_dt),
            jnp.asarray(commands, jnp.float32),
            jnp.asarray(commands[:, 0]),
            broadcast=_robot_arrays(nao),
        )
    executed = _executed_angles(key, res.site_rot, res.site_pos, config.noise)
    clipped = ((commands < nao.lower - 1e-9) | (commands > nao.upper + 1e-9)).mean(axis=1)
    arm = [nao.joint_index("R" + THESIS_TO_NAO[n]) for n in JOINTS]
    return Played(executed, clipped[:, arm])


class Outcome(NamedTuple):
    """Per subject: ``generalized (S, T, 4)``, the demos ``aligned (S, N, T, 4)`` to the
    template, the ``template (S, 4)`` index per joint; with a robot, ``executed (S, T,
    4)`` and ``mse (S, 4)`` (rad^2) per joint (NaN without one)."""

    generalized: jax.Array
    aligned: jax.Array
    template: jax.Array
    executed: jax.Array
    mse: jax.Array


def evaluate(trials: Trials, *, config: Config = Config(), nao=None, key=None) -> Outcome:
    """Generalize each subject's filtered demos (template -> DTW -> eq. 2.8 -> filter)
    and, given ``nao`` (and a capture ``key``), play the result on the robot.

    Without ``nao`` this is pure array code (jit / vmap it); with ``nao`` it runs
    eagerly around one jitted, batched MJX rollout (:func:`play`)."""
    gen = jax.vmap(lambda d: sd.generalize(d, smooth_window=config.smooth_window, eps=config.eps))(
        trials.filtered
    )
    if nao is None:
        nan = jnp.full(gen.trajectory.shape, jnp.nan, gen.trajectory.dtype)
        return Outcome(gen.trajectory, gen.aligned, gen.template_index, nan, nan[:, 0])
    if key is None:
        raise ValueError("evaluate needs a key (the robot's capture noise) with nao")
    executed = play(key, config, nao, gen.trajectory).executed
    mse = jnp.mean((executed - gen.trajectory) ** 2, axis=1)
    return Outcome(gen.trajectory, gen.aligned, gen.template_index, executed, mse)


class Summary(NamedTuple):
    """Table 2.1's measure: ``mse (4,)`` per joint (rad^2), mean over subjects, and its
    ``std`` across subjects."""

    mse: jax.Array
    std: jax.Array


def summarize(outcome: Outcome) -> Summary:
    return Summary(jnp.mean(outcome.mse, 0), jnp.std(outcome.mse, 0))


# ---------------------------------------------------------------- real recordings


def recorded_angles(markers, plates: dict, *, layouts: dict | None = None) -> np.ndarray:
    """The four arm angles of a marker recording (eqs. 2.1-2.3), NaN where unseen.

    Each plate's rotation per frame is fitted to its markers
    (:func:`hrijax.geometry.plate_rotation`); its frame is
    :func:`hrijax.geometry.plate_frame` of its first three markers, their layout taken
    from the recording (:func:`hrijax.geometry.plate_layout`) unless given.

    Args:
      markers: :class:`hrijax.io.Markers` (e.g. from :func:`hrijax.io.read_markers`).
      plates: ``{"torso": [labels], "upper": [...], "lower": [...]}``, >= 3 each.
      layouts: optional ``{plate: (K, 3)}`` layouts in metres (e.g. from a
        calibration recording).

    Returns:
      ``(T, 4)`` radians in :data:`JOINTS` order; rows with a plate unseen are NaN.
    """
    if set(plates) != set(PLATES):
        raise ValueError(f"plates must name the markers of {PLATES}, got {sorted(plates)}")
    layouts = layouts or {}
    rotations = []
    for name in PLATES:
        labels = plates[name]
        labels = [s for s in labels.split(",") if s] if isinstance(labels, str) else list(labels)
        if len(labels) < 3:
            raise ValueError(f"plate {name!r} needs >= 3 markers, got {labels}")
        x = markers.select(labels)
        try:
            ref = layouts[name] if name in layouts else geometry.plate_layout(x)
        except ValueError as err:
            raise ValueError(f"{markers.path or 'markers'}: plate {name!r}: {err}") from None
        rotations.append(geometry.plate_rotation(x, ref).R)
    return np.asarray(geometry.arm_joint_angles(*rotations, allow_missing=True).stack())


def _nan_moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over the seen samples; missing samples stay missing."""
    seen = ~np.isnan(x)
    h = window // 2
    pad = lambda a: np.concatenate([np.zeros((1, a.shape[1])), np.cumsum(a, 0)])  # noqa: E731
    cv, cn = pad(np.where(seen, x, 0.0)), pad(seen.astype(float))
    t = np.arange(x.shape[0])
    lo, hi = np.clip(t - h, 0, x.shape[0]), np.clip(t + h + 1, 0, x.shape[0])
    return np.where(seen, (cv[hi] - cv[lo]) / np.maximum(cn[hi] - cn[lo], 1), np.nan)


def learn(recordings, config: Config = Config()):
    """Generalize recorded demonstrations of one gesture (sections 2.4-2.5).

    Each recording's angles are resampled to ``config.n_steps`` (time normalization),
    pre-filtered (``prefilter_window``, over the seen samples), then generalized:
    :func:`hrijax.soft_dtw.generalize` when nothing is missing, otherwise the
    thesis' modified DTW (:func:`hrijax.soft_dtw.generalize_mdtw`).

    Args:
      recordings: a sequence of ``(T_i, 4)`` angle arrays (rad; NaN where unseen),
        e.g. :func:`recorded_angles` of each file; at least 2.

    Returns:
      :class:`hrijax.soft_dtw.GeneralizeResult` with ``trajectory (n_steps, 4)``.
    """
    config.validate()
    demos = []
    for i, a in enumerate(check_recordings(recordings, len(JOINTS), "a gesture")):
        seen = ~np.isnan(a).any(axis=1)
        if seen.mean() < 0.5:
            raise ValueError(
                f"recording {i}: only {seen.mean():.0%} of its frames see all three plates"
            )
        demos.append(
            _nan_moving_average(resample_with_gaps(a, config.n_steps), config.prefilter_window)
        )
    demos = np.stack(demos)
    kw = {"smooth_window": config.smooth_window, "eps": config.eps}
    if np.isnan(demos).any():
        return sd.generalize_mdtw(demos, **kw)
    return sd.generalize(demos, **kw)


def arm_targets(generalized) -> np.ndarray:
    """``(T, 4)`` thesis angles -> ``(T, 5)`` right-arm targets in
    :data:`hrijax.robot.RIGHT_ARM` order (``THESIS_TO_NAO``; wrist yaw 0), rad."""
    g = np.asarray(generalized, np.float64)
    if g.ndim != 2 or g.shape[1] != len(JOINTS):
        raise ValueError(f"generalized must have shape (T, 4), got {g.shape}")
    names = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
    out = np.zeros((g.shape[0], len(names)))
    for j, joint in enumerate(JOINTS):
        out[:, names.index(THESIS_TO_NAO[joint])] = g[:, j]
    return out
