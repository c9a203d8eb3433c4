"""Experiments side by side: each in a process of its own, ``jobs`` at a time.

Most of a CPU run is single-threaded: tracing, XLA's compiles and the loops of small
ops that the DP and the simulations are made of. An experiment running beside another
uses the core the first leaves idle, so ``hrijax reproduce`` runs its experiments in
``--jobs`` child processes (default: one per core), longest first, each with the
same configs, seeds and devices as in one process: the same numbers (a test compares
the files). An experiment that keeps both cores busy (:class:`Hint`) runs with no
other at normal priority beside it, but with one *in the background*: a child at the
lowest CPU priority (nice 19), which the OS runs only on the cycles the first leaves
idle (alone, ``missing_data`` keeps 1.66 of 2 cores busy on average). The parent holds
the results folder's lock and writes the claims and the index when all are done;
each child reports what it wrote as a :class:`RunRecord`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

__all__ = ["Hint", "RunRecord", "child_python", "hint_of", "longest_first", "run_jobs"]


class Hint(NamedTuple):
    """How an experiment is scheduled: ``seconds`` it takes alone (the order the jobs
    start in, longest first, so the longest never starts last) and ``both_cores``,
    whether it keeps both cores of a 2-core machine busy most of its run: such an
    experiment runs with no other at normal priority beside it (two such side by side
    each took 1.7-2.8x their time alone; ``missing_data`` beside the one-core
    experiments took 1.6-2.4x its time alone, and the whole run took 39-103 s more
    CPU, on the 2-core Zen 4 machine of README's Speed section), only one in the
    background at nice 19 (``missing_data`` 183.7 s with the table lift so beside it,
    183.3 s alone; the table lift got about 60 % of its work done meanwhile), and it
    starts before any one-core experiment whenever it may. An experiment module
    declares its own as ``SCHEDULE``; without one it starts last and may run beside
    any other that does not use both cores."""

    seconds: float = 0.0
    both_cores: bool = False


def hint_of(module) -> Hint:
    """The experiment ``module``'s ``SCHEDULE`` (a :class:`Hint`), or ``Hint()``."""
    hint = getattr(module, "SCHEDULE", Hint())
    if not isinstance(hint, Hint) or hint.seconds < 0:
        raise TypeError(
            f"{module.__name__}.SCHEDULE must be a hrijax.runner.jobs.Hint with seconds >= 0, "
            f"got {hint!r}"
        )
    return hint


class RunRecord(NamedTuple):
    """One experiment's run: its seed, wall and compile seconds, the files it wrote,
    ``[(kind, path, caption)]`` with kind ``"table"`` or ``"figure"``, and its CPU
    seconds (:func:`~hrijax.runner.timing.cpu_seconds`; NaN where not measured)."""

    name: str
    seed: object
    seconds: float
    compile_seconds: float
    outputs: list
    cpu_seconds: float = float("nan")

    def dump(self, path: Path) -> None:
        data = self._asdict()
        data["outputs"] = [[k, str(p), c] for k, p, c in self.outputs]
        Path(path).write_text(json.dumps(data))

    @classmethod
    def load(cls, path: Path) -> RunRecord:
        data = json.loads(Path(path).read_text())
        data["outputs"] = [(k, Path(p), c) for k, p, c in data["outputs"]]
        return cls(**data)


def longest_first(names, hints) -> list[str]:
    """``names`` by their :class:`Hint` in ``hints`` (``{name: Hint}``), longest first
    (those without one last, in order)."""
    return sorted(names, key=lambda n: -hints.get(n, Hint()).seconds)


class _Job(NamedTuple):
    name: str
    proc: subprocess.Popen
    log: Path
    err: Path
    report: Path
    background: bool


BACKGROUND_NICE = 19  # the lowest CPU priority: only the cycles others leave idle


def _lower_priority(pid: int) -> None:
    """Nice 19 for the child ``pid`` (where the OS has it; raising a child's nice value
    needs no privilege)."""
    if hasattr(os, "setpriority"):
        os.setpriority(os.PRIO_PROCESS, pid, BACKGROUND_NICE)


def run_jobs(
    names, command, jobs: int, *, hints=None, on_done=print, background: bool = True
) -> tuple[list[RunRecord], list[str]]:
    """Run ``command(name, report_path) -> argv`` for every name, ``jobs`` at a time,
    longest first by ``hints`` (``{name: Hint}``; default none: in order, any two
    together). One that uses both cores starts as soon as no other runs at normal
    priority, and none starts beside it but, with ``background`` (and ``jobs >= 2``),
    one at nice 19; a child started so keeps that priority to its end and counts as
    one of the ``jobs`` once no both-core one runs. As each ends,
    ``on_done`` gets its printed output (stdout; with the tail of stderr where it
    failed). Returns the records of those that succeeded (in ``names``' order) and the
    names that failed. Ctrl-C stops every child (their finished cells are kept) and
    raises ``KeyboardInterrupt``."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    hints = dict(hints or {})
    queue = longest_first(names, hints)
    running: list[_Job] = []
    records: dict[str, RunRecord] = {}
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="hrijax-jobs-") as tmp:
        tmp = Path(tmp)

        def start(name, in_background):
            log, err, report = (tmp / f"{name}.{ext}" for ext in ("out", "err", "json"))
            with open(log, "w") as out, open(err, "w") as errors:
                proc = subprocess.Popen(command(name, report), stdout=out, stderr=errors)
            if in_background:
                _lower_priority(proc.pid)
            running.append(_Job(name, proc, log, err, report, in_background))

        try:
            while queue or running:
                while nxt := _startable(queue, running, hints, jobs, background):
                    queue.remove(nxt[0])
                    start(*nxt)
                time.sleep(0.1)
                for job in [j for j in running if j.proc.poll() is not None]:
                    running.remove(job)
                    text = job.log.read_text()
                    if job.proc.returncode == 0 and job.report.exists():
                        records[job.name] = RunRecord.load(job.report)
                    else:
                        failed.append(job.name)
                        tail = job.err.read_text()[-4000:]
                        text += (
                            f"\n{job.name} failed (exit {job.proc.returncode}); its stderr "
                            f"ends:\n{tail}"
                        )
                    on_done(text.rstrip("\n"))
        except KeyboardInterrupt:
            for job in running:
                job.proc.send_signal(signal.SIGINT)  # the child keeps its finished cells
            for job in running:
                try:
                    job.proc.wait(30)
                except subprocess.TimeoutExpired:
                    job.proc.kill()
            raise
    return [records[n] for n in names if n in records], failed


def _startable(queue, running, hints, jobs, background) -> tuple[str, bool] | None:
    """``(name, in_background)``: the first of ``queue`` that may start beside
    ``running`` (None: none may). A both-core experiment starts first whenever no other
    runs at normal priority; beside it only one other, in the background (when
    ``background`` and ``jobs > 1``); otherwise one-core ones start while fewer than
    ``jobs`` run."""

    def both(name):
        return hints.get(name, Hint()).both_cores

    one_core = next((n for n in queue if not both(n)), None)
    front = [j for j in running if not j.background]
    if any(both(j.name) for j in front):
        free = background and jobs > 1 and not any(j.background for j in running)
        return (one_core, True) if free and one_core else None
    if not front and (pick := next((n for n in queue if both(n)), None)):
        return pick, False
    return (one_core, False) if one_core and len(running) < jobs else None


def child_python() -> list[str]:
    """The command that starts ``hrijax.cli`` in this interpreter."""
    return [sys.executable, "-m", "hrijax.cli"]
