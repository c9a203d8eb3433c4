"""Marker recordings in: C3D (via ``ezc3d``), Vicon Nexus/Tracker CSV and OpenSim TRC.

:func:`read_markers` returns :class:`Markers`: positions ``(T, M, 3)`` in metres with
unseen samples as NaN, the marker labels and the frame rate (Hz). Units come from the
file (C3D ``POINT:UNITS``, the CSV units row, the TRC header); a file that does not
state them is refused unless ``units=`` is given. Nothing is guessed silently.

:func:`write_markers` writes the same three formats (C3D needs the ``mocap`` extra),
so a simulated capture can be exported and a lab's pipeline checked end to end.

Every broken file (truncated, corrupt, unlabeled, no rate, no units) raises
``ValueError`` naming the file.
"""

from __future__ import annotations

import csv
import math
import os
import re
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["UNIT_SCALE", "Markers", "read_markers", "write_markers"]

#: metres per unit, for the unit names recordings use
UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "dm": 0.1, "m": 1.0, "in": 0.0254}
FORMATS = (".c3d", ".csv", ".trc")


class Markers(NamedTuple):
    """A marker recording.

    Attributes:
      positions: ``(T, M, 3)`` float64 metres; NaN where a marker was not seen.
      labels: ``M`` marker names, as in the file (Vicon CSV: ``"Subject:Marker"``).
      rate: frames per second (Hz).
      path: the file it came from (``""`` if built in memory).
    """

    positions: np.ndarray
    labels: tuple[str, ...]
    rate: float
    path: str = ""

    @property
    def times(self) -> np.ndarray:
        """``(T,)`` seconds from the first frame."""
        return np.arange(self.positions.shape[0]) / self.rate

    def index(self, label: str) -> int:
        """Position of ``label``; a bare name also matches ``"Subject:label"``."""
        if label in self.labels:
            return self.labels.index(label)
        hits = [i for i, name in enumerate(self.labels) if name.split(":")[-1] == label]
        if len(hits) == 1:
            return hits[0]
        where = f" in {self.path}" if self.path else ""
        if hits:
            raise ValueError(
                f"marker {label!r} is ambiguous{where}: {[self.labels[i] for i in hits]}"
            )
        raise ValueError(f"no marker {label!r}{where}; labels: {list(self.labels)}")

    def select(self, labels) -> np.ndarray:
        """``(T, K, 3)`` positions of the markers named in ``labels`` (in that order)."""
        if isinstance(labels, str):
            labels = [s for s in labels.split(",") if s]
        if not labels:
            raise ValueError("select needs at least one marker label")
        return self.positions[:, [self.index(label) for label in labels]]


def _scale(units: str, path, what: str) -> float:
    key = str(units).strip().lower()
    if key not in UNIT_SCALE:
        raise ValueError(
            f"{path}: unknown {what} {units!r}; expected one of {sorted(UNIT_SCALE)} "
            "(or pass units=)"
        )
    return UNIT_SCALE[key]


def read_markers(path, *, units: str | None = None) -> Markers:
    """Read a marker recording (``.c3d``, ``.csv`` Vicon export, ``.trc`` OpenSim).

    Args:
      path: the file; the format is chosen by its suffix.
      units: the length unit of the file's coordinates (``"mm"``, ``"m"``, ...), only
        for files that do not state it; a file that does state it must agree.

    Returns:
      :class:`Markers` in metres, NaN where unseen.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown marker file type {path.suffix!r}; expected {FORMATS}")
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    if units is not None:
        _scale(units, path, "units argument")
    reader = {".c3d": _read_c3d, ".csv": _read_vicon_csv, ".trc": _read_trc}[suffix]
    raw, labels, rate, file_units = reader(path)
    if file_units and units and _scale(file_units, path, "unit") != _scale(units, path, "unit"):
        raise ValueError(f"{path}: the file says units {file_units!r}, units= says {units!r}")
    unit = file_units or units
    if not unit:
        raise ValueError(
            f"{path}: the file does not state its length unit; pass units='mm' (or 'm')"
        )
    labels = tuple(str(s).strip() for s in labels)
    unlabeled = [s for s in labels if not s or re.fullmatch(r"\*\d+", s)]  # Vicon: "*12"
    if len(labels) != raw.shape[1] or (labels and len(unlabeled) == len(labels)):
        raise ValueError(
            f"{path}: unlabeled markers ({len(labels) - len(unlabeled)} labels for "
            f"{raw.shape[1]} markers); label them in the capture software before export"
        )
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"{path}: frame rate must be a positive number, got {rate!r}")
    if raw.shape[0] == 0 or raw.shape[1] == 0:
        raise ValueError(f"{path}: no frames or no markers ({raw.shape[0]} x {raw.shape[1]})")
    positions = np.where(np.isfinite(raw), raw, np.nan) * _scale(unit, path, "unit")
    return Markers(positions.astype(np.float64), labels, float(rate), str(path))


# ---------------------------------------------------------------------------- C3D


def _ezc3d(path):
    try:
        import ezc3d
    except ImportError as err:
        raise ImportError(
            f"reading or writing {path} needs ezc3d: pip install 'hrijax[mocap]'"
        ) from err
    return ezc3d


def _check_c3d_layout(path: Path) -> None:
    """The header's promises against the file's size (ezc3d hangs on a truncated
    parameter section and silently drops frames of a truncated data section)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 512 or head[1] != 0x50:
            raise ValueError(f"{path}: not a C3D file (no C3D header)")
        param_block = head[0]
        f.seek(max(param_block - 1, 0) * 512)
        param = f.read(4)
    if param_block < 2 or len(param) < 4 or param[1] != 0x50:
        raise ValueError(f"{path}: corrupt C3D file (no parameter section)")
    processor = param[3]
    if processor not in (84, 85, 86):  # Intel, DEC, MIPS
        raise ValueError(f"{path}: corrupt C3D file (unknown processor type {processor})")
    endian = ">" if processor == 86 else "<"
    n_points, n_analog, first, last = struct.unpack(endian + "4H", head[2:10])
    data_block = struct.unpack(endian + "H", head[16:18])[0]
    if processor == 85:  # DEC float: sign bit in the second byte
        is_float = bool(head[13] & 0x80)
    else:
        is_float = struct.unpack(endian + "f", head[12:16])[0] < 0
    word = 4 if is_float else 2
    frames = max(last - first + 1, 0)
    params_end = (param_block - 1 + param[2]) * 512
    data_end = (data_block - 1) * 512 + frames * (4 * n_points + n_analog) * word
    if data_block < 2 or size < params_end or size < data_end:
        raise ValueError(
            f"{path}: truncated C3D file ({size} bytes; its header needs "
            f"{max(params_end, data_end)})"
        )


def _param(group: dict, name: str, default=None):
    entry = group.get(name)
    return default if entry is None else entry.get("value", default)


def _read_c3d(path: Path):
    ezc3d = _ezc3d(path)
    _check_c3d_layout(path)
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises bare IOError/RuntimeError
        raise ValueError(f"{path}: corrupt C3D file ({err})") from err
    point = c3d["parameters"]["POINT"]
    labels = list(_param(point, "LABELS", []))
    for extra in ("LABELS2", "LABELS3", "LABELS4"):
        labels += list(_param(point, extra, []))
    points = np.asarray(c3d["data"]["points"], np.float64)  # (4, M, T)
    residuals = c3d["data"]["meta_points"].get("residuals")
    raw = np.moveaxis(points[:3], (0, 1, 2), (2, 1, 0))  # (T, M, 3)
    if residuals is not None and np.size(residuals):
        raw = np.where((np.asarray(residuals)[0].T < 0)[..., None], np.nan, raw)
    labels = labels[: raw.shape[1]] if len(labels) >= raw.shape[1] else labels
    rate = _param(point, "RATE", [c3d["header"]["points"]["frame_rate"]])
    units = _param(point, "UNITS", [])
    return raw, labels, float(rate[0]) if len(rate) else math.nan, units[0] if units else None


def _write_c3d(path: Path, markers: Markers, units: str) -> None:
    ezc3d = _ezc3d(path)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(markers.rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(markers.labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    xyz = np.moveaxis(markers.positions / UNIT_SCALE[units], (0, 1, 2), (2, 1, 0))
    c3d["data"]["points"] = np.concatenate([xyz, np.ones((1, *xyz.shape[1:]))])
    c3d.write(str(path))


# ---------------------------------------------------------------------- CSV / TRC


def _number(text: str, path, line: int) -> float:
    text = text.strip()
    if not text:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{path}, line {line}: expected a number, got {text!r}") from None


def _data_rows(rows, start: int, n_cols: int, path):
    """Frames from ``rows[start:]`` until a blank row: ``(T, n_cols)``, NaN for empty."""
    out = []
    for i in range(start, len(rows)):
        row = rows[i]
        if not any(cell.strip() for cell in row):
            break
        cells = row[2 : 2 + n_cols]
        if len(row) < 2:
            raise ValueError(f"{path}, line {i + 1}: truncated row")
        cells = cells + [""] * (n_cols - len(cells))
        out.append([_number(c, path, i + 1) for c in cells])
    return np.asarray(out, np.float64).reshape(len(out), n_cols)


def _read_vicon_csv(path: Path):
    """Vicon Nexus / Tracker ``Trajectories`` section: name, rate, labels (every third
    column from the third), ``Frame,Sub Frame,X,Y,Z,...``, units, then frames."""
    with open(path, newline="", encoding="utf-8-sig") as f:
        rows = list(csv.reader(f))
    starts = [i for i, row in enumerate(rows) if row and row[0].strip() == "Trajectories"]
    if not starts:
        raise ValueError(f"{path}: no 'Trajectories' section (not a Vicon CSV export?)")
    i = starts[0]
    if len(rows) < i + 5:
        raise ValueError(f"{path}: truncated 'Trajectories' header")
    rate = _number(rows[i + 1][0] if rows[i + 1] else "", path, i + 2)
    label_row, header, unit_row = rows[i + 2], rows[i + 3], rows[i + 4]
    n_cols = sum(1 for c in header[2:] if c.strip())
    if n_cols == 0 or n_cols % 3:
        raise ValueError(f"{path}, line {i + 4}: expected X,Y,Z columns per marker")
    labels = [
        label_row[2 + 3 * m] if 2 + 3 * m < len(label_row) else "" for m in range(n_cols // 3)
    ]
    units = {u.strip() for u in unit_row[2 : 2 + n_cols] if u.strip()}
    if len(units) > 1:
        raise ValueError(f"{path}, line {i + 5}: mixed units {sorted(units)}")
    data = _data_rows(rows, i + 5, n_cols, path)
    return data.reshape(len(data), n_cols // 3, 3), labels, rate, units.pop() if units else None


def _read_trc(path: Path):
    """OpenSim TRC: ``PathFileType`` line, a header of DataRate ... Units ..., its
    values, ``Frame# Time M1 (tab tab) M2 ...``, ``X1 Y1 Z1 ...``, then frames."""
    with open(path, newline="", encoding="utf-8-sig") as f:
        rows = [line.rstrip("\r\n").split("\t") for line in f]
    if len(rows) < 5 or not rows[0][0].startswith("PathFileType"):
        raise ValueError(f"{path}: not a TRC file (no PathFileType line)")
    keys = [k.strip() for k in rows[1]]
    values = rows[2] + [""] * (len(keys) - len(rows[2]))
    header = dict(zip(keys, (v.strip() for v in values), strict=False))
    if "NumMarkers" not in header or "DataRate" not in header:
        raise ValueError(f"{path}: TRC header lacks DataRate or NumMarkers")
    n_markers = int(_number(header["NumMarkers"], path, 3))
    rate = _number(header["DataRate"], path, 3)
    labels = [c for c in rows[3][2:] if c.strip()]
    start = 5
    while start < len(rows) and not any(c.strip() for c in rows[start]):
        start += 1  # OpenSim leaves a blank line before the frames
    data = _data_rows(rows, start, 3 * n_markers, path)
    if "NumFrames" in header and header["NumFrames"]:
        expected = int(_number(header["NumFrames"], path, 3))
        if len(data) != expected:
            raise ValueError(f"{path}: truncated TRC file ({len(data)} of {expected} frames)")
    return data.reshape(len(data), n_markers, 3), labels, rate, header.get("Units") or None


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def _write_vicon_csv(path: Path, markers: Markers, units: str) -> None:
    T, M, _ = markers.positions.shape
    xyz = markers.positions / UNIT_SCALE[units]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["Trajectories"])
        w.writerow([repr(float(markers.rate))])
        w.writerow(["", ""] + sum(([label, "", ""] for label in markers.labels), []))
        w.writerow(["Frame", "Sub Frame"] + ["X", "Y", "Z"] * M)
        w.writerow(["", ""] + [units] * (3 * M))
        for t in range(T):
            w.writerow([t + 1, 0] + [_fmt(v) for v in xyz[t].ravel()])


def _write_trc(path: Path, markers: Markers, units: str) -> None:
    T, M, _ = markers.positions.shape
    xyz = markers.positions / UNIT_SCALE[units]
    rate = repr(float(markers.rate))
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{T}\t{M}\t{units}\t{rate}\t1\t{T}",
        "Frame#\tTime\t" + "\t".join(f"{label}\t\t" for label in markers.labels),
        "\t\t" + "\t".join(f"X{m + 1}\tY{m + 1}\tZ{m + 1}" for m in range(M)),
        "",
    ]
    for t in range(T):
        values = "\t".join(_fmt(v) for v in xyz[t].ravel())
        lines.append(f"{t + 1}\t{t / markers.rate!r}\t{values}")
    path.write_text("\n".join(lines) + "\n")


def write_markers(path, markers: Markers, *, units: str = "mm") -> Path:
    """Write ``markers`` (metres) as ``.c3d``, ``.csv`` (Vicon layout) or ``.trc``.

    Coordinates are stored in ``units`` (default mm, as Vicon does); NaN (unseen) is
    an invalid point in C3D and an empty field in CSV and TRC. The file is written to
    a temporary name and moved into place.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown marker file type {path.suffix!r}; expected {FORMATS}")
    if units not in UNIT_SCALE:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE)}, got {units!r}")
    pos = np.asarray(markers.positions, np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 3 or pos.shape[0] == 0:
        raise ValueError(f"markers.positions must have shape (T >= 1, M, 3), got {pos.shape}")
    if len(markers.labels) != pos.shape[1]:
        raise ValueError(f"markers.labels must name all {pos.shape[1]} markers")
    if not (np.isfinite(markers.rate) and markers.rate > 0):
        raise ValueError(f"markers.rate must be a positive number of Hz, got {markers.rate!r}")
    markers = markers._replace(positions=pos)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{suffix}")
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = {".c3d": _write_c3d, ".csv": _write_vicon_csv, ".trc": _write_trc}[suffix]
    try:
        writer(tmp, markers, units)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
