"""The thesis' own numbers (``configs/thesis_tables.toml``), for side-by-side tables."""

from __future__ import annotations

import functools
import tomllib

from hrijax.runner.registry import checkout_root


@functools.cache
def thesis_tables() -> dict:
    with open(checkout_root() / "configs" / "thesis_tables.toml", "rb") as f:
        return tomllib.load(f)
