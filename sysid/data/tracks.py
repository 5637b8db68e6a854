"""Reading the files that trackers write: DeepLabCut, DLTdv8, Open Source Physics Tracker, plain CSV.

A lab tracks its films with a tracker, not with :mod:`sysid.synth`. Each tracker writes marker
positions in its own layout, unit and image orientation; a *format* object reads one trial's file
into :class:`Tracks`: frame times [s] and, per marker (``pivot``, ``base``, ``arm``), positions in
the project's frame (millimetres, x right, y up; NaN where the marker was not tracked), which
:mod:`sysid.import_tracks` then writes as a dataset of the project's format (``datasets/README.md``).

Formats (strategy objects; :data:`FORMATS` maps the command-line names to their classes):

* :class:`DeepLabCut` (``dlc``): DeepLabCut's CSV, three header rows ``scorer`` / ``bodyparts`` /
  ``coords`` (four with ``individuals`` for multi-animal projects), then one row per frame: the frame
  index, and ``x``, ``y``, ``likelihood`` per body part. Pixels, image coordinates (y down). A
  position whose likelihood is below ``min_likelihood`` (default 0.6) is missing.
* :class:`DLTdv` (``dltdv``): DLTdv8's ``*xypts.csv``: columns ``pt<i>_cam<j>_X`` / ``_Y``, one row
  per frame from the first frame, ``NaN`` where a point was not digitised. Pixels with DLTdv's origin
  at the image's lower left (y up).
* :class:`OSPTracker` (``tracker``): a data export of Open Source Physics Tracker holding the three
  tracks (``#multi:`` on the first line, the track names on the second, ``t x y x y ...`` on the
  third; tab- or comma-separated). Calibrated units (Tracker writes none: give ``unit``), Tracker's
  world frame (y up), a time column in seconds.
* :class:`PlainCSV` (``csv``): any CSV with a time (or frame) column and an x and a y column per
  marker, named ``<marker>_x`` / ``<marker>_y`` (also ``<marker> x``, ``<marker>.x``, any case);
  the delimiter (``,`` ``;`` tab) and a decimal comma are detected.

Marker names map the project's markers to the file's (``{"pivot": "knee", ...}``; default: the same
names, ``pt1..pt3`` for DLTdv). Every problem is a :class:`~sysid.data.format.DatasetError` with one
line naming the file and, where there is one, the line.
"""

from __future__ import annotations

import csv
import io
import math
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Mapping, Optional

import numpy as np
import pandas as pd

from sysid._io import MAX_TABLE_BYTES, read_bytes
from sysid.data.format import MARKERS, DatasetError

__all__ = ["Tracks", "ImportOptions", "TrackFormat", "DeepLabCut", "DLTdv", "OSPTracker", "PlainCSV", "FORMATS",
           "UNITS_MM", "format_from_name"]

UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}  # millimetres per unit of a calibrated file
MAX_FRAMES = 2_000_000


@dataclass(frozen=True)
class Tracks:
    """One trial's marker tracks in the project's frame.

    ``t`` ``(N,)`` [s] frame times (strictly increasing); ``xy[name]`` ``(N, 2)`` [mm], x right,
    y up, NaN where the marker is missing, for ``name`` in ``pivot``, ``base``, ``arm``.
    """

    t: np.ndarray
    xy: Mapping[str, np.ndarray]

    def table(self) -> pd.DataFrame:
        """The project's trial table: ``t_s`` and the six ``<marker>_<x|y>_mm`` columns."""
        cols = {"t_s": self.t}
        for m in MARKERS:
            cols[f"{m}_x_mm"] = self.xy[m][:, 0]
            cols[f"{m}_y_mm"] = self.xy[m][:, 1]
        return pd.DataFrame(cols)


@dataclass(frozen=True)
class ImportOptions:
    """How to read a tracker's numbers.

    Attributes
    ----------
    markers
        The file's name of each project marker (``pivot``, ``base``, ``arm``); missing keys take the
        format's default.
    mm_per_px
        Scale of pixel formats [mm per pixel] (required by ``dlc`` and ``dltdv``).
    unit
        Length unit of calibrated formats (``mm``, ``cm``, ``m``; required by ``tracker``, default
        ``mm`` for ``csv``).
    y_down
        ``True``: the file's y grows downwards (image coordinates) and is mirrored; ``False``: y up;
        ``None``: the format's convention.
    min_likelihood
        DeepLabCut: positions below this likelihood are missing (0 to 1).
    fps
        Frame rate [1/s] for formats without a time column (from the manifest unless given).
    """

    markers: Mapping[str, str] = field(default_factory=dict)
    mm_per_px: Optional[float] = None
    unit: Optional[str] = None
    y_down: Optional[bool] = None
    min_likelihood: float = 0.6

    def __post_init__(self) -> None:
        unknown = sorted(set(self.markers) - set(MARKERS))
        if unknown:
            raise DatasetError(f"--markers: unknown marker {unknown[0]!r} (expected pivot, base, arm)")
        if self.mm_per_px is not None and not (math.isfinite(self.mm_per_px) and 0 < self.mm_per_px <= 1e3):
            raise DatasetError(f"--mm-per-px must be in (0, 1000] mm per pixel, got {self.mm_per_px!r}")
        if self.unit is not None and self.unit not in UNITS_MM:
            raise DatasetError(f"--unit must be one of {', '.join(UNITS_MM)}, got {self.unit!r}")
        if not (0.0 <= self.min_likelihood <= 1.0):
            raise DatasetError(f"--min-likelihood must be in [0, 1], got {self.min_likelihood!r}")


class TrackFormat(ABC):
    """A tracker's file layout. :meth:`read` returns the trial's :class:`Tracks`."""

    name: ClassVar[str]
    pixels: ClassVar[bool]          # coordinates in pixels (needs mm_per_px)
    y_down: ClassVar[bool]          # the format's own y convention
    has_time: ClassVar[bool]        # a time column (else frames at 1/fps from 0)
    default_markers: ClassVar[Mapping[str, str]] = {m: m for m in MARKERS}

    def read(self, path: Path, options: ImportOptions, fps: float, label: Optional[str] = None) -> Tracks:
        """Read ``path`` into project units and orientation (``label``: how messages name the file)."""
        label = label or str(path)
        data = read_bytes(path, "tracker file", max_bytes=MAX_TABLE_BYTES, error=DatasetError)
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            line = data[: exc.start].count(b"\n") + 1
            raise DatasetError(f"{label}: line {line}: not UTF-8 text") from None
        if not text.strip():
            raise DatasetError(f"{label}: empty file")
        names = {**self.default_markers, **options.markers}
        t, xy = self._parse(text, names, options, label)
        scale = self._scale(options, label)
        flip = self.y_down if options.y_down is None else options.y_down
        if t is None:
            t = np.arange(len(next(iter(xy.values())))) / float(fps)
        if t.size == 0:
            raise DatasetError(f"{label}: no frames")
        if t.size > MAX_FRAMES:
            raise DatasetError(f"{label}: {t.size} frames, over the limit of {MAX_FRAMES}")
        out = {}
        for m in MARKERS:
            a = np.asarray(xy[m], dtype=float) * scale
            if flip:
                a = a * np.array([1.0, -1.0])
            out[m] = a
        return Tracks(np.asarray(t, dtype=float), out)

    def _scale(self, options: ImportOptions, label: str) -> float:
        if self.pixels:
            if options.unit is not None:
                raise DatasetError(f"{label}: {self.name} files are in pixels: give --mm-per-px, not --unit")
            if options.mm_per_px is None:
                raise DatasetError(f"{label}: {self.name} files are in pixels: give --mm-per-px (millimetres per pixel)")
            return float(options.mm_per_px)
        if options.mm_per_px is not None and options.unit is not None:
            raise DatasetError("--mm-per-px and --unit: give one of them")
        if options.mm_per_px is not None:
            return float(options.mm_per_px)
        if options.unit is None:
            if self.name == "tracker":
                raise DatasetError(f"{label}: Tracker exports carry no length unit: give --unit mm|cm|m "
                                   "(the unit of the video's calibration)")
            return 1.0
        return UNITS_MM[options.unit]

    @abstractmethod
    def _parse(self, text: str, names: Mapping[str, str], options: ImportOptions, label: str):
        """``(t or None, {marker: (N, 2) array in file units and orientation})``."""


def _numbers(cells: list[str], label: str, first_line: int, decimal_comma: bool = False) -> np.ndarray:
    """A list of rows of text cells as a float array (empty / NaN cells -> NaN), errors naming the line."""
    out = np.full((len(cells), len(cells[0]) if cells else 0), np.nan)
    for i, row in enumerate(cells):
        for j, c in enumerate(row):
            c = c.strip()
            if c == "" or c.lower() in ("nan", "na", "null"):
                continue
            if decimal_comma:
                c = c.replace(",", ".")
            try:
                v = float(c)
            except ValueError:
                raise DatasetError(f"{label}: line {first_line + i}: not a number: {c[:40]!r}") from None
            if not math.isfinite(v):
                raise DatasetError(f"{label}: line {first_line + i}: not finite: {c[:40]!r}")
            out[i, j] = v
    return out


def _rows(text: str, delimiter: str, label: str, first_line: int, width: int) -> list[list[str]]:
    rows = []
    for k, row in enumerate(csv.reader(io.StringIO(text), delimiter=delimiter)):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < width:
            raise DatasetError(f"{label}: line {first_line + k}: {len(row)} fields, the header has {width} "
                               "(a truncated file?)")
        rows.append(row[:width])
    return rows


def _missing_marker(label: str, what: str, name: str, available) -> DatasetError:
    avail = ", ".join(sorted(dict.fromkeys(available)))[:200]
    return DatasetError(f"{label}: no {what} {name!r} (the file has: {avail}); map the markers with "
                        "--markers pivot=NAME,base=NAME,arm=NAME")


class DeepLabCut(TrackFormat):
    """DeepLabCut's CSV (``scorer`` / [``individuals``] / ``bodyparts`` / ``coords`` header rows)."""

    name, pixels, y_down, has_time = "dlc", True, True, False

    def _parse(self, text, names, options, label):
        lines = text.splitlines()
        heads = [next(csv.reader([ln])) if ln.strip() else [""] for ln in lines[:4]]
        firsts = [h[0].strip().lower() for h in heads]
        if firsts[:3] == ["scorer", "bodyparts", "coords"]:
            nh, parts, coords = 3, heads[1], heads[2]
        elif firsts[:4] == ["scorer", "individuals", "bodyparts", "coords"]:
            nh, parts, coords = 4, heads[2], heads[3]
            if len({c.strip() for c in heads[1][1:]}) > 1:
                raise DatasetError(f"{label}: a multi-animal file with several individuals; export one individual")
        else:
            raise DatasetError(f"{label}: not a DeepLabCut CSV (expected header rows 'scorer', 'bodyparts', 'coords' "
                               "in the first column)")
        width = len(coords)
        cols = {(parts[j].strip(), coords[j].strip().lower()): j for j in range(1, width)}
        rows = _rows("\n".join(lines[nh:]), ",", label, nh + 1, width)
        if not rows:
            raise DatasetError(f"{label}: no frames after the header")
        a = _numbers(rows, label, nh + 1)
        frame = a[:, 0]
        if np.isnan(frame).any() or np.any(np.diff(frame) != 1):
            k = int(np.flatnonzero(np.isnan(frame) | np.r_[False, np.diff(frame) != 1])[0])
            raise DatasetError(f"{label}: line {nh + 1 + k}: frame indices must count up by one")
        xy = {}
        for m in MARKERS:
            part = names[m]
            if (part, "x") not in cols or (part, "y") not in cols:
                raise _missing_marker(label, "body part", part, [p.strip() for p in parts[1:]])
            pos = a[:, [cols[(part, "x")], cols[(part, "y")]]]
            if (part, "likelihood") in cols:
                lik = a[:, cols[(part, "likelihood")]]
                pos[~(lik >= options.min_likelihood)] = np.nan
            xy[m] = pos
        return None, xy


class DLTdv(TrackFormat):
    """DLTdv8's ``xypts.csv`` (``pt<i>_cam<j>_X``/``_Y`` columns, one row per frame)."""

    name, pixels, y_down, has_time = "dltdv", True, False, False
    default_markers = {"pivot": "pt1", "base": "pt2", "arm": "pt3"}
    _COL = re.compile(r"^(pt\d+)_(cam\d+)_([XY])$", re.IGNORECASE)

    def _parse(self, text, names, options, label):
        lines = text.splitlines()
        header = [h.strip() for h in next(csv.reader([lines[0]]))]
        cols = {}
        for j, h in enumerate(header):
            m = self._COL.match(h)
            if m:
                cols[(m.group(1).lower(), m.group(2).lower(), m.group(3).upper())] = j
        if not cols:
            raise DatasetError(f"{label}: not a DLTdv xypts file (expected columns like pt1_cam1_X, pt1_cam1_Y)")
        rows = _rows("\n".join(lines[1:]), ",", label, 2, len(header))
        if not rows:
            raise DatasetError(f"{label}: no frames after the header")
        a = _numbers(rows, label, 2)
        xy = {}
        for m in MARKERS:
            want = names[m].lower()
            pt, _, cam = want.partition("_")
            cam = cam or "cam1"
            if (pt, cam, "X") not in cols or (pt, cam, "Y") not in cols:
                raise _missing_marker(label, "point", names[m], [f"{p}_{c}" for p, c, _ in cols])
            xy[m] = a[:, [cols[(pt, cam, "X")], cols[(pt, cam, "Y")]]]
        return None, xy


class OSPTracker(TrackFormat):
    """An Open Source Physics Tracker data export with several tracks (``#multi:``)."""

    name, pixels, y_down, has_time = "tracker", False, False, True

    def _parse(self, text, names, options, label):
        lines = text.splitlines()
        if len(lines) < 3:
            raise DatasetError(f"{label}: not a Tracker export (expected a track-name line, a column line and data)")
        delim = "\t" if "\t" in lines[1] or "\t" in lines[2] else ","
        first = lines[0].strip()
        if first.lower().startswith("#multi"):
            tracks_line, cols_line, start = lines[1], lines[2], 3
        else:
            raise DatasetError(f"{label}: holds one track ({first[:40]!r}); export the pivot, base and arm tracks "
                               "together (Tracker: select all three in the data table's columns) so that the file "
                               "starts with '#multi:'")
        cols = [c.strip() for c in next(csv.reader([cols_line], delimiter=delim))]
        tracks = [c.strip() for c in next(csv.reader([tracks_line], delimiter=delim))]
        tracks += [""] * (len(cols) - len(tracks))
        if not cols or cols[0].lower() != "t":
            raise DatasetError(f"{label}: line {start}: the first column must be the time 't' (got {cols[:1]})")
        # each track name sits above its first column; the columns up to the next name are its own
        owner, current = [], ""
        for j, c in enumerate(cols):
            if tracks[j]:
                current = tracks[j]
            owner.append(current if j else "")
        body = "\n".join(lines[start:])
        decimal_comma = delim != "," and re.search(r"\d,\d", body) is not None
        rows = _rows(body, delim, label, start + 1, len(cols))
        if not rows:
            raise DatasetError(f"{label}: no frames after the header")
        a = _numbers(rows, label, start + 1, decimal_comma)
        xy = {}
        for m in MARKERS:
            want = names[m]
            jx = [j for j in range(1, len(cols)) if owner[j] == want and cols[j].lower() == "x"]
            jy = [j for j in range(1, len(cols)) if owner[j] == want and cols[j].lower() == "y"]
            if not jx or not jy:
                raise _missing_marker(label, "track", want, [o for o in owner[1:] if o])
            xy[m] = a[:, [jx[0], jy[0]]]
        t = a[:, 0]
        if np.isnan(t).any():
            k = int(np.flatnonzero(np.isnan(t))[0])
            raise DatasetError(f"{label}: line {start + 1 + k}: the time 't' is missing")
        return t, xy


class PlainCSV(TrackFormat):
    """A CSV with a time (or frame) column and ``<marker>_x`` / ``<marker>_y`` columns."""

    name, pixels, y_down, has_time = "csv", False, False, True
    TIME_NAMES = ("t_s", "t", "time", "time_s", "t [s]", "time [s]", "time (s)", "t (s)")
    FRAME_NAMES = ("frame", "frame_index", "frames")

    def __init__(self, time_column: Optional[str] = None):
        self.time_column = time_column

    def _scale(self, options, label):
        if options.mm_per_px is not None and options.unit is None:
            return float(options.mm_per_px)  # a pixel CSV
        return super()._scale(options, label)

    def _parse(self, text, names, options, label):
        lines = text.splitlines()
        sample = "\n".join(lines[:20])
        counts = {d: sample.count(d) for d in (";", "\t", ",")}
        delim = ";" if counts[";"] > 0 and counts[";"] >= counts["\t"] else ("\t" if counts["\t"] > 0 else ",")
        header = [h.strip() for h in next(csv.reader([lines[0]], delimiter=delim))]
        body = "\n".join(lines[1:])
        decimal_comma = delim != "," and re.search(r"\d,\d", body) is not None
        key = {_norm(h): j for j, h in enumerate(header)}
        rows = _rows(body, delim, label, 2, len(header))
        if not rows:
            raise DatasetError(f"{label}: no frames after the header")
        a = _numbers(rows, label, 2, decimal_comma)
        xy = {}
        for m in MARKERS:
            n = names[m]
            jx, jy = key.get(_norm(n + "_x")), key.get(_norm(n + "_y"))
            if jx is None or jy is None:
                raise DatasetError(f"{label}: no columns {n}_x and {n}_y (the header has: {', '.join(header)[:200]}); "
                                   "map the markers with --markers pivot=NAME,base=NAME,arm=NAME")
            xy[m] = a[:, [jx, jy]]
        if self.time_column is not None:
            j = key.get(_norm(self.time_column))
            if j is None:
                raise DatasetError(f"{label}: no time column {self.time_column!r} (the header has: {', '.join(header)[:200]})")
            return self._time(a[:, j], label), xy
        for n in self.TIME_NAMES:
            if _norm(n) in key:
                return self._time(a[:, key[_norm(n)]], label), xy
        for n in self.FRAME_NAMES:
            if _norm(n) in key:
                return None, xy
        raise DatasetError(f"{label}: no time column (one of {', '.join(self.TIME_NAMES)}) or frame column; "
                           "name it with --time COLUMN")

    @staticmethod
    def _time(t: np.ndarray, label: str) -> np.ndarray:
        if np.isnan(t).any():
            k = int(np.flatnonzero(np.isnan(t))[0])
            raise DatasetError(f"{label}: line {k + 2}: the time is missing")
        return t


def _norm(name: str) -> str:
    return re.sub(r"[\s_.]+", "_", name.strip().lower())


FORMATS: dict[str, type[TrackFormat]] = {"dlc": DeepLabCut, "dltdv": DLTdv, "tracker": OSPTracker, "csv": PlainCSV}


def format_from_name(name: str, **kwargs) -> TrackFormat:
    """The format object of a command-line name (``dlc``, ``dltdv``, ``tracker``, ``csv``)."""
    try:
        cls = FORMATS[name]
    except KeyError:
        raise DatasetError(f"--format: unknown format {name!r} (expected one of {', '.join(FORMATS)})") from None
    return cls(**kwargs) if cls is PlainCSV else cls()
