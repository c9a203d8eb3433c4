"""Command line: ``hrijax list``, ``hrijax reproduce [NAMES...]``, ``hrijax demo``, and
for the lab ``hrijax learn-gesture REC... --plates ... --out F``, ``hrijax replay F`` and
``hrijax learn-reach REC... --table ... --hand H --out F``."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np


def _cpu_devices(args) -> None:
    """One CPU host device per core (``--cpu-devices``, default: every core of this
    process's share), so ``device_map``/``sharded_map`` sweeps run on all cores, and
    XLA:CPU's small-loop threshold (:func:`hrijax._xla.set_small_loop_threshold`); set
    before JAX starts its backends. What the user sets in ``XLA_FLAGS`` wins."""
    import os

    import jax

    from hrijax._xla import set_small_loop_threshold
    from hrijax.runner.distributed import DistributedArgsError

    set_small_loop_threshold()
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    n = args.cpu_devices
    if n is None:
        multi = args.cluster or (args.num_processes or 1) > 1
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        n = 1 if multi else max(1, cores or os.cpu_count() or 1)
    if n < 1:
        raise DistributedArgsError(f"--cpu-devices must be >= 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # JAX already ran in this process (cli.main called from Python)
        if args.cpu_devices is not None and len(jax.devices("cpu")) != n:
            raise DistributedArgsError(
                "--cpu-devices must be set before JAX starts: run hrijax in a fresh process"
            ) from None


def _jobs(args, names, processes) -> int:
    """How many experiments run at once (``--jobs``; default: one per core)."""
    import os

    from hrijax.runner.distributed import DistributedArgsError

    if args.run_report is not None:  # a child of a parallel run runs its one experiment
        return 1
    if args.jobs is not None and args.jobs < 1:
        raise DistributedArgsError(f"--jobs must be >= 1, got {args.jobs}")
    if processes.count > 1:
        if (args.jobs or 1) > 1:
            raise DistributedArgsError("--jobs > 1 cannot be combined with --num-processes")
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(len(names), args.jobs if args.jobs is not None else cores or 1))


def _child_command(args, name, report) -> list[str]:
    """The ``hrijax reproduce`` command line that runs ``name`` alone, with this
    run's settings, and writes its :class:`~hrijax.runner.jobs.RunRecord` to ``report``."""
    from hrijax.runner.jobs import child_python

    cmd = [*child_python(), "reproduce", name, "--out", args.out, "--run-report", str(report)]
    cmd += ["--quick"] * args.quick + ["--force"] * args.force
    cmd += [x for kv in args.set or () for x in ("--set", kv)]
    if args.no_compile_cache:
        cmd.append("--no-compile-cache")
    elif args.compile_cache:
        cmd += ["--compile-cache", args.compile_cache]
    if args.cpu_devices is not None:
        cmd += ["--cpu-devices", str(args.cpu_devices)]
    return cmd


def _reproduce(args) -> int:
    from hrijax.runner import distributed

    _cpu_devices(args)
    processes = distributed.initialize(
        args.num_processes, args.process_id, args.coordinator, cluster=args.cluster
    )
    from hrijax.runner import (
        EXPERIMENTS,
        parse_set,
    )
    from hrijax.runner.report import write_claims, write_index
    from hrijax.runner.store import interrupts_remembered, lock_store, raise_if_interrupted

    names = args.names or list(EXPERIMENTS)
    overrides = parse_set(args.set)
    jobs = _jobs(args, names, processes)
    runs, failed = [], []

    def waiting(pid):
        print(f"{args.out} is in use by another hrijax run (pid {pid}); waiting for it")

    # one run per results folder at a time (processes of one distributed run share it;
    # the children of a parallel run work under their parent's lock)
    alone = processes.count == 1 and args.run_report is None
    lock = lock_store(Path(args.out), on_wait=waiting) if alone else None
    from hrijax.runner.timing import cpu_seconds

    t0, cpu0 = time.perf_counter(), cpu_seconds()
    with lock or contextlib.nullcontext(), interrupts_remembered():
        if jobs > 1:
            failed = _run_in_children(args, names, overrides, jobs, runs)
        else:
            _run_experiments(args, names, overrides, processes, runs)
        raise_if_interrupted()  # a Ctrl-C that Python dropped (see interrupts_remembered)
    if args.run_report is not None:
        runs[0].dump(Path(args.run_report))
        return 0
    if jobs > 1:
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
        print(f"all: {wall:.1f} s wall, {cpu:.1f} s of CPU, {jobs} experiments at a time")
    if processes.index == 0:
        claims = write_claims(Path(args.out), quick=args.quick)
        if claims is not None:
            print(f"claims: {claims}")
        index = write_index(Path(args.out), runs, quick=args.quick, processes=processes, jobs=jobs)
        print(f"index: {index}")
    distributed.shutdown()
    if failed:
        print(f"hrijax reproduce: {', '.join(failed)} failed (see above)", file=sys.stderr)
        return 1
    return 0


def _run_in_children(args, names, overrides, jobs, runs) -> list[str]:
    """Every experiment in a child process, ``jobs`` at a time (:mod:`hrijax.runner.jobs`);
    the configs are checked here first, so a bad key fails once, before any child starts.
    Appends the records of those that ran to ``runs``; returns the names that failed."""
    from hrijax.runner import load_config, load_experiment
    from hrijax.runner.jobs import hint_of, run_jobs

    hints = {}
    for name in names:
        module, path = load_experiment(name)
        load_config(module.Config, path, quick=args.quick, overrides=overrides)
        hints[name] = hint_of(module)
    _build_kernels()
    print(
        f"running {len(names)} experiments, {jobs} at a time, each in a process of its own "
        "(--jobs 1: one after another in this one); each one's output comes when it ends"
    )
    done, failed = run_jobs(
        names,
        lambda name, report: _child_command(args, name, report),
        jobs,
        hints=hints,
        on_done=lambda text: print(text, flush=True),
    )
    runs += done
    return failed


def _build_kernels() -> None:
    """Build the C kernels (:mod:`hrijax._native`) here, before the children
    start, so that no child builds them while the others wait on its lock inside their
    first compile; says how long a build took (a cached one is loaded in milliseconds)."""
    from hrijax import _native

    t0 = time.perf_counter()
    if _native.available() and time.perf_counter() - t0 > 0.5:
        print(f"built the C kernels ({time.perf_counter() - t0:.1f} s)", flush=True)


def _run_experiments(args, names, overrides, processes, runs) -> None:
    from hrijax.runner import (
        EXPERIMENTS,
        ResultStore,
        config_to_dict,
        distributed,
        load_config,
        load_experiment,
    )
    from hrijax.runner.jobs import RunRecord
    from hrijax.runner.timing import (
        compile_profile,
        compile_seconds,
        cpu_seconds,
        enable_compilation_cache,
        top_compiles,
    )

    if not args.no_compile_cache:  # default: beside the results, so reruns load them
        enable_compilation_cache(args.compile_cache or Path(args.out) / ".jax_cache")
    for name in names:
        module, path = load_experiment(name)
        config = load_config(module.Config, path, quick=args.quick, overrides=overrides)
        store = ResultStore(
            Path(args.out), name, config_to_dict(config), force=args.force, process=processes
        )
        where = f" (process {processes.index} of {processes.count})" if processes.count > 1 else ""
        print(f"== {name}: {EXPERIMENTS[name]}  ->  {store.dir}{where}")
        t0, c0, p0, cpu0 = time.perf_counter(), compile_seconds(), compile_profile(), cpu_seconds()
        summary = module.run(config, store)
        seconds, compiling = time.perf_counter() - t0, compile_seconds() - c0
        cpu = cpu_seconds() - cpu0
        print(summary)
        running = seconds - compiling
        print(
            f"   ({seconds:.1f} s: {compiling:.1f} s compiling, {running:.1f} s running; "
            f"{cpu:.1f} s of CPU)"
        )
        top = top_compiles(p0, compile_profile())
        if top:
            most = ", ".join(f"{f} {s:.1f} s ({c}x)" for f, s, c in top)
            print(f"   most compile time: {most}")
        seed = store.config.get("seed", "-")
        runs.append(RunRecord(name, seed, seconds, compiling, list(store.outputs), cpu))
        distributed.barrier(f"hrijax-{name}")


def parse_plates(specs) -> dict:
    """``["torso=T1,T2,T3,upper=U1,U2,U3", "lower=L1,L2,L3"]`` -> ``{plate: [labels]}``."""
    plates: dict[str, list[str]] = {}
    current = None
    for spec in specs or []:
        for token in spec.replace(";", ",").split(","):
            token = token.strip()
            if not token:
                continue
            if "=" in token:
                current, token = (t.strip() for t in token.split("=", 1))
                if current in plates:
                    raise ValueError(f"--plates names plate {current!r} twice")
                plates[current] = []
            if current is None:
                raise ValueError(
                    f"--plates: marker {token!r} before any 'plate=' (e.g. torso=T1,T2,T3)"
                )
            if token:
                plates[current].append(token)
    return plates


def _learn_gesture(args) -> int:
    from hrijax import io
    from hrijax.tasks import gestures

    plates = parse_plates(args.plates)
    config = gestures.Config(n_steps=args.n_steps)
    angles, info = [], []
    for path in args.recordings:
        markers = io.read_markers(path, units=args.units)
        a = gestures.recorded_angles(markers, plates)
        seen = float((~np.isnan(a).any(axis=1)).mean())
        angles.append(a)
        info.append({"file": str(path), "frames": int(a.shape[0]), "rate_hz": markers.rate})
        print(f"   {path}: {a.shape[0]} frames at {markers.rate:g} Hz, plates seen in {seen:.0%}")
    result = gestures.learn(angles, config)
    out = io.save(
        args.out,
        result,
        config={"recordings": info, "plates": plates, "gesture": dataclasses.asdict(config)},
        units={"trajectory": "rad", "joints": list(gestures.JOINTS)},
    )
    print(f"learned {result.trajectory.shape[0]} samples x {len(gestures.JOINTS)} joints -> {out}")
    return 0


def _learn_reach(args) -> int:
    import jax

    from hrijax import io
    from hrijax.tasks import reaching

    config = reaching.Config(n_steps=args.n_steps, n_components=args.components)
    paths = []
    for path in args.recordings:
        markers = io.read_markers(path, units=args.units)
        paths.append(reaching.recorded_reach(markers, args.table, args.hand))
        seen = float((~np.isnan(paths[-1]).any(axis=1)).mean())
        print(f"   {path}: {len(paths[-1])} frames at {markers.rate:g} Hz, seen in {seen:.0%}")
    gmm, _, demos = reaching.learn(jax.random.PRNGKey(args.seed), paths, config)
    out = io.save(
        args.out,
        gmm,
        config={
            "recordings": [str(p) for p in args.recordings],
            "table": args.table,
            "hand": args.hand,
            "reaching": dataclasses.asdict(config),
            "seed": args.seed,
        },
        units={"inputs": "t in [0, 1]", "outputs": "m, the table's frame"},
    )
    end = np.asarray(demos[:, -1]).mean(0)
    print(f"learned a {gmm.weights.shape[0]}-component GMM on (t, x, y, z) -> {out}")
    print(f"   mean end point in the table frame: {np.round(1e3 * end, 1)} mm")
    return 0


def _replay(args) -> int:
    from hrijax import io, robot
    from hrijax.tasks import gestures

    learned = io.load(args.model)
    if not hasattr(learned, "trajectory"):
        raise ValueError(f"{args.model}: expected a learned gesture (generalized_trajectory)")
    targets = gestures.arm_targets(learned.trajectory)
    backend = robot.open_robot(args.robot, period=args.period)
    arm = robot.SafetyLayer(backend, max_speed_fraction=args.speed)
    try:
        played = robot.replay(arm, targets, max_speed_fraction=args.speed)
    finally:
        arm.close()
    limits = arm.limits
    outside = ((targets < limits.lower) | (targets > limits.upper)).mean(axis=0)
    err = np.sqrt(np.mean((played.executed - targets) ** 2, axis=0))
    print(f"replayed {len(targets)} periods of {args.period:g} s on {args.robot}")
    print(f"   {'joint':<16}{'RMS error (rad)':>16}{'outside range':>15}")
    for name, e, o in zip(robot.RIGHT_ARM, err, outside, strict=True):
        print(f"   {name:<16}{e:>16.4f}{o:>15.0%}")
    print(f"   safety layer: {played.range_clamps} range and {played.speed_clamps} speed clamps")
    if args.plot:
        _plot_replay(args.plot, played, targets)
    return 0


def _plot_replay(path, played, targets) -> None:
    from hrijax import robot
    from hrijax.runner.store import pyplot

    plt = pyplot()
    if plt is None:
        raise ValueError("--plot needs matplotlib: pip install 'hrijax[plot]'")
    fig, axes = plt.subplots(1, len(robot.RIGHT_ARM), figsize=(15, 3), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(played.times, targets[:, j], "k--", label="learned")
        ax.plot(played.times, played.executed[:, j], label="executed")
        ax.set_title(robot.RIGHT_ARM[j])
        ax.set_xlabel("s")
    axes[0].set_ylabel("rad")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"   plot -> {path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="hrijax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the experiments")
    rep = sub.add_parser("reproduce", help="rerun thesis experiments (default: all)")
    rep.add_argument("names", nargs="*", help="experiments to run (see `hrijax list`)")
    rep.add_argument("--quick", action="store_true", help="small, fast settings")
    rep.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key")
    rep.add_argument("--out", default="results", help="output folder (default: results)")
    rep.add_argument("--force", action="store_true", help="recompute finished cells")
    rep.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR",
        help="keep compiled programs in DIR (JAX's persistent cache) for faster reruns "
        "(default: OUT/.jax_cache)",
    )
    rep.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="compile everything afresh and keep nothing (a cold-start timing)",
    )
    rep.add_argument(
        "--cpu-devices",
        type=int,
        default=None,
        metavar="N",
        help="CPU host devices that sweeps are split over (default: one per core; 1 per "
        "process with --num-processes)",
    )
    rep.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="J",
        help="experiments run at once, each in a process of its own (default: one per core; "
        "1: one after another in this process)",
    )
    rep.add_argument("--run-report", default=None, help=argparse.SUPPRESS)  # a child's record
    multi = rep.add_argument_group("several processes (jax.distributed; --out on a shared disk)")
    multi.add_argument("--num-processes", type=int, default=None, metavar="N")
    multi.add_argument("--process-id", type=int, default=None, metavar="I")
    multi.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's")
    multi.add_argument(
        "--cluster", action="store_true", help="take N, I and the coordinator from SLURM/MPI"
    )
    demo = sub.add_parser("demo", help="generalize synthetic demonstrations, with missing data")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--draws", type=int, default=10, help="random draws per missing-data cell")
    learn = sub.add_parser(
        "learn-gesture", help="learn a gesture from marker recordings (C3D, Vicon CSV, TRC)"
    )
    learn.add_argument("recordings", nargs="+", help="two or more recordings of the gesture")
    learn.add_argument(
        "--plates",
        action="append",
        required=True,
        metavar="PLATE=M1,M2,M3[,...]",
        help="markers of the torso, upper and lower plates, e.g. torso=T1,T2,T3,upper=...",
    )
    learn.add_argument("--out", required=True, help="the learned gesture (.npz)")
    learn.add_argument("--n-steps", type=int, default=100, help="samples of the learned gesture")
    learn.add_argument("--units", default=None, help="length unit, for files that do not say")
    reach = sub.add_parser(
        "learn-reach", help="learn a reaching task (GMM in the table's frame) from recordings"
    )
    reach.add_argument("recordings", nargs="+", help="two or more recorded reaches")
    reach.add_argument("--table", required=True, help="the table's markers, e.g. T1,T2,T3,T4")
    reach.add_argument("--hand", required=True, help="the hand's marker")
    reach.add_argument("--out", required=True, help="the fitted GMM (.npz)")
    reach.add_argument("--components", type=int, default=0, help="K (0: by BIC, default)")
    reach.add_argument("--n-steps", type=int, default=100, help="samples per reach")
    reach.add_argument("--seed", type=int, default=0, help="the EM initialization's seed")
    reach.add_argument("--units", default=None, help="length unit, for files that do not say")
    play = sub.add_parser("replay", help="play a learned gesture on the MJX Nao or a real one")
    play.add_argument("model", help="a file written by learn-gesture")
    play.add_argument("--robot", default="mjx", help="'mjx' or a NAOqi URL (tcp://nao.local:9559)")
    play.add_argument("--period", type=float, default=0.1, help="seconds per sample")
    play.add_argument("--speed", type=float, default=0.5, help="fraction of max speed, (0, 1]")
    play.add_argument("--plot", default=None, help="write executed vs learned angles (PNG)")
    args = parser.parse_args(argv)
    lab = {"learn-gesture": _learn_gesture, "learn-reach": _learn_reach, "replay": _replay}
    if args.command in lab:
        try:
            return lab[args.command](args)
        except (ValueError, ImportError, ConnectionError) as err:
            print(f"hrijax {args.command}: {err}", file=sys.stderr)
            return 2
    if args.command == "list":
        from hrijax.runner import EXPERIMENTS

        for name, text in EXPERIMENTS.items():
            print(f"{name:<14} {text}")
        return 0
    if args.command == "reproduce":
        from hrijax.runner.config import ConfigError
        from hrijax.runner.distributed import DistributedArgsError

        try:
            return _reproduce(args)
        except (ConfigError, DistributedArgsError) as err:  # a bad name, key or value
            print(f"hrijax reproduce: {err}", file=sys.stderr)
            return 2  # anything else raised inside a run is a bug: its traceback shows
        except KeyboardInterrupt:  # every file is written atomically: nothing half-done
            print(
                "\nhrijax reproduce: interrupted; finished cells are kept, rerun to resume",
                file=sys.stderr,
            )
            return 130
    if args.draws < 1:
        parser.error("--draws must be >= 1")
    from hrijax import demo as demo_module

    demo_module.run(seed=args.seed, draws=args.draws)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
