"""Results on disk: atomic files, resumable cells, CSV and Markdown tables."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = [
    "ResultStore",
    "StoreBusy",
    "VERDICTS",
    "indented",
    "lock_store",
    "markdown_table",
    "progress",
    "pyplot",
    "remove_stale_temporaries",
    "write_atomic",
]


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``: a reader (or
    a rerun after a crash) sees the old file or the new one, never half of one. The
    temporary's name carries the writer's pid (``.<name>.<pid>.<random>.tmp``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    prefix = f".{path.name}.{os.getpid()}."
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the temporaries :func:`write_atomic` left behind when its process was
    killed mid-write (their pid no longer runs on this host); returns them."""
    removed = []
    for tmp in Path(folder).rglob(".*.tmp"):
        parts = tmp.name.rsplit(".", 3)  # [".name", pid, random, "tmp"]
        if len(parts) == 4 and parts[1].isdigit() and not _alive(int(parts[1])):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


class StoreBusy(RuntimeError):
    """Another ``hrijax reproduce`` holds the results folder."""


@contextlib.contextmanager
def lock_store(root: Path, *, timeout: float | None = None, on_wait=None):
    """Hold ``<root>/.hrijax.lock`` (an exclusive ``flock``) for a run, so two runs on one
    results folder take turns instead of interleaving (the second resumes the first's
    cells). ``timeout`` None waits as long as it takes; ``on_wait(pid)`` is called once
    when another process holds it. Raises :class:`StoreBusy` after ``timeout`` s."""
    import fcntl

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / ".hrijax.lock"
    with open(path, "a+") as f:
        deadline = None if timeout is None else time.monotonic() + timeout
        told = False
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                f.seek(0)
                holder = f.read().strip() or "?"
                if not told and on_wait is not None:
                    on_wait(holder)
                    told = True
                if deadline is not None and time.monotonic() > deadline:
                    raise StoreBusy(
                        f"{root} is in use by another hrijax run (pid {holder})"
                    ) from None
                time.sleep(0.2)
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        try:
            yield path
        finally:
            f.seek(0)
            f.truncate()
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)


#: a claim's verdict in the claims table
VERDICTS = ("holds", "fails", "mixed", "not testable in simulation")


def markdown_table(header, rows, floatfmt: str = ".4f") -> str:
    def fmt(v):
        return format(v, floatfmt) if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


class ResultStore:
    """``<out>/<experiment>/``: cells (JSON, keyed by name and config), tables, figures.

    A cell counts as finished only if it was written with the same config, so a rerun
    with the same config skips it and a changed config recomputes it; ``force``
    recomputes everything. A cell that does not depend on some keys says so
    (``cell(name, compute, ignore=("versions",))``): changing those keeps it.

    Several processes (``process=(index, count)``, e.g. from ``jax.distributed``) share
    one store on a shared file system: the cells are dealt out round-robin in the order
    the experiment asks for them, each process computes its own and waits for the
    others' files (``wait_s`` at most). Every process writes the tables and figures
    (atomically, from the same cells, so the same bytes).
    ``outputs`` lists what was written, ``(kind, path, caption)``.
    """

    def __init__(
        self,
        root: Path,
        experiment: str,
        config: dict,
        *,
        force: bool = False,
        process: tuple[int, int] = (0, 1),
        wait_s: float = 6 * 3600.0,
    ):
        self.dir = Path(root) / experiment
        self.config = config
        self.force = force
        index, count = (int(v) for v in process)
        if not (count >= 1 and 0 <= index < count):
            raise ValueError(
                f"process must be (index, count) with 0 <= index < count, got {process}"
            )
        self.process = (index, count)
        self.wait_s = float(wait_s)
        self.outputs: list[tuple[str, Path, str]] = []
        self.claims: list[dict] = []
        self._visits = 0
        self._started = time.time()
        (self.dir / "cells").mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.dir)

    def _cell_path(self, name: str) -> Path:
        return self.dir / "cells" / f"{name}.json"

    def cell_key(self, ignore=()) -> dict:
        """The config a cell is keyed by: the experiment's, less the keys in ``ignore``."""
        unknown = set(ignore) - set(self.config)
        if unknown:
            raise ValueError(f"ignore names keys the config lacks: {sorted(unknown)}")
        return {k: v for k, v in self.config.items() if k not in ignore}

    def _read_cell(self, path: Path, key: dict):
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError):  # unreadable: recompute it (writes are atomic)
            return None
        if not isinstance(stored, dict) or stored.get("config") != key or "result" not in stored:
            return None
        return stored["result"]

    def load_cell(self, name: str, ignore=()):
        """The stored result of a finished cell, or None (missing, stale or forced)."""
        path = self._cell_path(name)
        if self.force or not path.exists():
            return None
        return self._read_cell(path, self.cell_key(ignore))

    def save_cell(self, name: str, result, ignore=()) -> None:
        data = json.dumps({"config": self.cell_key(ignore), "result": result})
        write_atomic(self._cell_path(name), data)

    def cell(self, name: str, compute, *, ignore=()):
        """``load_cell(name)`` if finished, else ``compute()`` saved and returned (or,
        when another process owns the cell, its result once written). ``ignore``: the
        config keys the cell does not depend on."""
        index, count = self.process
        owner = self._visits % count
        self._visits += 1
        if count > 1 and owner != index:
            return self._wait_for(name, owner, ignore)
        raise_if_interrupted()
        done = self.load_cell(name, ignore)
        if done is not None:
            return done
        result = compute()
        self.save_cell(name, result, ignore)
        raise_if_interrupted()
        return json.loads(json.dumps(result))  # as a rerun or another process sees it

    def _wait_for(self, name: str, owner: int, ignore=()):
        path = self._cell_path(name)
        deadline = time.monotonic() + self.wait_s
        while True:
            fresh = path.exists() and (not self.force or path.stat().st_mtime >= self._started - 1)
            if fresh:
                done = self._read_cell(path, self.cell_key(ignore))
                if done is not None:
                    return done
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"cell {name!r} of {self.dir} (process {owner}'s) not written in "
                    f"{self.wait_s:g} s"
                )
            time.sleep(0.2)

    def claim(
        self, claim: str, thesis: str, ours: str, verdict: str, depends: str = "", *, where=""
    ) -> None:
        """Record one thesis claim for the claims table (``<experiment>/claims.json``,
        rewritten with this run's claims so far; ``report.write_claims`` gathers them).

        Args:
          claim: the claim in a few words. thesis: the thesis' figure. ours: our
            figure, with its 95 % CI where there is one. verdict: one of ``VERDICTS``.
          depends: the protocol choices the verdict depends on. where: thesis section.
        """
        if verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {verdict!r}")
        self.claims.append(
            {
                "experiment": self.dir.name,
                "where": where,
                "claim": claim,
                "thesis": thesis,
                "ours": ours,
                "verdict": verdict,
                "depends": depends,
            }  # fmt: skip
        )
        write_atomic(self.dir / "claims.json", json.dumps(self.claims, indent=1))

    def claims_line(self) -> str:
        """This run's claims and verdicts as one summary line for the console."""
        return "   claims: " + "; ".join(f"{c['claim']}: {c['verdict']}" for c in self.claims)

    def write_table(self, stem: str, header, rows, *, title: str = "", note: str = "") -> Path:
        """``<stem>.csv`` and ``<stem>.md`` (with ``title`` and ``note``); returns the .md."""
        path = self.dir / f"{stem}.md"
        self.outputs.append(("table", path, title or stem.replace("_", " ")))
        buf = io.StringIO()
        csv.writer(buf).writerows([header, *rows])
        write_atomic(self.dir / f"{stem}.csv", buf.getvalue())
        md = (f"## {title}\n\n" if title else "") + markdown_table(header, rows)
        if note:
            md += "\n" + note.strip() + "\n"
        write_atomic(path, md)
        return path

    def figure_path(self, stem: str) -> Path:
        return self.dir / f"{stem}.png"

    def save_figure(self, fig, stem: str, *, caption: str = "") -> Path:
        """Write a matplotlib figure as ``<stem>.png`` (atomically) and close it;
        ``caption`` (default: the figure's first axes title) goes to the run's index."""
        path = self.figure_path(stem)
        if not caption and fig.axes and fig.axes[0].get_title():
            caption = fig.axes[0].get_title()
        self.outputs.append(("figure", path, caption or stem.replace("_", " ")))
        buf = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buf, format="png", dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        write_atomic(path, buf.getvalue())
        return path


def indented(path: Path, prefix: str = "   ") -> str:
    """A written table's text, each line indented (for the run summaries)."""
    return prefix + Path(path).read_text().replace("\n", "\n" + prefix)


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend, or None without the plot extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


_PROGRESS_START: dict[int, tuple[float, int]] = {}  # n -> (time, i) of the first call


_interrupted = threading.Event()


@contextlib.contextmanager
def interrupts_remembered():
    """Within, Ctrl-C raises ``KeyboardInterrupt`` as usual and is also remembered:
    Python drops an interrupt raised inside a garbage-collector callback (it only
    prints it), so :meth:`ResultStore.cell` checks the flag and stops the run at the
    next cell. A no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _interrupted.set()
        raise KeyboardInterrupt

    _interrupted.clear()
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _interrupted.clear()


def raise_if_interrupted() -> None:
    """``KeyboardInterrupt`` if Ctrl-C came inside :func:`interrupts_remembered`."""
    if _interrupted.is_set():
        raise KeyboardInterrupt


def progress(i: int, n: int, label: str = "") -> None:
    """A one-line progress bar on stderr with the time left (ETA) at the rate so far."""
    width = 30
    now = time.monotonic()
    t0, i0 = _PROGRESS_START.setdefault(n, (now, i))
    eta = ""
    if i0 < i < n:
        eta = f" ETA {(now - t0) / (i - i0) * (n - i):.0f} s"
    done = int(width * i / max(n, 1))
    end = "\n" if i >= n else ""
    if i >= n:
        _PROGRESS_START.pop(n, None)
    sys.stderr.write(f"\r  [{'#' * done}{'.' * (width - done)}] {i}/{n}{eta} {label}{end}")
    sys.stderr.flush()
