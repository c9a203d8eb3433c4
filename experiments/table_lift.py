"""The human-robot table lift (thesis chapter 4: Figs. 4.4-4.7, Table 4.1, Q-learning).

Wiring only: the protocol, the closed loop and the measures are
:mod:`hrijax.tasks.table_lift`. Heights in mm. The human subjects are the five default
subjects of Table 4.1; the robot is the Nao's right arm (C MuJoCo; MJX when the tuning
differentiates through it) moving its hand up and down with the shoulder pitch (100 ms
periods, 2 cm steps). The Kalman filter uses dt = 1 step, R = 70 mm^2 (the thesis' 0.7
read as cm^2) and a process noise ``q`` of our choice (the thesis gives none).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import _random
from hrijax import kalman as K
from hrijax._xla import single_run_jit
from hrijax.runner.jobs import Hint
from hrijax.runner.store import indented, pyplot
from hrijax.sim import load_nao, mjx_jit
from hrijax.sim.subjects import default_lift_subjects, random_lift_subjects
from hrijax.tasks import table_lift as task

DESCRIPTION = "Chapter 4: table lift with Kalman prediction, confidence and guided Q-learning"
# how `hrijax reproduce` schedules it beside the others: seconds alone on the 2-core
# reference machine (README, Speed)
SCHEDULE = Hint(seconds=50.0)
# the closed loop's arm: C MuJoCo on the host, each period one call for the batch of
# trials (the loop of 5 x 10 trials of 60 periods: 15.7 -> 2.0 s to compile and run
# first, 1.04 -> 0.34 s a call after; equal to the MJX arm up to float32 rounding, docs/thesis.md)
ENGINE = "mujoco"


@dataclasses.dataclass(frozen=True)
class Config(task.Config):
    seed: int = 0
    n_trials: int = 10  # per subject (Table 4.1: 5 subjects x 10 trials)
    q_trials: int = 10
    epsilon: float = 0.2  # the epsilon-greedy baseline's exploration
    n_phi: int = 64
    tune_subjects: int = 8
    tune_trials: int = 4
    tune_steps: int = 150
    tune_lr: float = 0.05
    relax: float = 5.0  # mm
    tune_arm: str = "ideal"  # an ideal arm, or "mjx": differentiate through the MJX arm
    # calibration: the subjects' lift speed is set so that two simulated humans match
    # the thesis' measured human-human RMSE (Fig. 4.9), an independent measurement
    calibrate: bool = True
    human_human_mm: float = 6.531
    delays: tuple[int, ...] = (0, 1)  # actuation delays (periods) Table 4.1 is run at

    def validate(self):
        super().validate()
        if self.tune_arm not in ("mjx", "ideal"):
            raise ValueError(
                f"config key 'tune_arm' must be 'mjx' or 'ideal', got {self.tune_arm!r}"
            )
        if self.n_trials < 1 or self.n_phi < 2:
            raise ValueError("config keys n_trials >= 1 and n_phi >= 2 required")
        if any(not isinstance(d, int) or d < 0 for d in self.delays):
            raise ValueError(f"config key 'delays' must hold ints >= 0, got {self.delays}")
        if self.human_human_mm <= 0:
            raise ValueError("config key 'human_human_mm' must be > 0")


_PER_TRIAL = ("keys", "intended", "obs_noise")  # the fields of Trials with a trial axis


def run_all(config):
    key = jax.random.PRNGKey(config.seed)
    # host copies: unpacking a JAX array compiles a program per shape
    k_q, k_trial, k_irr, k_tune, _ = np.asarray(_random.split(key, 5))
    out = {}
    pol = task.learn_policy(k_q, config, config.q_trials, epsilon=config.epsilon)
    out["q_iterations"] = np.asarray(pol.guided_iterations).tolist()
    out["eps_iterations"] = np.asarray(pol.epsilon_iterations).tolist()
    q_table = pol.guided.q[0]
    out["q_table"] = np.asarray(q_table).tolist()
    nao = load_nao("v5", chains=("right",))  # the lift moves one arm only
    arm = task.lift_arm(nao, engine=ENGINE)
    uncalibrated = config
    if config.calibrate:
        speed, level = task.calibrate_speed(
            k_trial, config, config.human_human_mm, 5, config.n_trials
        )
        config = dataclasses.replace(config, speed=speed)
        out["calibration"] = {"speed": speed, "human_human_mm": level}
    trials = task.sample(k_trial, config, 5, config.n_trials, subjects="default")
    hand = config.params
    t0 = time.perf_counter()
    # the variants (prediction, delay, oracle, confidence kind) are traced switches: one
    # compile for all; MJX's preset (hrijax.sim.mjx_jit): the loop ran 816 -> 618 ms
    longest = max((config.actuation_delay, *config.delays))

    @mjx_jit
    def evaluate_traced(tr, p, predict, delay, oracle, predictive):
        """RMSEs ``(5, n_trials)`` and the first trial's whole trace."""
        run = task.traces(
            tr, q_table, p, arm=arm, predict=predict, actuation_delay=delay, oracle=oracle,
            max_delay=longest, confidence_kind=predictive,
        )  # fmt: skip
        return task.outcome(run).rmse, jax.tree.map(lambda a: a[0, 0], run)

    def evaluate_with_trace(tr, p, predict, delay, oracle, predictive=False):
        p = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), p)  # tuned or hand-set: one dtype
        switches = (jnp.asarray(x) for x in (predict, delay, oracle, predictive))
        return evaluate_traced(tr, p, *switches)

    def evaluate(*args, **kw):
        return evaluate_with_trace(*args, **kw)[0]

    def trace_one(tr, p):
        """The first subject's first trial's whole trace (Figs. 4.4, 4.5, 4.7) through
        the Table 4.1 program, ``tr``'s trials repeated to its shape (a program of its
        own for one trial cost 3.7 s of compiling; the same loop, to float rounding)."""
        reps = trials.intended.shape[1] // tr.intended.shape[1]
        tr = tr._replace(**{f: np.repeat(np.asarray(getattr(tr, f)), reps, 1) for f in _PER_TRIAL})
        return evaluate_with_trace(tr, p, True, 0, False)[1]

    # the same shapes for both speeds: one compile, at LLVM's lowest level (two calls)
    human_human = single_run_jit(task.human_human)

    def run(p, predict, delay=config.actuation_delay):
        return evaluate(trials, p, predict, delay, False)

    out["rmse_reactive"] = np.asarray(run(hand, False)).tolist()
    out["rmse_predict"] = np.asarray(run(hand, True)).tolist()
    out["table_s"] = time.perf_counter() - t0
    out["rmse_human_human"] = np.asarray(human_human(trials).rmse).tolist()
    out["delays"] = {
        str(d): [np.asarray(run(hand, pr, d)).mean().item() for pr in (False, True)]
        for d in config.delays
    }
    out["rmse_oracle"] = np.asarray(
        evaluate(trials, hand, True, config.actuation_delay, True)
    ).tolist()
    if config.calibrate:  # the same trials at the uncalibrated speed, for the level
        raw = task.sample(k_trial, uncalibrated, 5, config.n_trials, subjects="default")
        out["uncalibrated"] = {
            "rmse": [
                np.asarray(evaluate(raw, hand, pr, config.actuation_delay, False)).mean().item()
                for pr in (False, True)
            ],  # fmt: skip
            "human_human_mm": float(np.mean(human_human(raw).rmse)),
        }
    out["rmse_predictive_conf"] = np.asarray(
        evaluate(trials, hand, True, config.actuation_delay, False, predictive=True)
    ).tolist()
    # one trial traced for Figs. 4.4/4.5
    trace = trace_one(trials, hand)
    kf_model = K.constant_acceleration_model(1.0, config.q, config.r)

    @single_run_jit  # the filter and the confidence at three phi (eq. 4.8): one program
    def filtered(z, phis):
        kf = K.kf_filter(kf_model, z)
        return kf.means, jax.vmap(lambda ph: K.confidence(kf.likelihoods, ph))(phis)

    kf_means, confidence = filtered(trace.z1_obs, jnp.array([0.1, 0.45, 0.9]))
    out["trace"] = {k: np.asarray(v).tolist() for k, v in trace._asdict().items()}
    out["kf_means"] = np.asarray(kf_means).tolist()
    # the phi sweep (Fig. 4.6): phi by phi through the Table 4.1 program (compiled
    # already): a vmap over phi compiled a program of its own (25 s) to save a fifth of
    # the run; the same RMSEs to 3e-7 relative
    phis = jnp.linspace(0.05, 1.0, config.n_phi)
    t0 = time.perf_counter()
    sweep_rmse = np.stack(
        [
            np.asarray(evaluate(trials, task.LiftParams(ph, config.q, config.r), True, 0, False))
            for ph in np.asarray(phis)  # host values: iterating a jax.Array unstacks it
        ]
    )
    out["sweep"] = {
        "phi": np.asarray(phis).tolist(),
        "rmse": sweep_rmse.mean(axis=(1, 2)).tolist(),
        "run_s": time.perf_counter() - t0,
    }
    out["sweep"]["confidence"] = np.asarray(confidence).tolist()  # eq. 4.8, aligned
    # the irregular case (Fig. 4.7)
    irr_trials = task.sample(
        k_irr, dataclasses.replace(config, irregular=True), 5, 1, subjects="default"
    )
    irr = trace_one(irr_trials, hand)
    out["irregular"] = {k: np.asarray(v).tolist() for k, v in irr._asdict().items()}
    # tuning phi, q, r by gradient descent on random subjects; evaluated on the defaults
    tune_subjects = random_lift_subjects(jax.random.fold_in(k_tune, 1), config.tune_subjects)
    tune_trials = task.sample(
        jax.random.fold_in(k_tune, 2),
        config,
        config.tune_subjects,
        config.tune_trials,
        subjects=tune_subjects,
    )
    tuned, history = task.tune(
        tune_trials,
        q_table,
        hand,
        steps=config.tune_steps,
        lr=config.tune_lr,
        relax=config.relax,
        arm=task.lift_arm(nao) if config.tune_arm == "mjx" else None,  # MJX: gradients
    )
    out["tuned"] = [float(v) for v in tuned]
    out["tune_history"] = history
    out["rmse_tuned"] = np.asarray(run(tuned, True)).tolist()
    return out


def _figures(config, store, out):
    plt = pyplot()
    if plt is None:
        return "   (figures skipped: install the plot extra for matplotlib)"
    tr, kf = out["trace"], np.asarray(out["kf_means"])
    t = np.arange(len(tr["z1"])) * 0.1
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.3))
    axes[0].plot(t, tr["z1_obs"], ".", ms=3, label="observed")
    axes[0].plot(t, tr["prediction"], label="predicted (one step)")
    axes[0].set_ylabel("position (mm)")
    axes[1].plot(t[1:], np.diff(tr["z1_obs"]), ".", ms=3, label="observed (difference)")
    axes[1].plot(t, kf[:, 1], label="filtered")
    axes[1].set_ylabel("velocity (mm/step)")
    axes[2].plot(t, kf[:, 2])
    axes[2].set_ylabel("acceleration (mm/step^2)")
    for ax in axes:
        ax.set_xlabel("time (s)")
    axes[0].legend()
    axes[1].legend()
    fig.suptitle("Kalman prediction of the human's end (Fig. 4.4)")
    paths = [store.save_figure(fig, "prediction")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.3))
    axes[0].plot(t, tr["z1"], label="human Z1")
    axes[0].plot(t, tr["z2"], label="robot Z2")
    ax2 = axes[0].twinx()
    ax2.plot(t, tr["confidence"], "k", lw=0.8)
    ax2.set_ylabel("confidence")
    axes[0].legend()
    axes[0].set_title("trial and confidence (Fig. 4.5)")
    sw = out["sweep"]
    for ph, c in zip((0.1, 0.45, 0.9), sw["confidence"], strict=True):
        axes[1].plot(t, c, label=f"phi {ph}")
    axes[1].legend()
    axes[1].set_title("confidence vs phi (Fig. 4.6)")
    irr = out["irregular"]
    axes[2].plot(t, irr["z1"], label="human Z1")
    ax3 = axes[2].twinx()
    ax3.plot(t, irr["confidence"], "k", lw=0.8)
    axes[2].set_title("irregular lift with a pause (Fig. 4.7)")
    ax3.set_ylabel("confidence")
    for ax in axes:
        ax.set_xlabel("time (s)")
    axes[0].set_ylabel("height (mm)")
    axes[2].set_ylabel("height (mm)")
    paths.append(store.save_figure(fig, "confidence"))
    fig, ax = plt.subplots(figsize=(5, 3.3))
    ax.plot(sw["phi"], sw["rmse"])
    ax.axvline(config.phi, ls="--", color="k")
    ax.set_xlabel("phi")
    ax.set_ylabel("mean RMSE |Z1 - Z2| (mm)")
    ax.set_title("phi sweep, 5 subjects x trials (MJX)")
    paths.append(store.save_figure(fig, "phi_sweep"))
    return "\n".join(f"   figure: {p}" for p in paths)


def run(config: Config, store) -> str:
    from hrijax.runner.thesis import thesis_tables

    out = store.cell("table_lift", lambda: run_all(config))
    th = thesis_tables()
    t41, tq = th["table_4_1"], th["q_learning"]
    lines = []
    g, e = np.asarray(out["q_iterations"]), np.asarray(out["eps_iterations"])

    def stats(it):
        ok = it[it > 0]
        if ok.size == 0:
            return "never", "never", f"0/{len(it)}"
        return float(np.median(ok)), int(ok.max()), f"{ok.size}/{len(it)}"

    rows = [
        ["guided (Algorithm 1)", *stats(g), tq["median_iterations"], tq["max_iterations"]],
        [f"epsilon-greedy (eps {config.epsilon})", *stats(e), "", ""],
    ]
    path = store.write_table(
        "q_learning",
        [
            "method",
            "median iterations",
            "max iterations",
            "converged",
            "thesis median",
            "thesis max",
        ],
        rows,
        title=f"Q-learning convergence over {config.q_trials} trials",
        note="Converged: the greedy policy equals the optimal policy of the quantized task "
        f"and never changes again within {config.q_iterations} iterations; 5 states, "
        "actions {+2,+1,0,-1,-2} x 2 cm, alpha 0.9, gamma 0.2.",
    )
    lines.append(indented(path))
    rr, rp = np.asarray(out["rmse_reactive"]).mean(1), np.asarray(out["rmse_predict"]).mean(1)
    rows = [
        [
            f"S{i + 1}",
            float(rr[i]),
            float(rp[i]),
            float(rp[i] / rr[i]),
            t41["rmse_without_prediction"][i],
            t41["rmse_with_prediction"][i],
            t41["rmse_with_prediction"][i] / t41["rmse_without_prediction"][i],
        ]
        for i in range(len(rr))
    ]
    hh = float(np.mean(out["rmse_human_human"]))
    rows.append(["human-human", hh, "", "", "", t41["human_human_rmse"], ""])
    for d, (wo, w) in out["delays"].items():
        if int(d) != config.actuation_delay:
            rows.append([f"mean, actuation delay {d}", wo, w, w / wo, "", "", ""])
    if "uncalibrated" in out:
        u = out["uncalibrated"]
        label = f"mean, uncalibrated (speed 1, human-human {u['human_human_mm']:.2f})"
        wo, w = u["rmse"]
        rows.append([label, wo, w, w / wo, "", "", ""])
    lower = int(np.sum(rp < rr))
    cal = out.get("calibration")
    cal_note = (
        f" Calibrated: the subjects lift {cal['speed']:.2f}x faster than the uncalibrated "
        f"simulation, so that two simulated humans reach the thesis' measured human-human "
        f"RMSE ({cal['human_human_mm']:.3f} mm vs {config.human_human_mm} mm); nothing was "
        "tuned against the with/without ratios."
        if cal
        else ""
    )
    path = store.write_table(
        "table_4_1",
        [
            "subject",
            "ours without",
            "ours with",
            "ours ratio",
            "thesis without",
            "thesis with",
            "thesis ratio",
        ],
        rows,
        title=f"Table 4.1: RMSE of |Z1 - Z2| (mm), {config.n_trials} trials per subject",
        note=f"phi {config.phi}, R {config.r} mm^2, Q = {config.q} mm^2/step^4 (white acceleration "
        f"increments), capture noise {config.obs_noise} mm. Prediction lowers the RMSE for "
        f"{lower}/{len(rr)} subjects. Human-human: two simulated humans (follower with "
        "velocity feed-forward), not a measurement."
        + cal_note
        + f" Actuation delay {config.actuation_delay} period(s) in the subject rows.",
    )
    lines.append(indented(path))
    sw = out["sweep"]
    best = int(np.argmin(sw["rmse"]))
    tuned = out["tuned"]
    rt = np.asarray(out["rmse_tuned"]).mean()
    rpc = np.asarray(out["rmse_predictive_conf"]).mean()
    ro = float(np.asarray(out["rmse_oracle"]).mean())
    closed = (rp.mean() - rt) / (rp.mean() - ro) if rp.mean() > ro else float("nan")
    irr = out["irregular"]
    s0 = default_lift_subjects()
    speed = out.get("calibration", {}).get("speed", config.speed)
    pause_step = int(round((1.0 + 0.5 * float(s0.lift_time[0]) / speed) / 0.1))
    drop, recovers = task.confidence_drop(irr["confidence"], pause_step)
    rows = [
        ["phi sweep: trials x phi values", f"{5 * config.n_trials} x {config.n_phi}"],
        [
            "phi sweep: best phi, its mean RMSE (mm)",
            f"{sw['phi'][best]:.3f}, {sw['rmse'][best]:.2f}",
        ],
        [f"phi {config.phi}: mean RMSE (mm)", float(rp.mean())],
        ["tuned (phi, q, r) by gradient descent", ", ".join(f"{v:.3g}" for v in tuned)],
        ["tuned: mean RMSE on held-out subjects (mm)", float(rt)],
        ["tuned vs hand-tuned (RMSE change)", f"{100 * (rt / rp.mean() - 1):+.1f}%"],
        ["oracle (knows the intended profile): mean RMSE (mm)", ro],
        ["tuning: share of the hand-tuned-to-oracle gap closed", f"{100 * closed:.0f}%"],
        ["predictive confidence (p-value): mean RMSE (mm)", float(rpc)],
        [
            "irregular trial: steps from pause to confidence < 0.5",
            "never" if drop is None else drop,
        ],
        ["irregular trial: confidence recovers above 0.5", recovers],
    ]
    path = store.write_table(
        "beyond",
        ["", "value"],
        rows,
        title="phi sweep, tuning and the irregular case",
        note="Tuning: Adam on (logit phi, log q, log r) through the smooth closed loop "
        f"({'the MJX arm' if config.tune_arm == 'mjx' else 'an ideal arm'}, soft state "
        f"memberships, relax {config.relax} mm, no rounding) on "
        f"{config.tune_subjects} random training subjects x {config.tune_trials} trials; "
        "evaluated on the five default subjects with the Nao arm and 2 cm rounding. "
        "Target: 20% lower RMSE than phi 0.45. For scale: rounding every move to 2 cm alone "
        f"leaves an error of about step/sqrt(12) = {20 / np.sqrt(12):.1f} mm RMS.",
    )
    lines.append(indented(path))
    lines.append(
        f"   time (not in the tables, so reruns give identical files): phi sweep "
        f"{sw['run_s']:.1f} s; Table 4.1 runs {out['table_s']:.1f} s"
    )
    lines += _claims(config, store, out, t41, rr, rp, rt, ro, closed)
    lines.append(_figures(config, store, out))
    return "\n".join(lines)


def thesis_q():
    from hrijax.runner.thesis import thesis_tables

    return thesis_tables()["q_learning"]


def _claims(config, store, out, t41, rr, rp, rt, ro, closed):
    """Record chapter 4's claims; returns the summary lines."""
    per = np.asarray(out["rmse_predict"]) / np.asarray(out["rmse_reactive"])  # (5, N)
    ratio = per.mean(1)  # per subject
    m, h = ratio.mean(), 1.96 * ratio.std(ddof=1) / np.sqrt(ratio.size)
    th_ratio = np.asarray(t41["rmse_with_prediction"]) / np.asarray(t41["rmse_without_prediction"])
    cal = out.get("calibration")
    depends = (
        (f"lift speed x{cal['speed']:.2f} calibrated to the 6.531 mm human-human RMSE; "
         if cal else "uncalibrated subjects; ")
        + f"actuation delay {config.actuation_delay}; q = {config.q} (ours), R = {config.r} "
        "mm^2 (the thesis' 0.7 read as cm^2); simulated subjects and Nao arm (C MuJoCo)"
    )  # fmt: skip
    store.claim(
        "prediction lowers the RMSE for every subject (Table 4.1)",
        f"5 of 5; with/without ratio {th_ratio.min():.2f}-{th_ratio.max():.2f}",
        f"{int(np.sum(rp < rr))} of {rr.size}; ratio {m:.2f} [{m - h:.2f}, {m + h:.2f}] "
        f"(per subject {ratio.min():.2f}-{ratio.max():.2f}); with delay "
        + ", ".join(f"{d}: {w / wo:.2f}" for d, (wo, w) in out["delays"].items()),
        "holds" if np.all(rp < rr) else "fails",
        depends + "; 95 % CI across the 5 subjects",
        where="4.5",
    )
    level = rp.mean()
    thesis_level = float(np.mean(t41["rmse_with_prediction"]))
    store.claim(
        "absolute RMSE with prediction (Table 4.1 level)",
        f"{thesis_level:.1f} mm mean",
        f"{level:.1f} mm mean (without: {rr.mean():.1f} mm)",
        "holds" if 0.67 * thesis_level <= level <= 1.5 * thesis_level else "fails",
        depends + "; holds = within a factor 1.5 of the thesis' mean",
        where="4.5",
    )
    store.claim(
        "a human-robot team with prediction approaches the human-human team",
        f"human-human {t41['human_human_rmse']} mm (measured)",
        f"human-robot {level:.1f} mm vs simulated human-human "
        f"{np.mean(out['rmse_human_human']):.2f} mm",
        "not testable in simulation",
        "the human-human level is the calibration target, so it cannot test anything",
        where="4.5",
    )
    g = np.asarray(out["q_iterations"])
    tq = thesis_q()
    med = float(np.median(g[g > 0])) if np.any(g > 0) else float("nan")
    store.claim(
        "guided Q-learning (Algorithm 1) converges to the optimal policy",
        f"median {tq['median_iterations']}, at most {tq['max_iterations']} iterations",
        f"{int(np.sum(g > 0))} of {g.size} runs; median {med:.0f}, max "
        f"{int(g.max()) if np.any(g > 0) else '-'} iterations",
        "holds" if np.all(g > 0) else "fails",
        "our quantized task (5 states, 5 actions); converged = the greedy policy is optimal "
        "and never changes again",
        where="4.4",
    )
    irr = out["irregular"]
    s0 = default_lift_subjects()
    speed = cal["speed"] if cal else config.speed
    pause = int(round((1.0 + 0.5 * float(s0.lift_time[0]) / speed) / 0.1))
    drop, recovers = task.confidence_drop(irr["confidence"], pause)
    store.claim(
        "on a pause the confidence drops within 3-4 steps and recovers when motion resumes",
        "3-4 steps (Fig. 4.7)",
        f"{'never' if drop is None else drop} steps to confidence < 0.5; recovers: {recovers}",
        # 0 steps: the confidence was already below 0.5 when the pause began
        "holds"
        if drop is not None and 0 < drop <= 5 and recovers
        else ("mixed" if drop == 0 else "fails"),
        depends + "; one irregular trial of the first default subject; holds = <= 5 steps",
        where="4.5",
    )
    store.claim(
        "beyond the thesis: gradient tuning of (phi, q, r) closes >= 50 % of the gap "
        "between the hand-tuned loop and an oracle, on held-out subjects",
        "-",
        f"hand-tuned {level:.2f} mm, tuned {rt:.2f} mm, oracle {ro:.2f} mm: "
        f"{100 * closed:.0f} % closed",
        "holds" if closed >= 0.5 else "fails",
        depends + "; the oracle commands the intended height through the same arm and 2 cm steps",
        where="beyond 4.5",
    )
    return [store.claims_line()]
