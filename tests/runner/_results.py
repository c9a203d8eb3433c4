"""What two runs of ``hrijax reproduce`` must agree on: their result files."""

import json
import os


def untimed(data: bytes) -> bytes:
    """A cell's JSON without its wall-clock fields (``*_s`` keys): they differ by nature."""

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if not k.endswith("_s")}
        return [strip(v) for v in x] if isinstance(x, list) else x

    return json.dumps(strip(json.loads(data))).encode()


def result_files(root):
    """``{relative path: bytes}`` of every result under ``root``: cells untimed; the
    compile cache, the lock and ``index.md`` (it names times and process counts) left out."""
    out = {}
    for dirpath, dirs, names in os.walk(root):
        dirs[:] = [d for d in dirs if d != ".jax_cache"]  # compiled programs, not results
        for name in names:
            if name not in ("index.md", ".hrijax.lock"):
                path = os.path.join(dirpath, name)
                data = open(path, "rb").read()
                cell = os.path.basename(dirpath) == "cells" and name.endswith(".json")
                out[os.path.relpath(path, root)] = untimed(data) if cell else data
    return out
