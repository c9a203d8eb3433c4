"""Gesture imitation on the simulated Nao (thesis 2.3-2.4, Table 2.1, Figs. 2.4/2.6/2.8).

Per gesture: 5 demonstrations of a default subject -> motion-capture plates (noisy)
-> joint angles (eqs. 2.1-2.3) -> moving-average filter -> per-joint DTW to the
template -> weighted average (eq. 2.8) -> low-pass filter -> the generalized angles
played on the Nao's right arm in MJX (thesis angle -> Nao joint as
``hrijax.sim.THESIS_TO_NAO``, joint ranges clip) -> the robot's plates captured the
same way -> its joint angles. Table 2.1 is the MSE (rad^2) between the generalized
and the executed trajectories, per joint and gesture, for each Nao version.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import geometry
from hrijax import soft_dtw as sd
from hrijax.runner.sharding import sharded_map
from hrijax.runner.store import indented, pyplot
from hrijax.sim import THESIS_TO_NAO, load_nao, rollout
from hrijax.sim.mocap import MocapNoise, capture_plate
from hrijax.sim.subjects import GESTURES, default_gesture_subjects, perform_gesture

DESCRIPTION = "Table 2.1: gesture imitation on the simulated Nao (v5 and v3.2)"
JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow_yaw", "elbow_roll")


@dataclasses.dataclass(frozen=True)
class DemoSettings:
    """How the demonstrations are made and generalized (shared by chapter 2 experiments)."""

    seed: int = 0
    subject: int = 0
    n_demos: int = 5
    n_steps: int = 100
    prefilter_window: int = 5
    smooth_window: int = 5
    eps: float = 1e-6
    position_noise: float = 0.001
    angle_noise_deg: float = 0.5


@dataclasses.dataclass(frozen=True)
class Config(DemoSettings):
    gestures: tuple[str, ...] = ("sweep", "letter_D", "letter_N", "knock")
    control_dt: float = 0.1
    versions: tuple[str, ...] = ("v5", "v3.2")

    def validate(self):
        for g in self.gestures:
            if g not in GESTURES:
                raise ValueError(f"config key 'gestures': unknown gesture {g!r}")
        if not 0 <= self.subject < 5:
            raise ValueError(f"config key 'subject' must be 0..4, got {self.subject}")
        if self.n_demos < 2:
            raise ValueError(f"config key 'n_demos' must be >= 2, got {self.n_demos}")
        for w in ("prefilter_window", "smooth_window"):
            if getattr(self, w) < 1 or getattr(self, w) % 2 == 0:
                raise ValueError(f"config key {w!r} must be an odd integer >= 1")


def _noise(config) -> MocapNoise:
    return MocapNoise(config.position_noise, float(np.deg2rad(config.angle_noise_deg)))


def _captured_angles(key, rotations, positions, noise):
    """Angles from captured torso / upper / lower plates: ``(4, T, 3, 3)`` -> ``(T, 4)``."""
    keys = jax.random.split(key, 3)
    tracks = [capture_plate(keys[i], rotations[i], positions[i], noise) for i in range(3)]
    return geometry.arm_joint_angles(*(t.rotation for t in tracks)).stack()


def captured_demos(config, gesture: str):
    """``(n_demos, T, 4)`` filtered joint angles of a default subject's demonstrations.

    Demos -> captured torso / upper / lower plates -> eqs. 2.1-2.3 -> moving average.
    ``config`` needs seed, subject, n_demos, n_steps, prefilter_window and the noise.
    Returns ``(raw, filtered)``.
    """
    subjects = default_gesture_subjects()
    subject = jax.tree.map(lambda a: a[config.subject], subjects)
    g_index = sorted(GESTURES).index(gesture)
    key = jax.random.fold_in(jax.random.PRNGKey(config.seed), g_index)
    k_demo, k_cap = jax.random.split(key)
    demo_keys = jax.random.split(k_demo, config.n_demos)
    trials = jax.vmap(lambda k: perform_gesture(k, subject, gesture, config.n_steps))(demo_keys)
    cap_keys = jax.random.split(k_cap, config.n_demos)
    noise = _noise(config)
    angles = jnp.stack(
        [
            _captured_angles(cap_keys[i], trials.rotations[i], trials.positions[i], noise)
            for i in range(config.n_demos)
        ]
    )
    filtered = jax.vmap(lambda a: sd.moving_average(a, config.prefilter_window))(angles)
    return angles, filtered


def human_part(config, gesture: str):
    """Demos of one gesture -> captured angles -> generalized trajectory (as lists)."""
    angles, filtered = captured_demos(config, gesture)
    gen = sd.generalize(filtered, smooth_window=config.smooth_window, eps=config.eps)
    return {
        "raw": np.asarray(angles).tolist(),
        "aligned": np.asarray(gen.aligned).tolist(),
        "generalized": np.asarray(gen.trajectory).tolist(),
        "template": np.asarray(gen.template_index).tolist(),
    }


def robot_commands(nao, generalized):
    """``(T, 4)`` thesis angles -> ``(T, nu)`` Nao commands (right arm, rest at home)."""
    T = generalized.shape[0]
    q = np.tile(nao.home, (T, 1))
    for j, name in enumerate(JOINTS):
        q[:, nao.joint_index("R" + THESIS_TO_NAO[name])] = generalized[:, j]
    q[:, nao.joint_index("RWristYaw")] = 0.0
    return q


def robot_part(config, version: str, generalized: dict):
    """Play every generalized gesture on one Nao version; capture its plates."""
    nao = load_nao(version)
    gens = np.stack([np.asarray(generalized[g]) for g in config.gestures])  # (G, T, 4)
    commands = np.stack([robot_commands(nao, g) for g in gens])
    sites = ("torso_plate", "RUpperArm_plate", "RLowerArm_plate")
    q0 = jnp.asarray(commands[:, 0])
    play = jax.vmap(lambda c, q: rollout(nao, c, q0=q, control_dt=config.control_dt, sites=sites))
    res = sharded_map(play, jnp.asarray(commands, jnp.float32), q0)  # trials over devices
    key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 1000 + len(version))
    noise = _noise(config)
    executed = []
    for i in range(len(config.gestures)):
        rot = jnp.moveaxis(res.site_rot[i], 1, 0)  # (3 sites, T, 3, 3)
        pos = jnp.moveaxis(res.site_pos[i], 1, 0)
        executed.append(_captured_angles(jax.random.fold_in(key, i), rot, pos, noise))
    executed = np.asarray(jnp.stack(executed))
    lo, hi = nao.lower, nao.upper
    clipped = ((commands < lo - 1e-9) | (commands > hi + 1e-9)).mean(axis=1)  # (G, nu)
    arm = [nao.joint_index("R" + THESIS_TO_NAO[n]) for n in JOINTS]
    return {
        "executed": executed.tolist(),
        "mse": ((executed - gens) ** 2).mean(axis=1).tolist(),  # (G, 4)
        "clipped": clipped[:, arm].tolist(),
    }


def _thesis_table():
    from hrijax.runner.thesis import thesis_tables

    t = thesis_tables()["table_2_1"]
    return {g: [t["mse"][j][t["gestures"].index(g)] for j in range(4)] for g in t["gestures"]}


def _figures(config, store, human, robots):
    plt = pyplot()
    if plt is None:
        return "   (figures skipped: install the plot extra for matplotlib)"
    g = config.gestures[0]
    t = np.arange(config.n_steps) * config.control_dt
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.5), sharey=True)
    for k, (ax, key, title) in enumerate(
        zip(
            axes[:2],
            ("raw", "aligned"),
            ("captured demos (Fig. 2.4)", "aligned (Fig. 2.6)"),
            strict=True,
        )
    ):
        for demo in np.asarray(human[g][key]):
            ax.plot(t, demo[:, 0], lw=1)
        ax.set_title(f"{g}: shoulder yaw, {title}")
        ax.set_xlabel("time (s)")
        if k == 0:
            ax.set_ylabel("rad")
    ax = axes[2]
    ax.plot(t, np.asarray(human[g]["generalized"])[:, 0], "k", lw=2, label="generalized")
    for v, r in robots.items():
        ax.plot(t, np.asarray(r["executed"])[0][:, 0], lw=1.2, label=f"Nao {v}")
    ax.set_title("generalized vs robot (Fig. 2.8)")
    ax.set_xlabel("time (s)")
    ax.legend()
    return f"   figure: {store.save_figure(fig, f'{g}_shoulder_yaw')}"


def run(config: Config, store) -> str:
    human = {
        g: store.cell(f"human_{g}", lambda g=g: human_part(config, g)) for g in config.gestures
    }
    generalized = {g: human[g]["generalized"] for g in config.gestures}
    robots = {
        v: store.cell(f"robot_{v.replace('.', '')}", lambda v=v: robot_part(config, v, generalized))
        for v in config.versions
    }
    thesis = _thesis_table()
    lines = []
    for v, r in robots.items():
        header = (
            ["joint"]
            + [f"{g} ours" for g in config.gestures]
            + [f"{g} thesis" for g in config.gestures]
        )
        mse = np.asarray(r["mse"])
        rows = [
            [JOINTS[j]]
            + [float(mse[i, j]) for i in range(len(config.gestures))]
            + [thesis[g][j] for g in config.gestures]
            for j in range(4)
        ]
        clip = np.asarray(r["clipped"])
        clipped = ", ".join(
            f"{g} {JOINTS[j]} {100 * clip[i, j]:.0f}%"
            for i, g in enumerate(config.gestures)
            for j in range(4)
            if clip[i, j] > 0
        )
        note = (
            "MSE (rad^2) between the generalized and the robot-executed joint trajectories "
            "(both from captured plates, eqs. 2.1-2.3). Share of commanded samples clipped "
            f"by the joint ranges: {clipped or 'none'}."
        )
        path = store.write_table(
            f"table_2_1_{v.replace('.', '')}", header, rows, title=f"Table 2.1, Nao {v}", note=note
        )
        lines.append(f"   Table 2.1 (Nao {v}) -> {path}")
        lines.append(indented(path))
    lines.append(_figures(config, store, human, robots))
    return "\n".join(lines)
