"""Task learning in the table's frame with GMM/GMR (thesis chapter 3, Figs. 3.4-3.7).

Wiring only: calibration, demonstrations, bias, GMM/GMR and the reproduction on the
Nao are :mod:`hrijax.tasks.reaching` (its docstring gives the protocol). This script
runs them for one default subject and writes the tables and figures. The LASA
benchmark is its own experiment, ``lasa``.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random, geometry
from hrijax import gmm as G
from hrijax.runner.jobs import Hint
from hrijax.runner.store import indented, pyplot
from hrijax.sim import load_nao
from hrijax.sim.subjects import default_reach_subjects
from hrijax.tasks import reaching as task

DESCRIPTION = "Chapter 3: GMM/GMR reaching in the table frame, calibration, mirroring (+ LASA)"
# how `hrijax reproduce` schedules it beside the others: seconds alone on the 2-core
# reference machine (README, Speed)
SCHEDULE = Hint(seconds=36.0)
# the reproductions' physics: C MuJoCo on the host (3 calls of 100 tables x 100 periods,
# about 1 s each on 2 cores), where the MJX program took 8-10 s to trace and compile;
# equal up to float32 rounding (docs/thesis.md)
ENGINE = "mujoco"


@dataclasses.dataclass(frozen=True)
class Config(task.Config):
    seed: int = 0
    subject: int = 0  # index into the five default reaching subjects
    n_demos: int = 8  # demonstrations, each at a random table pose
    n_tables: int = 100  # new table poses for the reproduction

    def validate(self):
        super().validate()
        if not 0 <= self.subject < 5:
            raise ValueError(f"config key 'subject' must be 0..4, got {self.subject}")
        if self.n_demos < 2 or self.n_tables < 1:
            raise ValueError("config keys n_demos >= 2 and n_tables >= 1 required")


def run_sim(config):
    key = jax.random.PRNGKey(config.seed)
    # host copies: unpacking a JAX array compiles a program per shape
    k_cal, k_demo, k_bias, k_gmm, k_tab = np.asarray(_random.split(key, 5))
    nao = load_nao("v5")
    cal = task.calibrate(k_cal, config, nao)
    subjects = jax.tree.map(
        lambda a: np.asarray(a)[config.subject : config.subject + 1], default_reach_subjects()
    )
    trials = task.sample(k_demo, config, 1, config.n_demos, subjects=subjects)
    bias = task.estimate_bias(k_bias, config, nao, cal.H, jax.tree.map(lambda a: a[0], subjects))
    compensated = geometry.mirror(np.asarray(trials.demos)[0], axis=1) - np.asarray(bias)
    gmm, sel, _ = task.fit_task(k_gmm, config, compensated)  # K by BIC when n_components = 0
    t = jnp.linspace(0.0, 1.0, config.n_steps)
    res = G.gmr(gmm, t, [0], [1, 2, 3], covariance=config.covariance)
    tables = task.new_tables(k_tab, config, nao, config.n_tables)
    t0 = time.perf_counter()
    out = task.evaluate(
        trials, k_gmm, gmm.n_components, config=config, bias=bias,
        robot=(nao, cal.H, tables), engine=ENGINE,
    )  # fmt: skip
    out = jax.block_until_ready(out)
    elapsed = time.perf_counter() - t0
    executed, targets = (np.asarray(a)[0] for a in (out.executed, out.targets))
    t0 = time.perf_counter()
    subject = jax.tree.map(lambda a: a[0], subjects)
    situations = task.new_situations(
        jax.random.fold_in(k_tab, 1), config, nao, subject, config.n_tables
    )
    starts = task.compare_starts(
        k_gmm, config, trials.demos[0], gmm.n_components, bias, nao, cal.H, situations,
        engine=ENGINE,
    )  # fmt: skip
    starts = jax.block_until_ready(starts)
    starts_s = time.perf_counter() - t0
    # the glue on the host: eager slices and scalings compiled a program each
    final = 1e3 * np.asarray(out.final_distance)[0]
    spread = 1e3 * np.asarray(out.spread)[0]
    return {
        "calib_before_mm": [float(cal.before_mm.mean()), float(cal.before_mm.max())],
        "calib_after_mm": [float(cal.after_mm.mean()), float(cal.after_mm.max())],
        "calib_points": [np.asarray(cal.captured).tolist(), np.asarray(cal.internal).tolist()],
        "bias_mm": (1e3 * np.asarray(bias)).tolist(),
        "marker_offset_mm": (1e3 * np.asarray(config.marker_offset)).tolist(),
        "K": int(gmm.n_components),
        "bic": None if sel is None else [list(sel.candidates), sel.scores.tolist()],
        "gmm": [np.asarray(a).tolist() for a in gmm],
        "demos": np.asarray(compensated).tolist(),
        "gmr_mean": np.asarray(res.mean).tolist(),
        "gmr_std": np.sqrt(np.diagonal(np.asarray(res.covariance), axis1=1, axis2=2)).tolist(),
        "spread_mm": [float(spread[0]), float(spread[config.n_steps // 2]), float(spread[-1])],
        "final_mm": np.asarray(final).tolist(),
        "jerk_robot": np.asarray(out.jerk[0]).tolist(),
        "jerk_plan": np.asarray(task.rms_jerk(targets, config.control_dt)).tolist(),
        "executed": np.asarray(executed)[:5].tolist(),
        "targets": np.asarray(targets)[:5].tolist(),
        "grasp": np.asarray(tables.grasp)[:5].tolist(),
        "reproduce_s": elapsed,
        "starts": {
            "reach_mm": (1e3 * np.asarray(starts.reach_error)).tolist(),
            "path_mm": (1e3 * np.asarray(starts.path_error)).tolist(),
            "plan_mm": (1e3 * np.asarray(starts.plan_error)).tolist(),
            "jerk": np.asarray(starts.jerk).tolist(),
            "candidates": int(situations.n_candidates),
            "reachable": int(situations.n_reachable),
            "executed": np.asarray(starts.executed)[:, :3].tolist(),
            "reference": np.asarray(situations.reference)[:3].tolist(),
            "seconds": starts_s,
        },
    }


def _figures(config, store, sim):
    plt = pyplot()
    if plt is None:
        return "   (figures skipped: install the plot extra for matplotlib)"
    out = []
    cap, internal = (np.asarray(a) for a in sim["calib_points"])
    fig = plt.figure(figsize=(5, 4))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*internal.T, s=8, label="robot FK (robot frame)")
    ax.scatter(*cap.T, s=8, label="captured (mocap frame)")
    ax.set_title("calibration points (Fig. 3.4)")
    ax.legend(fontsize=7)
    out.append(store.save_figure(fig, "calibration"))
    demos = np.asarray(sim["demos"])
    mean, std = np.asarray(sim["gmr_mean"]), np.asarray(sim["gmr_std"])
    means, covs = np.asarray(sim["gmm"][1]), np.asarray(sim["gmm"][2])
    t = np.linspace(0, 1, demos.shape[1])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.5))
    for d, ax in enumerate(axes):
        for demo in demos:
            ax.plot(t, demo[:, d], color="0.7", lw=0.8)
        ax.plot(t, mean[:, d], "k", lw=2, label="GMR mean")
        ax.fill_between(t, mean[:, d] - 2 * std[:, d], mean[:, d] + 2 * std[:, d], alpha=0.3)
        for m, c in zip(means, covs, strict=True):
            ang = np.linspace(0, 2 * np.pi, 50)
            sub = c[np.ix_([0, d + 1], [0, d + 1])]
            pts = m[[0, d + 1]][:, None] + np.linalg.cholesky(sub) @ np.stack(
                [np.cos(ang), np.sin(ang)]
            )
            ax.plot(*pts, "r", lw=0.8)
        ax.set_xlabel("t (normalized)")
        ax.set_ylabel(f"{'xyz'[d]} table frame (m)")
    axes[0].set_title("demos, GMM (1 sigma), GMR +- 2 sigma (Fig. 3.5)")
    out.append(store.save_figure(fig, "gmm_gmr"))
    fig = plt.figure(figsize=(5, 4))
    ax = fig.add_subplot(projection="3d")
    for i, (ex, tg, g) in enumerate(
        zip(sim["executed"], sim["targets"], sim["grasp"], strict=True)
    ):
        ex, tg = np.asarray(ex), np.asarray(tg)
        ax.plot(*tg.T, "--", lw=0.8, color=f"C{i}")
        ax.plot(*ex.T, lw=1.5, color=f"C{i}")
        ax.scatter(*g, marker="x", color="k")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("robot hand (solid) vs plan (dashed), new tables (Figs. 3.6/3.7)", fontsize=9)
    out.append(store.save_figure(fig, "reproductions"))
    st = sim["starts"]
    fig = plt.figure(figsize=(5, 4))
    ax = fig.add_subplot(projection="3d")
    executed = np.asarray(st["executed"])  # (2, 3, T, 3)
    for i, ref in enumerate(np.asarray(st["reference"])):
        ax.plot(*ref.T, "k--", lw=0.8, label="subject's reach" if i == 0 else None)
        ax.plot(*executed[0, i].T, color="C0", lw=1.2, label="table-frame GMM" if i == 0 else None)
        ax.plot(*executed[1, i].T, color="C1", lw=1.2, label="TP-GMM" if i == 0 else None)
    ax.set_title("new starts: robot hand vs the subject's reach", fontsize=9)
    ax.legend(fontsize=7)
    out.append(store.save_figure(fig, "new_starts"))
    return "\n".join(f"   figure: {p}" for p in out)


def _starts_table(config, store, sim):
    """The thesis' table-frame GMM against the TP-GMM at new tables and new starts."""
    st = sim["starts"]
    reach, path, plan = (np.asarray(st[k]) for k in ("reach_mm", "path_mm", "plan_mm"))
    B = reach.shape[1]
    rows = []
    for i, label in enumerate(["table-frame GMM + bias (thesis)", "TP-GMM (table, start)"]):
        rows.append(
            [
                label,
                float(reach[i].mean()),
                float(reach[i].std()),
                f"{100 * np.mean(reach[i] <= 1e3 * config.success_radius):.0f}%",
                float(path[i].mean()),
                float(path[i].std()),
                float(plan[i].mean()),
                float(plan[i].std()),
                float(np.median(st["jerk"][i])),
            ]
        )
    diff = path[0] - path[1]  # paired, thesis minus TP-GMM
    half = 1.96 * diff.std(ddof=1) / np.sqrt(B) if B > 1 else float("nan")
    ratio = path[0].mean() / path[1].mean()
    winner = (
        "TP-GMM"
        if diff.mean() - half > 0
        else "the table-frame GMM"
        if diff.mean() + half < 0
        else "neither (the CI holds 0)"
    )
    return store.write_table(
        "new_starts",
        [
            "model",
            "reach error mean (mm)",
            "std",
            f"within {1e3 * config.success_radius:.0f} mm",
            "path error mean (mm)",
            "std",
            "plan error mean (mm)",
            "std",
            "RMS jerk median (m/s^3)",
        ],
        rows,
        title=f"New tables AND new hand starts ({B} situations, Nao v5, MJX)",
        note=f"Both models fit the same retargeted demos with K = {sim['K']}; the Nao starts "
        "at rest with its hand at a new start (a fresh reach of the same subject, "
        f"retargeted; {st['reachable']} of {st['candidates']} drawn starts lie in the Nao's "
        f"workspace, the first {B} are used). "
        "Reach error: final hand to grasp point. Path error: RMS over time of the hand "
        "(executed) or the plan minus the subject's own tremor-free reach from that start. "
        f"Path error, thesis minus TP-GMM (paired): {diff.mean():.1f} +- {half:.1f} mm "
        f"(95% CI); the thesis' model's is {ratio:.1f}x the TP-GMM's. Better: {winner}.",
    )


def _wilson(p: float, n: int, z: float = 1.96):
    """Wilson 95 % interval of a share ``p`` of ``n`` trials."""
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def run(config: Config, store) -> str:
    sim = store.cell("simulation", lambda: run_sim(config))
    final = np.asarray(sim["final_mm"])
    lines = []
    path = store.write_table(
        "calibration",
        ["", "mean (mm)", "max (mm)"],
        [
            ["before (raw capture)", *sim["calib_before_mm"]],
            ["after H (eq. 3.1)", *sim["calib_after_mm"]],
        ],
        title="Calibration residual (robot wrist plate, robot frame)",
        note=f"{config.n_calib} random arm configurations, capture noise "
        f"{1e3 * config.position_noise:.1f} mm per axis.",
    )
    lines.append(indented(path))
    jerk = np.asarray(sim["jerk_robot"])
    rows = [
        ["tables", config.n_tables],
        [
            "components K",
            sim["K"] if sim["bic"] is None else f"{sim['K']} (BIC, cap {config.max_components})",
        ],
        ["final distance to grasp point, median (mm)", float(np.median(final))],
        ["final distance, 90th percentile (mm)", float(np.percentile(final, 90))],
        [
            f"success (within {1e3 * config.success_radius:.0f} mm)",
            f"{100 * np.mean(final <= 1e3 * config.success_radius):.0f}%",
        ],
        ["RMS jerk of the robot's hand, median (m/s^3)", float(np.median(jerk))],
        ["RMS jerk of the planned path, median (m/s^3)", float(np.median(sim["jerk_plan"]))],
        [
            "GMR spread sqrt(tr cov) at start / middle / end (mm)",
            " / ".join(f"{v:.1f}" for v in sim["spread_mm"]),
        ],
        ["bias estimated (mm, table frame)", ", ".join(f"{v:.1f}" for v in sim["bias_mm"])],
    ]
    path = store.write_table(
        "reproduction",
        ["metric", "value"],
        rows,
        title="Reproduction at new table poses (Nao v5, MJX)",
        note=f"Human marker offset {sim['marker_offset_mm']} mm (world, hidden from the learner); "
        f"GMR covariance '{config.covariance}'; path scaled by {config.robot_scale} about the "
        "grasp point for the smaller robot. The thesis reports the narrowing of GMR's "
        "covariance at the grasp point and successful grasps at new table positions.",
    )
    lines.append(indented(path))
    lines.append(indented(_starts_table(config, store, sim)))
    depends = (
        f"simulated subject and Nao (MJX); table pose drawn per demo; mirroring in the table "
        f"frame; robot_scale {config.robot_scale}; {config.n_demos} demos (docs/thesis.md)"
    )
    before, after = sim["calib_before_mm"][0], sim["calib_after_mm"][0]
    store.claim(
        "the calibration matrix maps mocap to the robot's frame (Fig. 3.4)",
        "shown in a figure",
        f"mean residual {before:.1f} mm before, {after:.1f} mm after",
        "holds" if after < 0.25 * before else "fails",
        depends + "; holds = residual cut by 4x",
        where="3.4",
    )
    sp = sim["spread_mm"]
    store.claim(
        "GMR's constraint narrows towards the grasp (the final position is consistent)",
        "stated (Fig. 3.5)",
        f"spread {sp[0]:.1f} / {sp[1]:.1f} / {sp[2]:.1f} mm (start / middle / end)",
        "holds" if sp[2] < sp[0] and sp[2] < sp[1] else "fails",
        depends,
        where="3.4",
    )
    ok = float(np.mean(final <= 1e3 * config.success_radius))
    lo, hi = _wilson(ok, final.size)
    store.claim(
        "the robot reproduces the reach for a new table position (Figs. 3.6/3.7)",
        "shown for new positions",
        f"{100 * ok:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {final.size} new tables within "
        f"{1e3 * config.success_radius:.0f} mm; median {np.median(final):.1f} mm",
        "holds" if lo >= 0.8 else "fails",
        depends + "; holds = the 95 % CI's lower end >= 80 %",
        where="3.4",
    )
    lines.append(
        f"   time (not in the tables): reproduction at {config.n_tables} tables "
        f"{sim['reproduce_s']:.1f} s; new starts, both models {sim['starts']['seconds']:.1f} s"
    )
    lines.append(_figures(config, store, sim))
    return "\n".join(lines)
