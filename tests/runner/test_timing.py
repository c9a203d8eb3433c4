"""CPU seconds beside wall seconds (hrijax.runner.timing)."""

import subprocess
import sys
import time

from hrijax.runner.timing import cpu_seconds


def _spin(seconds):
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_cpu_seconds_count_work_not_waiting_and_finished_children():
    before = cpu_seconds()
    time.sleep(0.3)  # waiting is no work
    slept = cpu_seconds() - before
    _spin(0.3)
    worked = cpu_seconds() - before - slept
    assert slept < 0.1 and worked >= 0.29
    # a child process's CPU counts once it has finished (e.g. lasa's peer pool)
    before = cpu_seconds()
    code = "import time\nend = time.process_time() + 0.3\nwhile time.process_time() < end: pass"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert cpu_seconds() - before >= 0.29


def test_cpu_seconds_without_the_resource_module(monkeypatch):
    """Where ``resource`` is missing (Windows): this process's CPU time."""
    monkeypatch.setitem(sys.modules, "resource", None)  # import resource -> ImportError
    before = cpu_seconds()
    _spin(0.2)
    assert 0.19 <= cpu_seconds() - before < 1.0
