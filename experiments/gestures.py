"""Gesture imitation on the simulated Nao (thesis 2.3-2.4, Table 2.1, Figs. 2.4/2.6/2.8).

Wiring only: the demonstrations, the generalization and the robot's execution are
:mod:`hrijax.tasks.gestures` (its docstring gives the protocol). Per gesture: 5
demonstrations of a default subject, generalized and played on each Nao version;
Table 2.1 is the MSE (rad^2) between the generalized and the executed trajectories,
per joint and gesture.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from hrijax.runner.jobs import Hint
from hrijax.runner.store import indented, pyplot
from hrijax.sim import load_nao
from hrijax.sim.subjects import GESTURES
from hrijax.tasks import gestures as task

from ._demos import DemoSettings, captured_demos

DESCRIPTION = "Table 2.1: gesture imitation on the simulated Nao (v5 and v3.2)"
# how `hrijax reproduce` schedules it beside the others: seconds alone on the 2-core
# reference machine (README, Speed)
SCHEDULE = Hint(seconds=7.0)
JOINTS = task.JOINTS


@dataclasses.dataclass(frozen=True)
class Config(DemoSettings):
    gestures: tuple[str, ...] = ("sweep", "letter_D", "letter_N", "knock")
    versions: tuple[str, ...] = ("v5", "v3.2")

    def validate(self):
        super().validate()
        for key in ("gestures", "versions"):
            if not getattr(self, key):
                raise ValueError(f"config key {key!r} must not be empty")
        for g in self.gestures:
            if g not in GESTURES:
                raise ValueError(f"config key 'gestures': unknown gesture {g!r}")


def human_part(config, gesture: str):
    """Demos of one gesture -> captured angles -> generalized trajectory (as lists)."""
    raw, filtered = captured_demos(config, gesture)
    # the glue on the host: eager slices and new axes compile a program each
    out = task.evaluate(task.Trials(*(np.asarray(a)[None] for a in (raw, filtered))), config=config)
    return {
        "raw": np.asarray(raw).tolist(),
        "aligned": np.asarray(out.aligned)[0].tolist(),
        "generalized": np.asarray(out.generalized)[0].tolist(),
        "template": np.asarray(out.template)[0].tolist(),
    }


def robot_part(config, version: str, generalized: dict):
    """Play every generalized gesture on one Nao version; capture its plates."""
    nao = load_nao(version)
    gens = np.stack([np.asarray(generalized[g]) for g in config.gestures])  # (G, T, 4)
    key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 1000 + len(version))
    # 4 gestures: C MuJoCo, nothing to compile (MJX's program: 10 s to trace and compile)
    played = task.play(key, config, nao, gens, engine="mujoco")
    executed = np.asarray(played.executed)
    return {
        "executed": executed.tolist(),
        "mse": ((executed - gens) ** 2).mean(axis=1).tolist(),  # (G, 4)
        "clipped": np.asarray(played.clipped).tolist(),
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
        g: store.cell(
            f"human_{g}", lambda g=g: human_part(config, g), ignore=("gestures", "versions")
        )
        for g in config.gestures
    }
    generalized = {g: human[g]["generalized"] for g in config.gestures}
    robots = {
        v: store.cell(
            f"robot_{v.replace('.', '')}",
            lambda v=v: robot_part(config, v, generalized),
            ignore=("versions",),
        )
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
    for v, r in robots.items():
        mse = np.asarray(r["mse"])
        yaw = np.asarray(r["clipped"])[:, JOINTS.index("shoulder_yaw")]
        worst = float(np.max([thesis[g] for g in config.gestures]))
        best = float(np.min([thesis[g] for g in config.gestures]))
        depends = (
            f"simulated subject and Nao {v} (MJX); capture noise {config.position_noise * 1e3:.0f} "
            f"mm / {config.angle_noise_deg} deg; {config.n_demos} demos"
        )
        store.claim(
            f"the robot's performed trajectory closely matches the generalized one (Nao {v})",
            f"MSE {best:.4f}-{worst:.4f} rad^2 (Table 2.1)",
            f"MSE {mse.min():.4f}-{mse.max():.4f} rad^2",
            "holds" if mse.max() <= 1.5 * worst else "fails",
            depends + "; holds = every entry within 1.5x the thesis' largest",
            where="2.4",
        )
        store.claim(
            f"the shoulder yaw is clipped by its range (0 to pi/2 on the Nao; Nao {v})",
            "some clipping (Fig. 2.8a)",
            ", ".join(f"{g} {100 * c:.0f} %" for g, c in zip(config.gestures, yaw, strict=True)),
            "holds" if np.any(yaw > 0) else "fails",
            depends,
            where="2.4",
        )
    lines.append(_figures(config, store, human, robots))
    return "\n".join(lines)
