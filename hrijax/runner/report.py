"""The run's report page: ``<out>/index.md`` linking every table and figure."""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import sys
from importlib import metadata
from pathlib import Path

from hrijax.runner.store import VERDICTS, markdown_table, write_atomic

__all__ = ["write_claims", "write_index"]

_CLAIM_COLUMNS = ("experiment", "where", "claim", "thesis", "ours", "verdict", "depends")

_PACKAGES = ("hrijax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy")


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "-"


def _link(root: Path, path: Path) -> str:
    return Path(os.path.relpath(path, root)).as_posix()


def write_claims(out: Path, *, quick: bool = False) -> Path | None:
    """Gather every experiment's ``claims.json`` under ``out`` (this run's and earlier
    runs') into ``out/claims.md`` and ``out/claims.csv``: one row per thesis claim,
    experiments in the registry's order. Returns the .md, or None when no experiment
    recorded a claim."""
    from hrijax.runner import EXPERIMENTS

    out = Path(out)
    folders = [out / n for n in EXPERIMENTS] + sorted(
        p for p in out.iterdir() if p.is_dir() and p.name not in EXPERIMENTS
    )
    claims = []
    for folder in folders:
        path = folder / "claims.json"
        if path.exists():
            try:
                claims += json.loads(path.read_text())
            except ValueError as e:
                raise ValueError(f"{path}: not a claims file ({e})") from None
    if not claims:
        return None
    rows = [[c.get(k, "") for k in _CLAIM_COLUMNS] for c in claims]
    buf = io.StringIO()
    csv.writer(buf).writerows([list(_CLAIM_COLUMNS), *rows])
    write_atomic(out / "claims.csv", buf.getvalue())
    counts = {v: sum(c["verdict"] == v for c in claims) for v in VERDICTS}
    lines = [
        "# The thesis' claims, retested",
        "",
        f"{len(claims)} claims: " + ", ".join(f"{n} {v}" for v, n in counts.items() if n) + ".",
        "",
        "Each row: the claim, the thesis' figure, ours (95 % confidence intervals where "
        "there is a spread), the verdict, and the protocol choices it depends on "
        "(docs/thesis.md states every departure from the thesis and why).",
        "",
    ]
    if quick:
        lines += ["**These come from `--quick` settings: too few draws to cite.**", ""]
    lines.append(markdown_table([c.capitalize() for c in _CLAIM_COLUMNS], rows))
    path = out / "claims.md"
    write_atomic(path, "\n".join(lines))
    return path


def write_index(out: Path, runs, *, quick: bool = False, processes=(0, 1), jobs: int = 1) -> Path:
    """Write ``out/index.md``: versions, machine, per experiment its seed, time and
    every table and figure (with a one-line caption); experiments found in ``out``
    from earlier runs are listed after, by their files.

    Args:
      runs: this run's :class:`~hrijax.runner.jobs.RunRecord` s, in order.
      jobs: experiments that ran at once (their times then overlap).
    """
    import jax

    from hrijax.runner import EXPERIMENTS

    out = Path(out)
    lines = ["# hrijax: the thesis reproduction", ""]
    if (out / "claims.md").exists():
        lines += ["The thesis' claims and whether they hold: [claims.md](claims.md).", ""]
    lines += [
        "| experiment | what | seed | time (s) | of it compiling (s) | CPU (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| [{r.name}](#{r.name}) | {EXPERIMENTS.get(r.name, '')} | {r.seed} | "
            f"{r.seconds:.1f} | {r.compile_seconds:.1f} | {r.cpu_seconds:.1f} |"
        )
    devices = ", ".join(sorted({d.device_kind for d in jax.local_devices()}))
    lines += [
        "",
        f"Settings: {'--quick' if quick else 'default configs'}; "
        f"{processes[1]} process(es), {len(jax.local_devices())} local device(s) ({devices})"
        + (f"; {jobs} experiments at a time, each in a process of its own." if jobs > 1 else "."),
        f"Machine: {platform.platform()}, {os.cpu_count()} CPU cores, "
        f"Python {sys.version.split()[0]}.",
        "Versions: " + ", ".join(f"{p} {_version(p)}" for p in _PACKAGES) + ".",
        "",
    ]
    done = set()
    for r in runs:
        done.add(r.name)
        lines += [f"## {r.name}", ""]
        for kind, path, caption in r.outputs:
            if kind == "figure":
                lines.append(f"- figure: [{caption}]({_link(out, path)})")
            else:
                lines.append(f"- table: [{caption}]({_link(out, path)})")
        lines.append("")
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and (p / "cells").is_dir()):
        if folder.name in done:
            continue
        lines += [f"## {folder.name} (from an earlier run)", ""]
        for path in sorted(folder.glob("*.md")) + sorted(folder.glob("*.png")):
            lines.append(
                f"- {path.suffix[1:]}: [{path.stem.replace('_', ' ')}]({_link(out, path)})"
            )
        lines.append("")
    path = out / "index.md"
    write_atomic(path, "\n".join(lines))
    return path
