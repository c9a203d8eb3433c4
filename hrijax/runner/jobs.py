"""Experiments side by side: each in a process of its own, ``jobs`` at a time.

Most of a CPU run is single-threaded: tracing, XLA's compiles and the loops of small
ops that the DP and the simulations are made of. An experiment running beside another
uses the core the first leaves idle, so ``hrijax reproduce`` runs its experiments in
``--jobs`` child processes (default: one per core), longest first, each with the
same configs, seeds and devices as in one process: the same numbers (a test compares
the files). The parent holds the results folder's lock and writes the claims and the
index when all are done; each child reports what it wrote as a :class:`RunRecord`.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

__all__ = ["BOTH_CORES", "COST_HINT", "RunRecord", "child_python", "longest_first", "run_jobs"]

# seconds each default experiment took alone on the 2-core reference machine (README,
# Speed): the order the jobs start in, so the longest never starts last
COST_HINT = {
    "missing_data": 250.0,
    "task_gmr": 85.0,
    "table_lift": 84.0,
    "lasa": 70.0,
    "cooking": 35.0,
    "gestures": 27.0,
}


# experiments that use both cores of the reference machine most of their run
BOTH_CORES = frozenset({"missing_data", "lasa"})


class RunRecord(NamedTuple):
    """One experiment's run: its seed, wall and compile seconds and the files it wrote,
    ``[(kind, path, caption)]`` with kind ``"table"`` or ``"figure"``."""

    name: str
    seed: object
    seconds: float
    compile_seconds: float
    outputs: list

    def dump(self, path: Path) -> None:
        data = self._asdict()
        data["outputs"] = [[k, str(p), c] for k, p, c in self.outputs]
        Path(path).write_text(json.dumps(data))

    @classmethod
    def load(cls, path: Path) -> RunRecord:
        data = json.loads(Path(path).read_text())
        data["outputs"] = [(k, Path(p), c) for k, p, c in data["outputs"]]
        return cls(**data)


def longest_first(names) -> list[str]:
    """``names`` by :data:`COST_HINT`, longest first (unknown ones last, in order)."""
    return sorted(names, key=lambda n: -COST_HINT.get(n, 0.0))


class _Job(NamedTuple):
    name: str
    proc: subprocess.Popen
    log: Path
    err: Path
    report: Path


def run_jobs(names, command, jobs: int, *, on_done=print) -> tuple[list[RunRecord], list[str]]:
    """Run ``command(name, report_path) -> argv`` for every name, ``jobs`` at a time,
    longest first, at most one of :data:`BOTH_CORES` at a time. As each ends,
    ``on_done`` gets its printed output (stdout; with the tail of stderr where it
    failed). Returns the records of those that succeeded (in ``names``' order) and the
    names that failed. Ctrl-C stops every child (their finished cells are kept) and
    raises ``KeyboardInterrupt``."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    queue = longest_first(names)
    running: list[_Job] = []
    records: dict[str, RunRecord] = {}
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="hrijax-jobs-") as tmp:
        tmp = Path(tmp)

        def start(name):
            log, err, report = (tmp / f"{name}.{ext}" for ext in ("out", "err", "json"))
            with open(log, "w") as out, open(err, "w") as errors:
                proc = subprocess.Popen(command(name, report), stdout=out, stderr=errors)
            running.append(_Job(name, proc, log, err, report))

        try:
            while queue or running:
                while len(running) < jobs and (nxt := _startable(queue, running)) is not None:
                    queue.remove(nxt)
                    start(nxt)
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


def _startable(queue, running) -> str | None:
    """The first of ``queue`` that may start beside ``running`` (None: none may)."""
    busy = any(j.name in BOTH_CORES for j in running)
    return next((n for n in queue if not (busy and n in BOTH_CORES)), None)


def child_python() -> list[str]:
    """The command that starts ``hrijax.cli`` in this interpreter."""
    return [sys.executable, "-m", "hrijax.cli"]
