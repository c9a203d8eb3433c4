"""Crash-safe sweeps: SIGKILL at any moment, rerun, the same results; one run per folder."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from hrijax.runner import ResultStore
from hrijax.runner.store import StoreBusy, lock_store, remove_stale_temporaries

from ._results import result_files

QUICK = ["--quick", "--set", "n_steps=40", "--set", 'gestures=["sweep", "knock"]']


@pytest.mark.parametrize("moment", ["writing", "renaming"])
def test_a_write_killed_midway_leaves_the_old_file_and_a_stale_temporary(tmp_path, moment):
    target = tmp_path / "exp" / "cells" / "c.json"
    target.parent.mkdir(parents=True)
    target.write_text('{"old": true}')
    stall = {  # where the child is when it is killed
        "writing": "os.fdopen = lambda fd, mode: Slow(fd)",
        "renaming": "os.replace = lambda a, b: time.sleep(60)",
    }[moment]
    child = textwrap.dedent(
        f"""
        import os, time
        from hrijax.runner import store

        class Slow:
            def __init__(self, fd): self.fd = fd
            def __enter__(self): return self
            def __exit__(self, *a): os.close(self.fd)
            def write(self, data):
                os.write(self.fd, data[: len(data) // 2].encode())
                time.sleep(60)

        {stall}
        store.write_atomic({str(target)!r}, '{{"new": true, "pad": "' + 'x' * 10000 + '"}}')
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", child])
    try:
        deadline = time.monotonic() + 60
        while not any(p.stat().st_size > 0 for p in target.parent.glob(".*.tmp")):
            assert time.monotonic() < deadline and proc.poll() is None, "child never wrote"
            time.sleep(0.05)
        time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert target.read_text() == '{"old": true}'  # never half of the new file
    stale = list(target.parent.glob(".*.tmp"))
    assert len(stale) == 1 and str(proc.pid) in stale[0].name
    ResultStore(tmp_path, "exp", {})  # opening the store sweeps up after the dead writer
    assert not list(target.parent.glob(".*.tmp"))
    live = target.parent / f".c.json.{os.getpid()}.abc.tmp"  # a live writer's: kept
    live.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [] and live.exists()


def _reproduce(out, names=("gestures",), extra=QUICK):
    cmd = [sys.executable, "-m", "hrijax.cli", "reproduce", *names, "--out", str(out), *extra]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _cells(out):
    return {p: p.stat().st_mtime_ns for p in out.glob("*/cells/*.json")}


def _kill_and_rerun(tmp_path, names, extra, kill_after_cells, kill_after_s):
    reference = _reproduce(tmp_path / "ref", names, extra)
    assert reference.wait(900) == 0, reference.stderr.read()[-3000:]
    out = tmp_path / "killed"
    kills = [("cells", n) for n in kill_after_cells] + [("seconds", s) for s in kill_after_s]
    for kind, when in kills:
        before = _cells(out)
        proc = _reproduce(out, names, extra)
        t0 = time.monotonic()
        while proc.poll() is None:
            if kind == "cells" and len(_cells(out)) >= len(before) + when:
                break
            if kind == "seconds" and time.monotonic() - t0 >= when:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        after = _cells(out)
        assert all(after[p] == t for p, t in before.items()), "a finished cell was recomputed"
    final = _reproduce(out, names, extra)
    assert final.wait(900) == 0, final.stderr.read()[-3000:]
    assert not list(out.rglob("*.tmp"))
    ref, got = result_files(tmp_path / "ref"), result_files(out)
    assert sorted(got) == sorted(ref)
    for name, data in ref.items():
        assert got[name] == data, name  # byte for byte, cells, tables and figures


@pytest.mark.slow  # about 70 s: CI keeps the kill-mid-write tests
def test_sigkill_then_rerun_equals_an_uninterrupted_run(tmp_path):
    """Killed during start-up, then right after its first and second cells."""
    _kill_and_rerun(tmp_path, ["gestures"], QUICK, [1, 1], [3.0])


@pytest.mark.slow
def test_sigkill_at_many_moments_of_two_experiments(tmp_path):
    _kill_and_rerun(tmp_path, ["gestures", "cooking"], ["--quick"], [1, 1, 1, 1], [2.0, 9.0, 20.0])


def test_two_runs_on_one_folder_take_turns(tmp_path):
    held = threading.Event()
    release = threading.Event()

    def holder():
        with lock_store(tmp_path):
            held.set()
            release.wait(10)

    t = threading.Thread(target=holder)
    t.start()
    held.wait(10)
    waited = []
    with pytest.raises(StoreBusy, match=f"pid {os.getpid()}"):
        with lock_store(tmp_path, timeout=0.3, on_wait=waited.append):
            pass
    assert waited == [str(os.getpid())]
    release.set()
    t.join()
    with lock_store(tmp_path, timeout=1):
        pass


def test_ctrl_c_exits_130_and_the_rerun_resumes(tmp_path):
    proc = _reproduce(tmp_path, ["gestures"], QUICK)
    deadline = time.monotonic() + 300
    while not _cells(tmp_path) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 130
    assert "finished cells are kept" in proc.stderr.read()
    kept = _cells(tmp_path)
    assert kept and not list(tmp_path.rglob("*.tmp"))
    rerun = _reproduce(tmp_path, ["gestures"], QUICK)
    assert rerun.wait(300) == 0
    assert all(_cells(tmp_path)[p] == t for p, t in kept.items())


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_that_python_drops_still_stops_the_run(tmp_path):
    """An interrupt raised inside a gc callback is only printed by Python; the run's
    handler remembers it and the next cell raises it."""
    import gc

    from hrijax.runner.store import ResultStore, interrupts_remembered

    store = ResultStore(tmp_path, "exp", {"seed": 0})

    def callback(phase, info):
        if phase == "start":
            signal.raise_signal(signal.SIGINT)

    with interrupts_remembered():
        gc.callbacks.append(callback)
        try:
            gc.collect()  # the KeyboardInterrupt is raised inside the callback and dropped
        finally:
            gc.callbacks.remove(callback)
        with pytest.raises(KeyboardInterrupt):
            store.cell("a", lambda: 1)
    assert store.cell("a", lambda: 2) == 2  # outside the run: nothing remembered
