"""Experiments in child processes (``hrijax reproduce --jobs``): order, exclusivity,
failures, records, and the same files as one process."""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hrijax import cli
from hrijax.runner import jobs

from ._results import result_files


def _fake(tmp_path, fail=()):
    """A command that logs its start and end times and its nice value to
    ``tmp_path/<name>.times`` and writes a RunRecord (or exits 3 for the names in
    ``fail``)."""

    def command(name, report):
        code = (
            "import os, sys, time; from pathlib import Path\n"
            "from hrijax.runner.jobs import RunRecord\n"
            f"name, report = {name!r}, {str(report)!r}\n"
            "t0 = time.time(); time.sleep(0.4)\n"
            f"Path({str(tmp_path)!r}, name + '.times')"
            ".write_text(f'{t0} {time.time()} {os.nice(0)}')\n"
            "print('== ' + name + ' ran')\n"
            f"if name in {list(fail)!r}:\n"
            "    print('broken', file=sys.stderr); sys.exit(3)\n"
            "RunRecord(name, 7, 1.5, 0.5, [('table', Path('/x/t.md'), 'a table')], 0.4)"
            ".dump(report)\n"
        )
        return [sys.executable, "-c", code]

    return command


def _times(tmp_path, name):
    return [float(t) for t in (tmp_path / f"{name}.times").read_text().split()]


HINTS = {
    "missing_data": jobs.Hint(250.0, both_cores=True),
    "lasa": jobs.Hint(70.0, both_cores=True),
    "cooking": jobs.Hint(35.0),
}


def _overlap(times, a, b):
    return not (times[a][0] >= times[b][1] or times[b][0] >= times[a][1])


def _schedule(names, hints, jobs_, background=True):
    """The order :func:`jobs.run_jobs` starts ``names`` in when every job runs until the
    next can start no more (then the oldest ends): ``[(name, in_background)]``, and the
    largest set of jobs that ran at once."""
    queue, running, started, widest = jobs.longest_first(names, hints), [], [], []
    while queue or running:
        while nxt := jobs._startable(queue, running, hints, jobs_, background):
            queue.remove(nxt[0])
            running.append(argparse.Namespace(name=nxt[0], background=nxt[1]))
            started.append(nxt)
        widest = max(widest, [(j.name, j.background) for j in running], key=len)
        running.pop(0)
    return started, widest


def test_beside_one_that_uses_both_cores_only_one_in_the_background():
    names = ["gestures", "missing_data", "cooking", "lasa", "task_gmr"]
    hints = HINTS | {"task_gmr": jobs.Hint(55.0)}
    # gestures has no hint: it starts last
    assert jobs.longest_first(names, hints) == [
        "missing_data", "lasa", "task_gmr", "cooking", "gestures"
    ]  # fmt: skip
    started, _ = _schedule(names, hints, 2)
    assert started == [
        ("missing_data", False),
        ("task_gmr", True),  # in missing_data's background
        ("lasa", False),  # first once only the background one runs
        ("cooking", True),  # in lasa's background
        ("gestures", False),
    ]
    # without background jobs (or one job at a time) a both-core one runs alone
    for kwargs in ({"jobs_": 2, "background": False}, {"jobs_": 1}):
        started, widest = _schedule(names, hints, **kwargs)
        assert not any(bg for _, bg in started)
        assert [n for n, _ in started][:2] == ["missing_data", "lasa"]
    assert len(_schedule(names, hints, 2, background=False)[1]) == 2  # one-core: two at once
    assert len(_schedule(names, hints, 1)[1]) == 1


def test_run_jobs_starts_the_background_one_at_the_lowest_priority(tmp_path):
    names = ["gestures", "missing_data", "cooking"]
    printed = []
    records, failed = jobs.run_jobs(names, _fake(tmp_path), 2, hints=HINTS, on_done=printed.append)
    assert failed == [] and [r.name for r in records] == names  # in the order asked
    assert records[0] == jobs.RunRecord(
        "gestures", 7, 1.5, 0.5, [("table", Path("/x/t.md"), "a table")], 0.4
    )
    assert sorted(printed) == sorted(f"== {n} ran" for n in names)
    nice = {n: _times(tmp_path, n)[2] for n in names}
    base = os.nice(0)  # the children inherit this process's nice value
    # cooking starts beside missing_data, in the same pass: in the background
    assert nice == {"missing_data": base, "cooking": jobs.BACKGROUND_NICE, "gestures": base}
    jobs.run_jobs(names, _fake(tmp_path), 2, hints=HINTS, on_done=printed.append, background=False)
    times = {n: _times(tmp_path, n) for n in names}
    assert all(not _overlap(times, "missing_data", n) for n in ("cooking", "gestures"))
    assert all(t[2] == base for t in times.values())
    assert _overlap(times, "cooking", "gestures")  # two at a time otherwise


def test_every_experiment_declares_its_schedule():
    from hrijax.runner import EXPERIMENTS, load_experiment

    hints = {name: jobs.hint_of(load_experiment(name)[0]) for name in EXPERIMENTS}
    assert all(h.seconds > 0 for h in hints.values())
    assert {n for n, h in hints.items() if h.both_cores} == {"missing_data", "lasa"}
    bad = argparse.Namespace(__name__="mine", SCHEDULE=(250.0, True))
    with pytest.raises(TypeError, match=r"mine.SCHEDULE must be a hrijax.runner.jobs.Hint"):
        jobs.hint_of(bad)
    assert jobs.hint_of(argparse.Namespace(__name__="plain")) == jobs.Hint()


def test_a_failed_child_is_reported_and_the_others_still_run(tmp_path):
    printed = []
    records, failed = jobs.run_jobs(
        ["gestures", "cooking"], _fake(tmp_path, fail=("cooking",)), 2, on_done=printed.append
    )
    assert failed == ["cooking"] and [r.name for r in records] == ["gestures"]
    (cooking,) = [p for p in printed if "cooking" in p]
    assert "cooking failed (exit 3)" in cooking and "broken" in cooking
    with pytest.raises(ValueError, match="jobs must be >= 1"):
        jobs.run_jobs(["gestures"], _fake(tmp_path), 0)


def test_child_command_carries_the_settings(tmp_path, capsys):
    ns = argparse.Namespace(
        out="res", quick=True, force=True, set=["draws=2", 'gestures=["sweep"]'],
        no_compile_cache=False, compile_cache="cc", cpu_devices=1,
    )  # fmt: skip
    cmd = cli._child_command(ns, "missing_data", tmp_path / "r.json")
    assert cmd[:3] == jobs.child_python()
    assert cmd[3:7] == ["reproduce", "missing_data", "--out", "res"]
    assert cmd[cmd.index("--run-report") + 1] == str(tmp_path / "r.json")
    for flag in ("--quick", "--force"):
        assert flag in cmd
    assert cmd[cmd.index("--compile-cache") + 1] == "cc"
    assert cmd[cmd.index("--cpu-devices") + 1] == "1"
    assert [cmd[i + 1] for i, x in enumerate(cmd) if x == "--set"] == ns.set
    assert (
        cli.main(["reproduce", "gestures", "cooking", "--jobs", "0", "--out", str(tmp_path)]) == 2
    )
    assert "--jobs must be >= 1" in capsys.readouterr().err
    # a bad key fails once, in the parent, before any child starts
    bad = ["reproduce", "gestures", "cooking", "--jobs", "2", "--set", "sede=1"]
    assert cli.main([*bad, "--out", str(tmp_path / "bad")]) == 2
    assert "unknown config key 'sede'" in capsys.readouterr().err
    assert not (tmp_path / "bad" / "gestures").exists()


@pytest.mark.slow  # about 75 s: two quick experiments, twice
def test_two_jobs_write_the_files_of_one_process(tmp_path):
    base = [sys.executable, "-m", "hrijax.cli", "reproduce", "gestures", "cooking", "--quick"]
    for jobs_, out in (("1", "one"), ("2", "two")):
        run = subprocess.run(
            [*base, "--jobs", jobs_, "--out", str(tmp_path / out)],
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr[-3000:]
    assert "2 experiments at a time" in run.stdout
    one, two = result_files(tmp_path / "one"), result_files(tmp_path / "two")
    assert sorted(one) == sorted(two) and "claims.md" in one
    for name, data in one.items():
        assert two[name] == data, name
    index = (tmp_path / "two" / "index.md").read_text()
    assert "2 experiments at a time" in index and "(gestures/table_2_1_v5.md)" in index
