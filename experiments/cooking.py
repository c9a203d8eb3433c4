"""Cooperative cooking (thesis chapter 5): bowl prediction, plan inference, lead time.

Wiring only: the trial protocol, the predictors and eqs. 5.1/5.2 are
:mod:`hrijax.tasks.cooking`; the session's plan update is
:func:`hrijax.intent.session_step`. This script runs Tables 5.1/5.2 (default
subjects), many random subjects, the threshold sweep, the Bayesian comparison and a
printed session, and writes the tables beside the thesis'.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import intent as I
from hrijax._xla import single_run_jit
from hrijax.runner.jobs import Hint
from hrijax.runner.store import indented, pyplot
from hrijax.runner.timing import compile_seconds
from hrijax.sim.subjects import SETUPS, default_cook_subjects, random_cook_subjects, transfer
from hrijax.tasks import cooking as task

DESCRIPTION = "Chapter 5: cooperative cooking: bowl prediction from hand motion, plan inference"
# how `hrijax reproduce` schedules it beside the others: seconds alone on the 2-core
# reference machine (README, Speed)
SCHEDULE = Hint(seconds=30.0)
OUTCOMES = ("correct", "none", "wrong")


@dataclasses.dataclass(frozen=True)
class Config(task.Config):
    seed: int = 0
    setups: tuple[int, ...] = (1, 2)  # Fig. 5.6
    thresholds_mm: tuple[float, ...] = (10.0, 50.0, 100.0, 150.0, 200.0)
    thesis_subjects: int = 2  # Tables 5.1/5.2: 2 subjects x 15 trials
    thesis_trials: int = 15
    many_subjects: int = 20
    many_trials: int = 200
    sweep_thresholds: int = 100  # thresholds x trials through one program
    sweep_trials: int = 1000
    sweep_max_mm: float = 400.0
    max_wrong: float = 5.0  # %, for the Bayesian comparison
    time_to_act: float = 1.0  # s, the robot's imperative action
    order: tuple[str, ...] = ("FR", "SP")  # the printed session's order
    session_threshold_mm: float = 150.0  # the printed session's d_thresh
    drop_heights_mm: tuple[float, ...] = (0.0, 50.0, 100.0)  # Table 5.1's sensitivity

    def validate(self):
        super().validate()
        for key in ("setups", "thresholds_mm", "order"):
            if not getattr(self, key):
                raise ValueError(f"config key {key!r} must not be empty")
        for s in self.setups:
            if s not in SETUPS:
                raise ValueError(f"config key 'setups': unknown setup {s}; known {sorted(SETUPS)}")
        if any(t <= 0 for t in self.thresholds_mm) or self.sweep_max_mm <= 0:
            raise ValueError("config key 'thresholds_mm' (and sweep_max_mm) must be > 0")
        if self.thesis_subjects > 5:
            raise ValueError("config key 'thesis_subjects' must be <= 5 (default subjects)")
        I.enumerate_plans(self.order, 3)  # an order that cannot be served is an error


def _line(config, thresholds_m, dims=None):
    """The line-fit predictor at ``thresholds_m`` (scalar or ``(K,)``) with the config's
    motion rule, in ``dims`` (default the config's: the table plane): ``trials ->
    Outcome`` (NumPy), through :func:`~hrijax.tasks.cooking.evaluate_many`'s programs (one
    per setting and threshold block, shared by every call site, trial set and setup)."""
    dims = tuple(config.dims if dims is None else dims)
    return lambda trials: task.evaluate_many(
        trials, thresholds_m, min_motion=config.min_motion, window=config.window, dims=dims
    )


DIMS = {"2-D": (0, 1), "3-D": (0, 1, 2)}


def thesis_protocol(config, key, setup):
    """Tables 5.1/5.2 as the thesis ran them: for each threshold, fresh trials (the
    default subjects x ``thesis_trials``). ``{"2-D" | "3-D": (S, K, 5)}``: both
    distances on the same trials."""
    out = {name: [] for name in DIMS}
    fns = {name: (lambda trials, t, d=d: _line(config, t, d)(trials)) for name, d in DIMS.items()}
    for k, t in enumerate(config.thresholds_mm):
        trials = task.sample(
            jax.random.fold_in(key, 100 + k), config, config.thesis_subjects,
            config.thesis_trials, setup=setup, subjects="default",
        )  # fmt: skip
        for name, f in fns.items():
            out[name].append(_table(task.summarize(f(trials, t / 1e3)).per_subject))
    return {name: np.stack(v, 1).tolist() for name, v in out.items()}


def drop_height_sensitivity(config, key, setup=1):
    """Table 5.1 over ``drop_heights_mm`` on the many-subject trials (same keys, only
    the release height changes): ``{height: {"2-D" | "3-D": (K, 5) mean over subjects}}``."""
    th = jnp.asarray(config.thresholds_mm) / 1e3
    subjects = random_cook_subjects(jax.random.fold_in(key, 2), config.many_subjects)
    out = {}
    for h in config.drop_heights_mm:
        at = dataclasses.replace(config, drop_height=h / 1e3)
        trials = task.sample(
            jax.random.fold_in(key, 3), at, config.many_subjects, config.many_trials,
            setup=setup, subjects=subjects,
        )  # fmt: skip
        out[str(h)] = {
            name: _table(task.summarize(_line(config, th, d)(trials)).mean).tolist()
            for name, d in DIMS.items()
        }
    return out


def _pool(outcome):
    """All subjects' trials as one subject: ``(S, N, ...)`` -> ``(1, S * N, ...)``."""
    return jax.tree.map(lambda a: a.reshape(1, -1, *a.shape[2:]), outcome)


def _table(measures):
    """:class:`~hrijax.tasks.cooking.Measures` -> ``(..., 5)`` numpy (the tables' columns)."""
    return np.stack([np.asarray(m, np.float64) for m in measures], -1)


BAYES_VARIANTS = tuple(
    (model, beta, dims)
    for model in ("direction", "progress")
    for beta in (25.0, 50.0, 100.0, 200.0)
    for dims in ((0, 1, 2), (0, 1))
)


def compare_bayes(config, setup, key):
    """Each predictor's settings chosen on half the subjects (longest lead with wrong <=
    ``max_wrong`` %), then evaluated on the other half: lead (s), correct and wrong %.

    The line fit chooses its threshold; the Bayesian predictor its posterior threshold,
    its model (heading or progress), rationality ``beta`` and whether it looks at 3-D
    or table-plane motion.
    """
    subjects = random_cook_subjects(key, config.many_subjects)
    trials = task.sample(
        jax.random.fold_in(key, 7),
        config,
        config.many_subjects,
        config.many_trials // 2,
        setup=setup,
        subjects=subjects,
    )
    half = config.many_subjects // 2
    line_th = jnp.linspace(0.005, config.sweep_max_mm / 1e3, 50)
    post_th = 1.0 - jnp.logspace(-4, np.log10(0.5), 50)

    def curve(outcome, sl):  # (K, 5) over the subjects in sl, pooled
        part = jax.tree.map(lambda a: np.asarray(a)[sl], outcome)
        return _table(task.summarize(_pool(part)).per_subject)[0]

    candidates = [("line fit", _line(config, line_th), line_th, "")]
    candidates += [
        (
            "bayesian",
            partial(
                task.evaluate_many, thresholds=post_th, predictor="bayes", beta=b, dims=d, model=m
            ),
            post_th,
            f"{m}, beta {b:g}/m, {'xyz' if len(d) == 3 else 'xy'}",
        )
        for m, b, d in BAYES_VARIANTS
    ]
    res = {}
    for name, fn, th, label in candidates:
        outcome = fn(trials)
        train = curve(outcome, slice(0, half))
        ok = (train[:, 2] <= config.max_wrong) & ~np.isnan(train[:, 3])
        k = int(np.argmax(np.where(ok, train[:, 3], -np.inf)))
        train_lead = float(train[k, 3]) if ok.any() else -np.inf
        if name in res and train_lead <= res[name]["train_lead_s"]:
            continue
        test = curve(outcome, slice(half, None))
        res[name] = {
            "threshold": float(th[k]),
            "settings": label,
            "train_lead_s": train_lead,
            "lead_s": float(test[k, 3]) if ok.any() else float("nan"),
            "correct": float(test[k, 0]),
            "wrong": float(test[k, 2]),
            "curve": test.tolist(),
            "thresholds": np.asarray(th).tolist(),
        }
    return res


def _plan_text(order, bowls) -> str:
    return ", ".join(f"{d}->B{b + 1}" for d, b in zip(order, bowls, strict=True))


@single_run_jit(static_argnums=0)  # a few calls: LLVM's lowest level
def _session_transfer(config, key, n, subject, spot, bowls, b):
    """The session's ``n``-th human transfer (to ``bowls[b]``) and the line fit's first
    prediction on it: ``(pick, drop, step, bowl)`` ints (step and bowl -1 without a
    prediction). One program for every item (op by op, the first item compiled about
    a hundred small programs)."""
    goal = task.drop_point(config, jax.random.fold_in(key, 100 + n), bowls[b])
    tr = transfer(
        jax.random.fold_in(key, n),
        subject,
        spot,
        goal,
        n_steps=config.n_steps,
        dt=config.dt,
        hold=config.hold,
    )
    pick = jnp.argmax(tr.moving)
    drop = config.n_steps - jnp.argmax(tr.moving[::-1])
    fp = I.first_prediction(
        tr.path,
        bowls,
        config.session_threshold_mm / 1e3,
        start=pick,
        stop=drop,
        min_motion=config.min_motion,
    )
    return pick, drop, fp.step, fp.bowl


def cooking_session(config, key, setup=1):
    """A session printed step by step (Figs. 5.4/5.5): plans, prediction, pruning, action."""
    st = SETUPS[setup]
    bowls = jnp.asarray(st["bowls"])
    plans = I.enumerate_plans(config.order, len(st["bowls"]))
    ing = plans.ingredients
    robot = np.array([i == "eggs" for i in ing])  # the robot handles the eggs
    human_items = [i for d in config.order for i in I.MENU[d] if i != "eggs"]
    rng = np.random.default_rng(config.seed)
    true_plan = plans.assignment[rng.integers(len(plans.assignment))]
    subject = jax.tree.map(lambda a: a[0], default_cook_subjects())
    state = I.session_start(plans.plans)
    step_fn = jax.jit(partial(I.session_step, plans.plans))
    lines = [
        f"   order {list(config.order)}, {len(plans.plans)} plans; robot handles eggs; "
        f"the human's hidden plan puts {_plan_text(config.order, true_plan)}"
    ]

    def show(valid):
        return "; ".join(
            " ".join(
                f"{d}->B{b + 1}" for d, b in zip(plans.dishes, plans.assignment[p], strict=True)
            )
            for p in np.nonzero(np.asarray(valid))[0]
        )

    lines.append(f"   valid plans: {show(state.valid)}")
    t_clock = 0.0
    gained = []
    for n, item in enumerate(human_items):
        contents = np.asarray(state.contents)
        dish = next(
            d
            for d in config.order
            if item in I.MENU[d]
            and not all(
                contents[true_plan[config.order.index(d)], ing.index(i)]
                for i in I.MENU[d]
                if i != "eggs"
            )
        )
        b = int(true_plan[config.order.index(dish)])
        spot = jnp.asarray(st["ingredients"][ing.index(item) % len(st["ingredients"])])
        pick, drop, step, pb = (
            int(v) for v in _session_transfer(config, key, n, subject, spot, bowls, b)
        )
        lines.append(
            f"   t={t_clock:5.2f} s  human picks {item} "
            f"(drops it in B{b + 1} at t={t_clock + drop * config.dt:.2f} s)"
        )
        state, report = step_fn(state, ing.index(item), pb, b, robot)
        if step >= 0:
            lines.append(
                f"   t={t_clock + step * config.dt:5.2f} s  predicted: {item} -> B{pb + 1}; "
                f"plans left: {show(report.predicted_valid) or 'none (prediction ignored)'}"
            )
        else:
            lines.append("            no prediction; the robot waits for the drop")
        for bb, ii in zip(*np.nonzero(np.asarray(report.actions)), strict=True):
            start = t_clock + (step if step >= 0 else drop) * config.dt
            lines.append(
                f"   t={start:5.2f} s  robot: imperative action, {ing[ii]} -> B{bb + 1} "
                f"(done at t={start + config.time_to_act:.2f} s)"
            )
            gained.append(((drop - step) * config.dt) if step >= 0 else 0.0)
        lines.append(f"            after the drop, valid plans: {show(state.valid)}")
        t_clock += drop * config.dt
    lines.append(
        "   robot actions started ahead of the drop by "
        f"{', '.join(f'{g:.2f}' for g in gained) or '-'} s"
    )
    return "\n".join(lines)


def run_all(config):
    key = jax.random.PRNGKey(config.seed)
    th = jnp.asarray(config.thresholds_mm) / 1e3
    out = {}
    for setup in config.setups:
        ks = jax.random.fold_in(key, setup)
        sample = partial(task.sample, config=config, setup=setup)
        res = {}
        res["thesis_protocol"] = thesis_protocol(config, jax.random.fold_in(ks, 1), setup)
        many = random_cook_subjects(jax.random.fold_in(ks, 2), config.many_subjects)
        trials = sample(
            jax.random.fold_in(ks, 3),
            n_subjects=config.many_subjects,
            n_trials=config.many_trials,
            subjects=many,
        )
        for d in DIMS.values():
            summary = task.summarize(_line(config, th, d)(trials))
            tag = "" if d == tuple(config.dims) else "_other"
            res["many_mean" + tag] = _table(summary.mean).tolist()
            res["many_std" + tag] = _table(summary.std).tolist()
        if setup == 1 and config.drop_heights_mm:
            res["drop_height"] = drop_height_sensitivity(config, ks, setup)
        # the sweep: sweep_thresholds x sweep_trials through one program (chunks of trials)
        sweep_th = jnp.linspace(0.005, config.sweep_max_mm / 1e3, config.sweep_thresholds)
        n_sub = 10
        sw = sample(
            jax.random.fold_in(ks, 5),
            n_subjects=n_sub,
            n_trials=config.sweep_trials // n_sub,
            subjects=random_cook_subjects(jax.random.fold_in(ks, 4), n_sub),
        )
        t0, c0 = time.perf_counter(), compile_seconds()
        outcome = _line(config, sweep_th)(sw)
        tr, tc = time.perf_counter() - t0, compile_seconds() - c0
        res["sweep"] = {
            "thresholds_mm": (1e3 * np.asarray(sweep_th)).tolist(),
            "summary": _table(task.summarize(_pool(outcome)).per_subject)[0].tolist(),
            "compile_s": tc,
            "run_s": tr,
            "trials": int(sw.target.size),
        }
        res["bayes"] = compare_bayes(config, setup, jax.random.fold_in(ks, 6))
        res["example_paths"] = np.asarray(trials.paths[0, :6]).tolist()
        out[str(setup)] = res
    return out


def _figures(config, store, out):
    plt = pyplot()
    if plt is None:
        return "   (figures skipped: install the plot extra for matplotlib)"
    paths = []
    fig, axes = plt.subplots(1, len(config.setups), figsize=(5 * len(config.setups), 4))
    axes = np.atleast_1d(axes)
    for ax, setup in zip(axes, config.setups, strict=True):
        st = SETUPS[setup]
        for p in out[str(setup)]["example_paths"]:
            p = np.asarray(p)
            ax.plot(p[:, 0], p[:, 1], lw=1)
        ax.scatter(*st["bowls"][:, :2].T, s=200, marker="o", facecolors="none", edgecolors="k")
        ax.scatter(*st["ingredients"][:, :2].T, marker="s", color="g")
        for b, xy in enumerate(st["bowls"][:, :2]):
            ax.annotate(f"B{b + 1}", xy, xytext=(6, 6), textcoords="offset points")
        ax.set_aspect("equal")
        ax.set_title(f"setup {setup} (Fig. 5.6), hand paths")
    paths.append(store.save_figure(fig, "setups"))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for setup in config.setups:
        sw = out[str(setup)]["sweep"]
        th, s = np.asarray(sw["thresholds_mm"]), np.asarray(sw["summary"])
        for j, ls in zip(range(3), ("-", ":", "--"), strict=True):
            axes[0].plot(th, s[:, j], ls, label=f"setup {setup} {OUTCOMES[j]}")
        axes[1].plot(th, s[:, 3], label=f"setup {setup}")
    axes[0].set_xlabel("d_thresh (mm)")
    axes[0].set_ylabel("% of trials")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("d_thresh (mm)")
    axes[1].set_ylabel("lead time (s), correct predictions")
    axes[1].legend()
    fig.suptitle(
        f"threshold sweep, {out[str(config.setups[0])]['sweep']['trials']} trials per setup"
    )
    paths.append(store.save_figure(fig, "threshold_sweep"))
    fig, axes = plt.subplots(1, len(config.setups), figsize=(5 * len(config.setups), 3.6))
    axes = np.atleast_1d(axes)
    for ax, setup in zip(axes, config.setups, strict=True):
        for name, r in out[str(setup)]["bayes"].items():
            c = np.asarray(r["curve"])
            ax.plot(c[:, 2], c[:, 3], ".-", label=name)
        ax.axvline(config.max_wrong, ls="--", color="k")
        ax.set_xlabel("wrong predictions (%)")
        ax.set_ylabel("lead time (s)")
        ax.set_title(f"setup {setup}: lead vs wrong")
        ax.legend()
    paths.append(store.save_figure(fig, "bayes_vs_line"))
    return "\n".join(f"   figure: {p}" for p in paths)


def _ci(mean, std, n):
    """``mean +- 1.96 std / sqrt(n)``, as text (a 95 % CI across ``n`` subjects)."""
    h = 1.96 * std / np.sqrt(n)
    return f"{mean:.1f} [{mean - h:.1f}, {mean + h:.1f}]"


def _claims(config, store, claims, out, dims_name):
    """Record chapter 5's claims; returns the summary lines."""
    n = config.many_subjects
    depends = (
        f"{dims_name} distance; Fig. 5.6 layouts read from the text (numbers ours); "
        f"drop_height {1e3 * config.drop_height:.0f} mm, min_motion "
        f"{1e3 * config.min_motion:.0f} mm, per-bowl ahead test, {1 / config.dt:.0f} Hz "
        "(ours); simulated cooks"
    )
    th = list(config.thresholds_mm)
    peaks = ", ".join(f"setup {c[0]}: {c[1]:.0f} mm ({c[2]:.2f} s)" for c in claims)
    peak_ok = all(100 <= c[1] <= 150 for c in claims)
    store.claim(
        "lead peaks at moderate thresholds, d_thresh 100-150 mm",
        "100-150 mm, both setups",
        f"sweep peak {peaks}",
        "holds" if peak_ok else "fails",
        depends + f"; sweep of {config.sweep_thresholds} thresholds x {config.sweep_trials} trials",
        where="5.5",
    )
    worst = []
    for c in claims:
        mean, std = c[3], c[4]
        k = int(np.argmax(mean[:, 2]))
        worst.append((c[0], th[k], mean[k, 2], std[k, 2]))
    upper = [w[2] + 1.96 * w[3] / np.sqrt(n) for w in worst]
    store.claim(
        "wrong predictions stay below 10 %",
        "< 10 % (its own Table 5.2 has 13-20 % for subject 2)",
        "; ".join(f"setup {w[0]} worst at {w[1]:.0f} mm: {_ci(w[2], w[3], n)} %" for w in worst),
        "holds" if max(upper) < 10 else ("fails" if min(w[2] for w in worst) >= 10 else "mixed"),
        depends + f"; {n} random subjects x {config.many_trials} trials, 95 % CI across subjects",
        where="5.5",
    )
    if 10.0 in th and 50.0 in th:
        k10 = th.index(10.0)
        none10 = [(c[0], c[3][k10, 1], c[4][k10, 1]) for c in claims]
        store.claim(
            "at very small thresholds (10 mm) predictions are mostly not made, but some are",
            "no prediction in 33-67 % of trials at 10 mm, correct 33-67 %",
            "; ".join(f"setup {x[0]}: none {_ci(x[1], x[2], n)} %" for x in none10),
            "holds" if all(25 <= x[1] <= 90 for x in none10) else "fails",
            depends + "; holds = 25-90 % none",
            where="5.5",
        )
    if 150.0 in th and 200.0 in th:
        k150, k200 = th.index(150.0), th.index(200.0)
        more = [(c[0], c[3][k150, 1], c[3][k200, 1]) for c in claims]
        store.claim(
            "at large thresholds (200 mm) no-predictions increase (two bowls within d_thresh)",
            "none 0-13 % at 150 mm -> 33-53 % at 200 mm",
            "; ".join(f"setup {x[0]}: none {x[1]:.1f} % -> {x[2]:.1f} %" for x in more),
            "holds" if all(x[2] > x[1] + 5 for x in more) else "fails",
            depends + "; holds = at least 5 points more",
            where="5.5",
        )
    if len(claims) == 2:
        m1, m2 = claims[0][3], claims[1][3]
        harder = np.mean(m2[:, 0]) < np.mean(m1[:, 0]) and np.mean(m2[:, 2]) > np.mean(m1[:, 2])
        store.claim(
            "setup 2 (bowls in similar directions) is harder: fewer correct, more wrong",
            "stated; Table 5.2 vs 5.1",
            f"correct {np.mean(m1[:, 0]):.1f} % vs {np.mean(m2[:, 0]):.1f} %, wrong "
            f"{np.mean(m1[:, 2]):.1f} % vs {np.mean(m2[:, 2]):.1f} % (mean over thresholds)",
            "holds" if harder else "fails",
            depends,
            where="5.5",
        )
    gains = []
    for setup in config.setups:
        b = out[str(setup)]["bayes"]
        line, bay = b["line fit"], b["bayesian"]
        gain = 100 * (bay["lead_s"] / line["lead_s"] - 1) if line["lead_s"] > 0 else float("nan")
        gains.append((setup, gain, bay["wrong"]))
    ok = all(g[1] >= 25 and g[2] <= config.max_wrong for g in gains)
    store.claim(
        f"beyond the thesis: a Bayesian goal posterior gives >= 25 % more lead than the "
        f"line fit at <= {config.max_wrong:.0f} % wrong (held-out subjects)",
        "-",
        "; ".join(f"setup {g[0]}: {g[1]:+.0f} % ({g[2]:.1f} % wrong)" for g in gains),
        "holds" if ok else "fails",
        depends + "; settings chosen on half the subjects, measured on the other half",
        where="beyond 5.5",
    )
    return [store.claims_line()]


def run(config: Config, store) -> str:
    from hrijax.runner.thesis import thesis_tables

    out = store.cell("cooking", lambda: run_all(config))
    th = thesis_tables()
    lines = []
    header = [
        "d_thresh (mm)",
        "subject",
        "correct %",
        "none %",
        "wrong %",
        "lead (s)",
        "lead %",
        "thesis correct %",
        "thesis none %",
        "thesis wrong %",
        "thesis lead (s)",
        "thesis lead %",
    ]
    claims = []
    other = "3-D" if tuple(config.dims) == (0, 1) else "2-D"
    mine = "2-D" if other == "3-D" else "3-D"
    for setup in config.setups:
        tname = f"table_5_{setup}"
        thesis = th.get(tname, {})
        for dname in (mine, other):
            res = np.asarray(out[str(setup)]["thesis_protocol"][dname])  # (S, K, 5)
            rows = []
            for k, t in enumerate(config.thresholds_mm):
                for s in range(res.shape[0]):
                    ref = thesis.get(f"subject_{s + 1}")
                    ti = (
                        thesis.get("thresholds_mm", []).index(t)
                        if t in thesis.get("thresholds_mm", [])
                        else None
                    )
                    ref_row = list(ref[ti]) if ref is not None and ti is not None else [""] * 5
                    rows.append([t, f"S{s + 1}", *[float(v) for v in res[s, k]], *ref_row])
            suffix = "" if dname == mine else "_" + dname.replace("-", "").lower()
            path = store.write_table(
                f"table_5_{setup}{suffix}",
                header,
                rows,
                title=f"Table 5.{setup}: setup {setup}, {config.thesis_trials} fresh trials per "
                f"subject and threshold, {dname} distance"
                + (" (default)" if dname == mine else ""),
                note="Lead over correct predictions only (eqs. 5.1, 5.2; t = 0 at the start of "
                "the trial). NaN: no correct prediction in the cell. 2-D: the bowl's distance to "
                "the fitted line in the table plane; 3-D: in space (the hand releases "
                f"{1e3 * config.drop_height:.0f} mm above the bowl).",
            )
            lines.append(indented(path))
        mean = np.asarray(out[str(setup)]["many_mean"])
        std = np.asarray(out[str(setup)]["many_std"])
        mean_o = np.asarray(out[str(setup)]["many_mean_other"])
        std_o = np.asarray(out[str(setup)]["many_std_other"])
        rows = [
            [t, d, *[f"{m[k, j]:.1f} +- {sd[k, j]:.1f}" for j in range(3)],
             f"{m[k, 3]:.2f} +- {sd[k, 3]:.2f}", f"{m[k, 4]:.1f} +- {sd[k, 4]:.1f}"]
            for k, t in enumerate(config.thresholds_mm)
            for d, m, sd in ((mine, mean, std), (other, mean_o, std_o))
        ]  # fmt: skip
        path = store.write_table(
            f"table_5_{setup}_many",
            ["d_thresh (mm)", "distance", "correct %", "none %", "wrong %", "lead (s)", "lead %"],
            rows,
            title=f"Setup {setup}: {config.many_subjects} random subjects x "
            f"{config.many_trials} trials",
            note="Mean +- standard deviation across subjects (the same trials for both distances).",
        )
        lines.append(indented(path))
        sw = out[str(setup)]["sweep"]
        s = np.asarray(sw["summary"])
        best = int(np.nanargmax(s[:, 3]))
        claims.append((setup, sw["thresholds_mm"][best], s[best, 3], mean, std))
        lines.append(
            f"   setup {setup} sweep ({mine}): {len(sw['thresholds_mm'])} thresholds x "
            f"{sw['trials']} trials, "
            f"compile {sw['compile_s']:.1f} s, run {sw['run_s']:.2f} s; lead peaks at "
            f"{sw['thresholds_mm'][best]:.0f} mm ({s[best, 3]:.2f} s, correct {s[best, 0]:.0f}%, "
            f"wrong {s[best, 2]:.1f}%); correct predictions peak at "
            f"{sw['thresholds_mm'][int(np.argmax(s[:, 0]))]:.0f} mm ({np.max(s[:, 0]):.0f}%)"
        )
    if "drop_height" in out[str(config.setups[0])]:
        dh = out[str(config.setups[0])]["drop_height"]
        rows = [
            [float(h), t, d, *[round(float(v), 2) for v in np.asarray(dh[h][d])[k]]]
            for h in dh
            for d in (mine, other)
            for k, t in enumerate(config.thresholds_mm)
        ]
        path = store.write_table(
            "table_5_1_drop_height",
            [
                "drop height (mm)",
                "d_thresh (mm)",
                "distance",
                "correct %",
                "none %",
                "wrong %",
                "lead (s)",
                "lead %",
            ],  # fmt: skip
            rows,
            title=f"Table 5.1 against the release height (setup {config.setups[0]}, "
            f"{config.many_subjects} x {config.many_trials} trials)",
            note="drop_height is ours (the thesis does not say where the hand releases); "
            "mean over subjects. The same trials at every height except for the release "
            "point.",
        )
        lines.append(indented(path))
    rows = []
    for setup in config.setups:
        b = out[str(setup)]["bayes"]
        line, bay = b["line fit"], b["bayesian"]
        gain = 100 * (bay["lead_s"] / line["lead_s"] - 1) if line["lead_s"] > 0 else float("nan")
        rows.append(
            [
                setup,
                line["threshold"] * 1e3,
                line["lead_s"],
                line["wrong"],
                f"{bay['threshold']:.4f} ({bay['settings']})",
                bay["lead_s"],
                bay["wrong"],
                gain,
            ]
        )
    path = store.write_table(
        "bayes_vs_line",
        [
            "setup",
            "line d_thresh (mm)",
            "line lead (s)",
            "line wrong %",
            "posterior threshold (model)",
            "bayes lead (s)",
            "bayes wrong %",
            "lead gain %",
        ],
        rows,
        title=f"Bayesian goal inference vs the line fit at <= {config.max_wrong:.0f}% wrong",
        note=f"Each predictor's threshold chosen (50-value sweeps) for the longest lead with wrong "
        f"<= {config.max_wrong}% on half of {config.many_subjects} random subjects, lead and "
        f"wrong % measured on the other half; the Bayesian model (heading or "
        "progress), beta and plane are chosen on the same training half. "
        "Target: +25% lead on both setups.",
    )
    lines.append(indented(path))
    lines += _claims(config, store, claims, out, mine)
    lines.append("   a cooking session (setup 1):")
    lines.append(cooking_session(config, jax.random.PRNGKey(config.seed + 1)))
    lines.append(_figures(config, store, out))
    return "\n".join(lines)
