"""Saved models: arrays in one ``.npz``, a small JSON header beside them.

A file holds one object of a known kind (:data:`KINDS`): the NamedTuple models of the
library, field by field, or a bare array (``"q_table"``, ``"trajectory"``), and a
header ``__header__`` (a JSON string): ``format_version``, ``kind``, the ``fields``,
``hrijax_version``, the ``units`` and the ``config`` that made it (any
JSON-serializable dict, or a dataclass). No pickles: files load with
``allow_pickle=False``.

Loading checks the file before it trusts it: not an ``.npz``, truncated, no header,
another kind than asked for, a newer format version or a missing field is a
``ValueError`` naming the file.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

__all__ = ["FORMAT_VERSION", "KINDS", "load", "load_with_header", "save"]

FORMAT_VERSION = 1
HEADER = "__header__"
# kind -> "module:class" of a NamedTuple (imported on use: MJX only when needed), or
# None for a bare array
KINDS = {
    "gmm": "hrijax.gmm.em:GMM",
    "tpgmm": "hrijax.gmm.task_parameterized:TPGMM",
    "gmr": "hrijax.gmm.regression:GMRResult",
    "generalized_trajectory": "hrijax.soft_dtw.pipeline:GeneralizeResult",
    "kalman_model": "hrijax.kalman.filter:LinearGaussianModel",
    "q_learning": "hrijax.control.q_learning:LearningResult",
    "lift_params": "hrijax.tasks.lift_loop:LiftParams",
    "q_table": None,
    "trajectory": None,
}


def _class_of(kind: str):
    module, name = KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def _kind_of(obj) -> str | None:
    for kind, spec in KINDS.items():
        if spec is not None and type(obj).__name__ == spec.split(":")[1]:
            if isinstance(obj, _class_of(kind)):
                return kind
    return None


def _jsonable(value, name: str, path):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    try:
        json.dumps(value)
    except TypeError as err:
        raise TypeError(
            f"{name} for {path} must be JSON-serializable (a dict of numbers, strings, "
            f"lists) or a dataclass of those: {err}"
        ) from None
    return value


def save(path, obj, *, kind: str | None = None, config=None, units=None) -> Path:
    """Save ``obj`` to ``path`` (``.npz`` appended when missing); returns the path.

    Args:
      obj: a model of one of :data:`KINDS` (e.g. a ``GMM``), or an array with
        ``kind="q_table"`` or ``"trajectory"``.
      kind: the kind; inferred for the NamedTuple models, required for arrays.
      config: the config that made it (a dataclass or a JSON-serializable dict).
      units: what the numbers are in (a string or a dict of strings), e.g. ``"m"``.
    """
    from hrijax import __version__
    from hrijax.runner.store import write_atomic

    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    if kind is None:
        kind = _kind_of(obj)
        if kind is None:
            raise TypeError(
                f"cannot tell what to save to {path} from a {type(obj).__name__}: pass "
                f"kind= (one of {', '.join(KINDS)}); arrays need kind='q_table' or "
                "'trajectory'"
            )
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if KINDS[kind] is None:
        if not hasattr(obj, "shape"):
            raise TypeError(f"kind {kind!r} saves an array, got a {type(obj).__name__}")
        fields = {"value": np.asarray(obj)}
    else:
        cls = _class_of(kind)
        if not isinstance(obj, cls):
            raise TypeError(f"kind {kind!r} saves a {cls.__name__}, got {type(obj).__name__}")
        fields = {f: np.asarray(getattr(obj, f)) for f in cls._fields}
    for name, value in fields.items():
        if value.dtype == object:
            raise TypeError(f"field {name!r} of the {kind} is not a numeric array")
    header = {
        "format": "hrijax-model",
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "fields": list(fields),
        "hrijax_version": __version__,
        "units": _jsonable(units, "units", path),
        "config": _jsonable(config, "config", path),
    }
    buf = io.BytesIO()
    np.savez(buf, **fields, **{HEADER: np.asarray(json.dumps(header, sort_keys=True))})
    write_atomic(path, buf.getvalue())
    return path


def load_with_header(path, kind: str | None = None):
    """``(obj, header)`` from a file written by :func:`save`; ``kind`` (optional) is
    the kind expected. Arrays come back as ``jax`` arrays of their saved dtype (as the
    x64 setting allows)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as err:
        raise ValueError(
            f"{path} is not a readable hrijax model file (a .npz written by "
            f"hrijax.io.save): {type(err).__name__}: {err}"
        ) from None
    if HEADER not in arrays:
        raise ValueError(f"{path} has no hrijax header: not written by hrijax.io.save")
    try:
        header = json.loads(str(arrays.pop(HEADER)))
        version, saved_kind, fields = header["format_version"], header["kind"], header["fields"]
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} has a broken hrijax header: {err}") from None
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {version!r}; this hrijax reads versions up to "
            f"{FORMAT_VERSION}: upgrade hrijax (the file says {header.get('hrijax_version')})"
        )
    if saved_kind not in KINDS:
        raise ValueError(f"{path} holds an unknown kind {saved_kind!r}")
    if kind is not None and kind != saved_kind:
        raise ValueError(f"{path} holds a {saved_kind!r}, not the {kind!r} asked for")
    missing = [f for f in fields if f not in arrays]
    if missing:
        raise ValueError(f"{path} is missing the field(s) {missing} of its {saved_kind!r}")
    values = {f: jnp.asarray(arrays[f]) for f in fields}
    if KINDS[saved_kind] is None:
        return values["value"], header
    cls = _class_of(saved_kind)
    if list(fields) != list(cls._fields):
        raise ValueError(
            f"{path}'s {saved_kind!r} has fields {fields}, this hrijax expects {list(cls._fields)}"
        )
    return cls(**values), header


def load(path, kind: str | None = None):
    """The object saved at ``path`` by :func:`save` (see :func:`load_with_header`)."""
    return load_with_header(path, kind)[0]
