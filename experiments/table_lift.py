"""The human-robot table lift (thesis chapter 4: Figs. 4.4-4.7, Table 4.1, Q-learning).

Heights in mm. The human subjects are ``default_lift_subjects`` (the five of Table
4.1); the robot is the Nao's right arm in MJX moving its hand up and down with the
shoulder pitch (100 ms periods, 2 cm steps). The Kalman filter uses dt = 1 step,
R = 70 mm^2 (the thesis' 0.7 read as cm^2) and a process noise ``q`` of our choice
(the thesis gives none).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from hrijax import control as C
from hrijax import kalman as K
from hrijax.runner.store import indented, pyplot
from hrijax.sim import load_nao
from hrijax.sim.subjects import default_lift_subjects, intended_lift, random_lift_subjects

DESCRIPTION = "Chapter 4: table lift with Kalman prediction, confidence and guided Q-learning"


@dataclasses.dataclass(frozen=True)
class Config:
    seed: int = 0
    n_trials: int = 10
    n_steps: int = 120
    phi: float = 0.45
    q: float = 1.0  # mm^2 / step^4
    r: float = 70.0  # mm^2
    obs_noise: float = 1.0  # mm
    q_iterations: int = 200
    q_trials: int = 10
    alpha: float = 0.9
    gamma: float = 0.2
    epsilon: float = 0.2
    n_phi: int = 64
    tune_subjects: int = 8
    tune_trials: int = 4
    tune_steps: int = 150
    tune_lr: float = 0.05
    relax: float = 5.0  # mm
    tune_arm: str = "ideal"  # an ideal arm, or "mjx": differentiate through the MJX arm

    def validate(self):
        K.check_phi(self.phi)
        if self.q < 0 or self.r <= 0:
            raise ValueError("config keys q >= 0 and r > 0 required (mm^2)")
        if self.tune_arm not in ("mjx", "ideal"):
            raise ValueError(
                f"config key 'tune_arm' must be 'mjx' or 'ideal', got {self.tune_arm!r}"
            )
        if self.n_trials < 1 or self.n_phi < 2:
            raise ValueError("config keys n_trials >= 1 and n_phi >= 2 required")


def learn_policy(config, key):
    """Guided Q-learning and the epsilon-greedy baseline over ``q_trials`` seeds."""
    env = C.TableLiftEnv()
    keys = jax.random.split(key, config.q_trials)
    guided = jax.jit(
        jax.vmap(
            lambda k: C.guided_q_learning(k, env, config.q_iterations, config.alpha, config.gamma)
        )
    )(keys)
    eps = jax.jit(
        jax.vmap(
            lambda k: C.epsilon_greedy_q_learning(
                k, env, config.q_iterations, config.alpha, config.gamma, config.epsilon
            )
        )
    )(keys)
    opt = env.optimal_policy()
    return (
        guided,
        C.convergence_iteration(guided.greedy, opt),
        C.convergence_iteration(eps.greedy, opt),
    )


def _trials(config, key, subjects, n_trials, irregular=False):
    """Intended lifts ``(S, N, T)`` mm and keys ``(S, N)`` for stacked subjects."""
    S = subjects.height_min.shape[0]
    keys = jax.random.split(key, S * n_trials).reshape(S, n_trials, -1)

    def one(k, s):
        return 1e3 * intended_lift(k, s, n_steps=config.n_steps, irregular=irregular)

    z = jax.vmap(lambda ks, s: jax.vmap(lambda k: one(k, s))(ks))(keys, subjects)
    return z, keys


def batch_rmse(config, q_table, subjects, intended, keys, params, *, arm, predict, **kw):
    """RMSE of |Z1 - Z2| (mm) per subject and trial, ``(S, N)``; params may be batched."""

    def trial(k, z, s, p):
        tr = C.lift_trial(
            k, z, s, q_table, p, arm=arm, predict=predict, obs_noise=config.obs_noise, **kw
        )
        return jnp.sqrt(jnp.mean((tr.z1 - tr.z2) ** 2))

    per_subject = jax.vmap(trial, in_axes=(0, 0, None, None))
    return jax.vmap(per_subject, in_axes=(0, 0, 0, None))(keys, intended, subjects, params)


def human_human(config, subjects, intended, keys, gain=0.5):
    """Two simulated humans: the follower tracks the leader's end with velocity
    feed-forward (``z2 += gain (z1 - z2) + (z1 - z1_prev)``) and tremor."""

    def trial(k, z_int, s):
        tremor = 1e3 * s.tremor * jax.random.normal(k, z_int.shape)

        def step(c, inp):
            z1, z1_prev, z2 = c
            zi, n = inp
            z2n = z2 + gain * (z1 - z2) + (z1 - z1_prev) + n
            z1n = zi + s.compliance * (z2n - z1)
            return (z1n, z1, z2n), jnp.abs(z1 - z2)

        _, err = jax.lax.scan(step, (z_int[0], z_int[0], z_int[0]), (z_int, tremor))
        return jnp.sqrt(jnp.mean(err**2))

    return jax.vmap(jax.vmap(trial, in_axes=(0, 0, None)))(keys, intended, subjects)


def tune(config, q_table, key, arm=None):
    """Gradient descent on (phi, q, r) through the smooth closed loop (soft policy, no
    rounding; through the MJX arm when given, else an ideal arm) on random training
    subjects. Returns the tuned LiftParams and the loss history."""
    subjects = random_lift_subjects(jax.random.fold_in(key, 1), config.tune_subjects)
    intended, keys = _trials(config, jax.random.fold_in(key, 2), subjects, config.tune_trials)

    def unpack(theta):
        return C.LiftParams(jax.nn.sigmoid(theta[0]), jnp.exp(theta[1]), jnp.exp(theta[2]))

    def loss(theta):
        rm = batch_rmse(
            config,
            q_table,
            subjects,
            intended,
            keys,
            unpack(theta),
            arm=arm,
            predict=True,
            relax=config.relax,
        )
        return jnp.mean(rm**2)

    p = config.phi
    theta = jnp.array([np.log(p / (1 - p)) if p < 1 else 5.0, np.log(config.q), np.log(config.r)])
    opt = optax.adam(config.tune_lr)
    state = opt.init(theta)

    @jax.jit
    def step(theta, state):
        value, g = jax.value_and_grad(loss)(theta)
        updates, state = opt.update(g, state)
        return optax.apply_updates(theta, updates), state, value

    history = []
    for _ in range(config.tune_steps):
        theta, state, value = step(theta, state)
        history.append(float(value))
    return unpack(theta), history


def run_all(config):
    key = jax.random.PRNGKey(config.seed)
    k_q, k_trial, k_irr, k_tune, k_hh = jax.random.split(key, 5)
    out = {}
    guided, it_guided, it_eps = learn_policy(config, k_q)
    out["q_iterations"] = np.asarray(it_guided).tolist()
    out["eps_iterations"] = np.asarray(it_eps).tolist()
    q_table = guided.q[0]
    out["q_table"] = np.asarray(q_table).tolist()
    nao = load_nao("v5", chains=("right",))  # the lift moves one arm only
    arm = C.lift_arm(nao)
    subjects = default_lift_subjects()
    intended, keys = _trials(config, k_trial, subjects, config.n_trials)
    hand = C.LiftParams(config.phi, config.q, config.r)
    t0 = time.perf_counter()
    run = jax.jit(
        lambda p, predict: batch_rmse(
            config, q_table, subjects, intended, keys, p, arm=arm, predict=predict
        ),
        static_argnums=1,
    )
    out["rmse_reactive"] = np.asarray(run(hand, False)).tolist()
    out["rmse_predict"] = np.asarray(run(hand, True)).tolist()
    out["table_s"] = time.perf_counter() - t0
    out["rmse_human_human"] = np.asarray(human_human(config, subjects, intended, keys)).tolist()
    predictive = jax.jit(
        lambda p: batch_rmse(
            config,
            q_table,
            subjects,
            intended,
            keys,
            p,
            arm=arm,
            predict=True,
            confidence_kind="predictive",
        )
    )
    out["rmse_predictive_conf"] = np.asarray(predictive(hand)).tolist()
    # one trial traced for Figs. 4.4/4.5
    s0 = jax.tree.map(lambda a: a[0], subjects)
    trace = C.lift_trial(
        keys[0, 0], intended[0, 0], s0, q_table, hand, arm=arm, obs_noise=config.obs_noise
    )
    kf = K.kf_filter(K.constant_acceleration_model(1.0, config.q, config.r), trace.z1_obs)
    out["trace"] = {k: np.asarray(v).tolist() for k, v in trace._asdict().items()}
    out["kf_means"] = np.asarray(kf.means).tolist()
    # the phi sweep (Fig. 4.6): one jitted call over phi x subjects x trials, MJX arm
    phis = jnp.linspace(0.05, 1.0, config.n_phi)
    sweep = jax.jit(
        jax.vmap(
            lambda ph: batch_rmse(
                config,
                q_table,
                subjects,
                intended,
                keys,
                C.LiftParams(ph, config.q, config.r),
                arm=arm,
                predict=True,
            )
        )
    )
    t0 = time.perf_counter()
    lowered = sweep.lower(phis)
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    sweep_rmse = jax.block_until_ready(compiled(phis))
    out["sweep"] = {
        "phi": np.asarray(phis).tolist(),
        "rmse": np.asarray(sweep_rmse.mean(axis=(1, 2))).tolist(),
        "compile_s": t_compile,
        "run_s": time.perf_counter() - t0,
    }
    conf_phi = jax.vmap(
        lambda ph: K.confidence(
            K.likelihood(trace.z1_obs, trace.prediction, kf.pred_variances[:, 0, 0]), ph
        )
    )
    out["sweep"]["confidence"] = np.asarray(conf_phi(jnp.array([0.1, 0.45, 0.9]))).tolist()
    # the irregular case (Fig. 4.7)
    z_irr, k_irr2 = _trials(config, k_irr, subjects, 1, irregular=True)
    irr = C.lift_trial(
        k_irr2[0, 0], z_irr[0, 0], s0, q_table, hand, arm=arm, obs_noise=config.obs_noise
    )
    out["irregular"] = {k: np.asarray(v).tolist() for k, v in irr._asdict().items()}
    # tuning phi, q, r by gradient descent; evaluation on the held-out default subjects
    tuned, history = tune(config, q_table, k_tune, arm=arm if config.tune_arm == "mjx" else None)
    out["tuned"] = [float(v) for v in tuned]
    out["tune_history"] = history
    out["rmse_tuned"] = np.asarray(run(tuned, True)).tolist()
    return out


def irregular_drop(irr, s_pause, threshold=0.5):
    """Steps from the pause's start until the confidence first falls below ``threshold``
    (None if it never does), and whether it rises above it again afterwards."""
    c = np.asarray(irr["confidence"])
    below = np.nonzero(c[s_pause:] < threshold)[0]
    if below.size == 0:
        return None, False
    first = s_pause + int(below[0])
    return int(below[0]), bool((c[first:] >= threshold).any())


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
    lower = int(np.sum(rp < rr))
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
        "velocity feed-forward), not a measurement.",
    )
    lines.append(indented(path))
    sw = out["sweep"]
    best = int(np.argmin(sw["rmse"]))
    tuned = out["tuned"]
    rt = np.asarray(out["rmse_tuned"]).mean()
    rpc = np.asarray(out["rmse_predictive_conf"]).mean()
    irr = out["irregular"]
    s0 = default_lift_subjects()
    pause_step = int(round((1.0 + 0.5 * float(s0.lift_time[0])) / 0.1))
    drop, recovers = irregular_drop(irr, pause_step)
    rows = [
        ["phi sweep: trials x phi values", f"{5 * config.n_trials} x {config.n_phi}"],
        ["phi sweep: compile / run (s)", f"{sw['compile_s']:.1f} / {sw['run_s']:.1f}"],
        [
            "phi sweep: best phi, its mean RMSE (mm)",
            f"{sw['phi'][best]:.3f}, {sw['rmse'][best]:.2f}",
        ],
        [f"phi {config.phi}: mean RMSE (mm)", float(rp.mean())],
        ["tuned (phi, q, r) by gradient descent", ", ".join(f"{v:.3g}" for v in tuned)],
        ["tuned: mean RMSE on held-out subjects (mm)", float(rt)],
        ["tuned vs hand-tuned (RMSE change)", f"{100 * (rt / rp.mean() - 1):+.1f}%"],
        ["predictive confidence (p-value): mean RMSE (mm)", float(rpc)],
        [
            "irregular trial: steps from pause to confidence < 0.5",
            "never" if drop is None else drop,
        ],
        ["irregular trial: confidence recovers above 0.5", recovers],
        ["Table 4.1 runs (both columns, s)", float(out["table_s"])],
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
        "evaluated on the five default subjects with the MJX arm and 2 cm rounding. "
        "Target: 20% lower RMSE than phi 0.45. For scale: rounding every move to 2 cm alone "
        f"leaves an error of about step/sqrt(12) = {20 / np.sqrt(12):.1f} mm RMS.",
    )
    lines.append(indented(path))
    lines.append(_figures(config, store, out))
    return "\n".join(lines)
