"""Results on disk: atomic files, resumable cells, CSV and Markdown tables."""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["ResultStore", "indented", "markdown_table", "progress", "pyplot", "write_atomic"]


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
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
    recomputes everything.
    """

    def __init__(self, root: Path, experiment: str, config: dict, *, force: bool = False):
        self.dir = Path(root) / experiment
        self.config = config
        self.force = force
        (self.dir / "cells").mkdir(parents=True, exist_ok=True)

    def _cell_path(self, name: str) -> Path:
        return self.dir / "cells" / f"{name}.json"

    def load_cell(self, name: str):
        """The stored result of a finished cell, or None (missing, stale or forced)."""
        path = self._cell_path(name)
        if self.force or not path.exists():
            return None
        stored = json.loads(path.read_text())
        return stored["result"] if stored.get("config") == self.config else None

    def save_cell(self, name: str, result) -> None:
        write_atomic(self._cell_path(name), json.dumps({"config": self.config, "result": result}))

    def cell(self, name: str, compute):
        """``load_cell(name)`` if finished, else ``compute()`` saved and returned."""
        done = self.load_cell(name)
        if done is not None:
            return done
        result = compute()
        self.save_cell(name, result)
        return result

    def write_table(self, stem: str, header, rows, *, title: str = "", note: str = "") -> Path:
        buf = io.StringIO()
        csv.writer(buf).writerows([header, *rows])
        write_atomic(self.dir / f"{stem}.csv", buf.getvalue())
        md = (f"## {title}\n\n" if title else "") + markdown_table(header, rows)
        if note:
            md += "\n" + note.strip() + "\n"
        path = self.dir / f"{stem}.md"
        write_atomic(path, md)
        return path

    def figure_path(self, stem: str) -> Path:
        return self.dir / f"{stem}.png"

    def save_figure(self, fig, stem: str) -> Path:
        """Write a matplotlib figure as ``<stem>.png`` (atomically) and close it."""
        buf = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buf, format="png", dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        path = self.figure_path(stem)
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


def progress(i: int, n: int, label: str = "") -> None:
    """A one-line progress bar on stderr."""
    width = 30
    done = int(width * i / max(n, 1))
    end = "\n" if i >= n else ""
    sys.stderr.write(f"\r  [{'#' * done}{'.' * (width - done)}] {i}/{n} {label}{end}")
    sys.stderr.flush()
