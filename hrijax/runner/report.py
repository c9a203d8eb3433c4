"""The run's report page: ``<out>/index.md`` linking every table and figure."""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata
from pathlib import Path

from hrijax.runner.store import write_atomic

__all__ = ["write_index"]

_PACKAGES = ("hrijax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy")


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "-"


def _link(root: Path, path: Path) -> str:
    return Path(os.path.relpath(path, root)).as_posix()


def write_index(out: Path, runs, *, quick: bool = False, processes=(0, 1)) -> Path:
    """Write ``out/index.md``: versions, machine, per experiment its seed, time and
    every table and figure (with a one-line caption); experiments found in ``out``
    from earlier runs are listed after, by their files.

    Args:
      runs: ``[(name, ResultStore, seconds)]`` of this run, in order.
    """
    import jax

    from hrijax.runner import EXPERIMENTS

    out = Path(out)
    lines = ["# hrijax: the thesis reproduction", ""]
    if (out / "claims.md").exists():
        lines += ["The thesis' claims and whether they hold: [claims.md](claims.md).", ""]
    lines += [
        "| experiment | what | seed | time (s) |",
        "|---|---|---|---|",
    ]
    for name, store, seconds in runs:
        seed = store.config.get("seed", "-")
        lines.append(
            f"| [{name}](#{name}) | {EXPERIMENTS.get(name, '')} | {seed} | {seconds:.1f} |"
        )
    devices = ", ".join(sorted({d.device_kind for d in jax.local_devices()}))
    lines += [
        "",
        f"Settings: {'--quick' if quick else 'default configs'}; "
        f"{processes[1]} process(es), {len(jax.local_devices())} local device(s) ({devices}).",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPU cores, "
        f"Python {sys.version.split()[0]}.",
        "Versions: " + ", ".join(f"{p} {_version(p)}" for p in _PACKAGES) + ".",
        "",
    ]
    done = set()
    for name, store, _ in runs:
        done.add(name)
        lines += [f"## {name}", ""]
        for kind, path, caption in store.outputs:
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
