"""Sweeps over several processes: cells dealt out, merged results equal one process's."""

import json
import os
import socket
import subprocess
import sys
import threading

import pytest

from hrijax import cli
from hrijax.runner import ResultStore

ARGS = ["gestures", "--quick", "--set", "n_steps=40", "--set", 'gestures=["sweep", "knock"]']


def test_store_deals_cells_round_robin_and_waits_for_the_others(tmp_path):
    computed = []

    def run(index):
        store = ResultStore(tmp_path, "exp", {"a": 1}, process=(index, 2), wait_s=60)
        out = []
        for i in range(5):
            out.append(
                store.cell(f"c{i}", lambda i=i: computed.append((index, i)) or {"v": i * 1.5})
            )
        results[index] = out

    results = {}
    threads = [threading.Thread(target=run, args=(i,)) for i in (1, 0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert sorted(computed) == [(0, 0), (0, 2), (0, 4), (1, 1), (1, 3)]
    assert results[0] == results[1] == [{"v": i * 1.5} for i in range(5)]
    lonely = ResultStore(tmp_path, "other", {}, process=(1, 2), wait_s=0.3)
    with pytest.raises(TimeoutError, match="process 0's"):
        lonely.cell("x", lambda: 1)
    with pytest.raises(ValueError, match="process must be"):
        ResultStore(tmp_path, "exp", {}, process=(2, 2))


def test_bad_process_flags_exit_2(tmp_path, capsys):
    out = ["--out", str(tmp_path)]
    assert (
        cli.main(
            [
                "reproduce",
                *ARGS,
                *out,
                "--num-processes",
                "2",
                "--process-id",
                "2",
                "--coordinator",
                "localhost:1",
            ]
        )
        == 2
    )
    assert "--process-id must be in [0, 2)" in capsys.readouterr().err
    assert cli.main(["reproduce", *ARGS, *out, "--process-id", "1"]) == 2
    assert cli.main(["reproduce", *ARGS, *out, "--num-processes", "2", "--process-id", "0"]) == 2
    assert "--coordinator must be HOST:PORT" in capsys.readouterr().err


def _files(root):
    out = {}
    for dirpath, dirs, names in os.walk(root):
        dirs[:] = [d for d in dirs if d != ".jax_cache"]  # compiled programs, not results
        for name in names:
            path = os.path.join(dirpath, name)
            if name != ".hrijax.lock":
                out[os.path.relpath(path, root)] = open(path, "rb").read()
    return out


@pytest.mark.slow  # about 85 s: three runs of a quick experiment
def test_two_processes_and_two_devices_give_the_single_process_results(tmp_path):
    """Two ``jax.distributed`` CPU processes (gloo) on this machine share one store; one
    process with 2 host devices shards the robot rollouts: the same bytes as one."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    base = [sys.executable, "-m", "hrijax.cli", "reproduce", *ARGS]

    def single_process(out, env):
        run = subprocess.run(
            [*base, "--out", str(out)], env=env, capture_output=True, text=True, timeout=600
        )
        assert run.returncode == 0, run.stderr[-2000:]

    single_process(tmp_path / "one", env)
    multi = [
        [
            *base,
            "--out",
            str(tmp_path / "two"),
            "--num-processes",
            "2",
            "--process-id",
            str(i),
            "--coordinator",
            f"127.0.0.1:{port}",
        ]
        for i in (0, 1)
    ]
    procs = [
        subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for cmd in multi
    ]
    logs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(log[-2000:] for log in logs)
    assert "(process 1 of 2)" in logs[1]
    single, merged = _files(tmp_path / "one"), _files(tmp_path / "two")
    single.pop("index.md"), merged.pop("index.md")  # it names the process count
    assert sorted(single) == sorted(merged)
    assert len([f for f in single if "cells" in f]) == 3
    for name, data in single.items():  # cells, tables and figures: the same bytes
        assert merged[name] == data, name
    # and with the sweep sharded over 2 host devices in one process
    flags = {**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    single_process(tmp_path / "sharded", flags)
    assert "2 local device(s)" in (tmp_path / "sharded" / "index.md").read_text()
    on_two = _files(tmp_path / "sharded")
    on_two.pop("index.md")
    for name, data in single.items():
        assert on_two[name] == data, name
    assert json.loads(single["gestures/cells/robot_v5.json"])["result"]
