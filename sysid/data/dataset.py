"""Camera-tracking datasets: the on-disk format, its validating loader, typed ``Trial``/``Dataset``.

The format is fixed by ``datasets/README.md`` (issue 4). A dataset is a folder with

* ``manifest.csv``: one row per trial, columns ``trial_id, profile_id, file, fps,
  profile_kind`` (``poly`` or ``knots``), ``f0_N, t_d_s, n`` (poly), ``knot_dt_s, knots_N``
  (knots, values joined by ``;``) and an optional ``notes``;
* one table per trial (``.csv``, ``.csv.gz`` or ``.parquet``) with the camera time ``t_s`` [s]
  and the tracked markers ``pivot_x_mm, pivot_y_mm, base_x_mm, base_y_mm, arm_x_mm, arm_y_mm``
  [mm] in the image plane, or instead of the markers an already-computed ``theta_rad`` [rad].
  Missing tracking is an empty cell (NaN).

:func:`load_dataset` reads and validates everything. Problems of the dataset as a whole (no
manifest, missing manifest columns) raise :class:`DatasetError`; a trial that cannot be
trusted is skipped with a :class:`DatasetWarning` naming its file and why, and listed in
:attr:`Dataset.rejected`, never dropped silently. :func:`load_trial` reads one table and raises
instead. Every message is one line that names the file and the line (CSV; the header is line 1)
or the row (Parquet, counted from 1 over the data rows) and the column.

Validation of a trial table (limits in :class:`Limits`):

* the required columns exist, with the format's units (``arm_x_px`` or ``t_ms`` are unknown
  units), no column appears twice, and every cell is a finite number or empty;
* ``t_s`` is present in every row, strictly increasing (no duplicated time), and each step is
  one frame of the manifest's ``fps`` (relative tolerance ``fps_rtol``);
* no marker misses more than ``max_missing_fraction`` of the frames, and no interior gap is
  longer than ``max_gap_frames``;
* no marker jumps by more than ``max_jump_mm`` per frame (a tracking swap), ``theta_rad`` by no
  more than ``max_jump_rad`` per frame.

Short interior gaps are then filled by monotone cubic (PCHIP) interpolation in time, column by
column, and flagged in the boolean ``interpolated`` column; frames at the start or the end where
the leg's track (``arm`` or ``theta_rad``) is missing are trimmed; the femur's markers (``pivot``,
``base``, which do not move) are filled with their nearest tracked value there.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
import re
import warnings
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
import pandas as pd

from sysid._errors import InputError

__all__ = [
    "DatasetError",
    "DatasetWarning",
    "Limits",
    "ProfileSpec",
    "Trial",
    "Rejection",
    "Dataset",
    "load_dataset",
    "load_trial",
    "read_table",
    "read_manifest",
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "TIME_COLUMN",
    "MARKER_COLUMNS",
    "THETA_COLUMN",
    "TABLE_SUFFIXES",
    "PROFILE_KINDS",
]

MANIFEST = "manifest.csv"
#: Required manifest columns, in the file's order; ``notes`` may follow.
MANIFEST_COLUMNS = ("trial_id", "profile_id", "file", "fps", "profile_kind", "f0_N", "t_d_s", "n",
                    "knot_dt_s", "knots_N")
OPTIONAL_MANIFEST_COLUMNS = ("notes",)
PROFILE_KINDS = ("poly", "knots")
TIME_COLUMN = "t_s"
MARKERS = ("pivot", "base", "arm")
MARKER_COLUMNS = tuple(f"{m}_{c}_mm" for m in MARKERS for c in ("x", "y"))
THETA_COLUMN = "theta_rad"
TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet")
_FEMUR = ("pivot", "base")

# quantity -> expected unit, for the unit check of column names
_QUANTITIES = {"t": "s", "theta": "rad", **{f"{m}_{c}": "mm" for m in MARKERS for c in ("x", "y")}}
_NAME_UNIT = re.compile(r"^(?P<q>t|theta|(?:pivot|base|arm)_[xy])(?:_(?P<u1>[^\s_]+)|\s*[\[(](?P<u2>[^\])]*)[\])])?$")


class DatasetError(InputError):
    """A dataset or trial table violates the format (one line naming the file, line/row and column)."""


class DatasetWarning(UserWarning):
    """A trial was skipped by :func:`load_dataset` (the message names the file and why)."""


@dataclass(frozen=True)
class Limits:
    """Validation limits of a trial table.

    Attributes
    ----------
    fps_rtol : float
        Allowed relative deviation of each time step from ``1 / fps`` (default 1 %).
    max_missing_fraction : float
        Largest fraction of frames a marker (or ``theta_rad``) may miss (default 0.10).
    max_gap_frames : int
        Longest interior gap that is interpolated, in frames (default 12, 2 ms at 6000 fps).
    max_jump_mm : float
        Largest marker displacement per frame [mm] (default 5 mm: the leg marker moves less
        than 1.5 mm per frame at 6000 fps); more is a tracking swap.
    max_jump_rad : float
        Largest change of ``theta_rad`` per frame [rad] (default 0.5).
    min_frames : int
        Fewest frames a usable trial has after trimming (default 60, 10 ms at 6000 fps).
    """

    fps_rtol: float = 0.01
    max_missing_fraction: float = 0.10
    max_gap_frames: int = 12
    max_jump_mm: float = 5.0
    max_jump_rad: float = 0.5
    min_frames: int = 60


@dataclass(frozen=True)
class ProfileSpec:
    """The command of a trial, as the manifest gives it.

    Attributes
    ----------
    kind : str
        ``"poly"``: ``f0 (1 - (t/t_d)^n)`` for ``t < t_d`` (eq. 7); ``"knots"``: values every
        ``knot_dt`` seconds, linearly interpolated, the last one held.
    f0_N, t_d_s, n : float or None
        Polynomial decay: initial force [N], decay time [s], exponent (poly only).
    knot_dt_s : float or None
        Knot interval [s] (knots only).
    knots_N : tuple of float or None
        Knot forces [N] (knots only).
    """

    kind: str
    f0_N: Optional[float] = None
    t_d_s: Optional[float] = None
    n: Optional[float] = None
    knot_dt_s: Optional[float] = None
    knots_N: Optional[tuple[float, ...]] = None

    def __post_init__(self) -> None:
        if self.kind not in PROFILE_KINDS:
            raise DatasetError(f"unknown profile kind {self.kind!r} (expected poly or knots)")
        if self.kind == "poly":
            for name in ("f0_N", "t_d_s", "n"):
                v = getattr(self, name)
                if v is None or not math.isfinite(v):
                    raise DatasetError(f"poly profile: {name} must be a finite number")
            if self.t_d_s <= 0 or self.n <= 0:
                raise DatasetError("poly profile: t_d_s and n must be > 0")
        else:
            if self.knot_dt_s is None or not (math.isfinite(self.knot_dt_s) and self.knot_dt_s > 0):
                raise DatasetError("knots profile: knot_dt_s must be a number > 0")
            if not self.knots_N or not all(math.isfinite(v) for v in self.knots_N):
                raise DatasetError("knots profile: knots_N must hold at least one finite number")

    def to_profile(self, dtype=None):
        """The command as a :mod:`sysid.model.profiles` object (batch 1): ``PolyDecay`` or ``Knots``."""
        import torch

        from sysid.model.profiles import Knots, PolyDecay

        dtype = dtype or torch.float64
        if self.kind == "poly":
            return PolyDecay(self.f0_N, self.t_d_s, self.n, dtype=dtype)
        return Knots(list(self.knots_N), knot_dt=self.knot_dt_s, dtype=dtype)

    def describe(self) -> str:
        """Short human-readable form, e.g. ``poly f0=3 N t_d=0.1 s n=2``."""
        if self.kind == "poly":
            return f"poly f0={self.f0_N:g} N t_d={self.t_d_s:g} s n={self.n:g}"
        k = self.knots_N
        body = ";".join(f"{v:g}" for v in k) if len(k) <= 6 else ";".join(f"{v:g}" for v in k[:4]) + f";...({len(k)})"
        return f"knots dt={self.knot_dt_s:g} s [{body}] N"

    def manifest_fields(self) -> dict[str, str]:
        """The manifest cells of this command (``f0_N``... ``knots_N``), as text."""
        out = {c: "" for c in ("f0_N", "t_d_s", "n", "knot_dt_s", "knots_N")}
        if self.kind == "poly":
            out.update(f0_N=_num(self.f0_N), t_d_s=_num(self.t_d_s), n=_num(self.n))
        else:
            out.update(knot_dt_s=_num(self.knot_dt_s), knots_N=";".join(_num(v) for v in self.knots_N))
        return out


def _num(v: float) -> str:
    """Shortest text that reads back to ``v`` (``repr``), without a trailing ``.0``."""
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


@dataclass(frozen=True, eq=False)
class Trial:
    """One validated trial.

    Attributes
    ----------
    trial_id, profile_id : str
        Identifiers from the manifest; trials of one profile share one command.
    file : pathlib.Path
        The trial table.
    fps : float
        Camera frame rate [1/s].
    profile : ProfileSpec or None
        The command (None for a table loaded without a manifest).
    frames : pandas.DataFrame
        ``N`` rows: ``t_s`` [s] (camera time; the command starts at an unknown time, typically
        5-25 ms after the first frame), either the six marker columns [mm] or ``theta_rad``
        [rad], gap-free, and ``interpolated`` (bool: the frame was filled in).
    source : str
        ``"markers"`` or ``"theta"`` (which columns the table had).
    flags : tuple of str
        What the loader did (``"interpolated 7 frames in 3 gaps"``, ``"trimmed 2 leading frames"``).
    notes : str
        The manifest's ``notes`` cell.
    """

    trial_id: str
    profile_id: str
    file: Path
    fps: float
    profile: Optional[ProfileSpec]
    frames: pd.DataFrame
    source: str
    flags: tuple[str, ...] = ()
    notes: str = ""

    @property
    def t_s(self) -> np.ndarray:
        """Camera time [s], shape ``(N,)``."""
        return self.frames[TIME_COLUMN].to_numpy()

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def n_interpolated(self) -> int:
        return int(self.frames["interpolated"].sum())

    def marker(self, name: str) -> np.ndarray:
        """Track of marker ``name`` (``pivot``, ``base``, ``arm``) [mm], shape ``(N, 2)``."""
        if self.source != "markers":
            raise DatasetError(f"{self.file}: trial {self.trial_id} has theta_rad, not markers")
        return self.frames[[f"{name}_x_mm", f"{name}_y_mm"]].to_numpy()


@dataclass(frozen=True)
class Rejection:
    """A trial :func:`load_dataset` skipped: its file (or manifest line) and why (one line)."""

    trial_id: str
    file: str
    reason: str

    def __str__(self) -> str:
        return f"{self.file}: skipped: {self.reason}"


@dataclass(frozen=True, eq=False)
class Dataset:
    """A loaded dataset: the manifest, the usable trials and the rejected ones.

    Attributes
    ----------
    root : pathlib.Path
        The dataset folder.
    manifest : pandas.DataFrame
        The manifest as text cells (one row per listed trial, rejected ones included).
    trials : tuple of Trial
        The usable trials, in manifest order.
    rejected : tuple of Rejection
        The skipped trials and why.
    """

    root: Path
    manifest: pd.DataFrame
    trials: tuple[Trial, ...]
    rejected: tuple[Rejection, ...] = ()

    def __len__(self) -> int:
        return len(self.trials)

    def __iter__(self) -> Iterator[Trial]:
        return iter(self.trials)

    @property
    def profile_ids(self) -> tuple[str, ...]:
        """Profile ids of the manifest, in first-seen order (profiles whose trials were all rejected too)."""
        return tuple(dict.fromkeys(self.manifest["profile_id"].tolist()))

    def by_profile(self, profile_id: str) -> tuple[Trial, ...]:
        """The usable trials of one profile."""
        return tuple(t for t in self.trials if t.profile_id == profile_id)

    def trial(self, trial_id: str) -> Trial:
        for t in self.trials:
            if t.trial_id == trial_id:
                return t
        raise KeyError(trial_id)

    @property
    def synthetic(self) -> bool:
        """True when the manifest's notes say the data is synthetic."""
        notes = self.manifest["notes"] if "notes" in self.manifest else pd.Series([], dtype=str)
        return bool(notes.str.lower().str.contains("synthetic").any())

    def summary(self) -> pd.DataFrame:
        """One row per usable trial: ids, kind, frames, duration [s], interpolated frames, flags."""
        return pd.DataFrame({
            "trial_id": [t.trial_id for t in self.trials],
            "profile_id": [t.profile_id for t in self.trials],
            "profile_kind": [t.profile.kind for t in self.trials],
            "n_frames": [t.n_frames for t in self.trials],
            "duration_s": [float(t.t_s[-1] - t.t_s[0]) for t in self.trials],
            "n_interpolated": [t.n_interpolated for t in self.trials],
            "flags": ["; ".join(t.flags) for t in self.trials],
        })


# ============================================================================ table reading
class _Where:
    """Locations in one table, for messages: ``line L`` (CSV, header = line 1) or ``row R`` (Parquet)."""

    def __init__(self, name: str, csv_like: bool):
        self.name, self.csv_like = name, csv_like

    def at(self, i: int) -> str:
        """Data row ``i`` (0-based)."""
        return f"line {i + 2}" if self.csv_like else f"row {i + 1}"

    def span(self, i: int, j: int) -> str:
        return f"lines {i + 2}-{j + 2}" if self.csv_like else f"rows {i + 1}-{j + 1}"

    def error(self, msg: str, i: Optional[int] = None, column: Optional[str] = None) -> DatasetError:
        loc = []
        if i is not None:
            loc.append(self.at(i))
        if column is not None:
            loc.append(f"column {column}")
        where = (", ".join(loc) + ": ") if loc else ""
        return DatasetError(_one_line(f"{self.name}: {where}{msg}"))


def _one_line(text: str) -> str:
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


def _table_kind(path: Path) -> str:
    name = path.name.lower()
    for suffix in (".csv.gz", ".csv", ".parquet"):
        if name.endswith(suffix):
            return suffix
    return ""


def _select_columns(header: Sequence[str], where: _Where) -> tuple[str, list[str]]:
    """Check the header; return the source kind and the columns to read, in canonical order."""
    names = [str(h).strip() for h in header]
    if not any(names):
        raise where.error("no header (an empty first line)")
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if n in seen and n:
            raise where.error(f"column {n!r} appears twice (positions {seen[n] + 1} and {k + 1})")
        seen[n] = k
    for n in names:
        m = _NAME_UNIT.match(n)
        if not m:
            continue
        q = m.group("q")
        unit = m.group("u1") if m.group("u1") is not None else m.group("u2")
        want = _QUANTITIES[q]
        if unit is None:
            raise where.error(f"column {n!r} has no unit (the format wants {q}_{want})")
        if unit.strip() != want:
            raise where.error(f"column {n!r}: unknown unit {unit.strip()!r} (the format wants {q}_{want})")
        if n != f"{q}_{want}":
            raise where.error(f"column {n!r}: write it as {q}_{want}")
    present = set(names)
    if TIME_COLUMN not in present:
        raise where.error(f"missing column {TIME_COLUMN!r} (camera time in seconds)")
    have = [c for c in MARKER_COLUMNS if c in present]
    if len(have) == len(MARKER_COLUMNS):
        return "markers", [TIME_COLUMN, *MARKER_COLUMNS]
    if THETA_COLUMN in present:
        return "theta", [TIME_COLUMN, THETA_COLUMN]
    missing = [c for c in MARKER_COLUMNS if c not in present]
    raise where.error(f"missing column(s) {', '.join(repr(c) for c in missing)} "
                      f"(expected the six marker columns {', '.join(MARKER_COLUMNS)}, or {THETA_COLUMN})")


def _first_bad_cell(raw: pd.Series) -> tuple[int, str]:
    """Index and text of the first cell of ``raw`` that is neither empty nor a number."""
    text = raw.astype(str).str.strip()
    num = pd.to_numeric(text.where(text != "", None), errors="coerce")
    bad = num.isna().to_numpy() & (text != "").to_numpy() & ~raw.isna().to_numpy()
    # pandas' own missing-value words (nan, NA, NULL...) count as empty
    na_words = {"nan", "na", "n/a", "null", "none", "-nan", "#n/a", "<na>", "-na", "#na", "1.#ind", "1.#qnan", "-1.#ind",
                "-1.#qnan", "#n/a n/a"}
    bad &= ~text.str.lower().isin(na_words).to_numpy()
    idx = np.flatnonzero(bad)
    if idx.size:
        return int(idx[0]), str(raw.iloc[idx[0]])
    return -1, ""


def _numeric(df: pd.DataFrame, where: _Where) -> pd.DataFrame:
    """All columns as float64; a non-numeric cell is an error naming its line and column."""
    out = {}
    for c in df.columns:
        col = df[c]
        if col.dtype.kind == "f":
            out[c] = col.to_numpy(dtype=np.float64)
            continue
        if col.dtype.kind in "iu":
            out[c] = col.to_numpy(dtype=np.float64)
            continue
        i, text = _first_bad_cell(col)
        if i >= 0:
            if i == 0 and where.csv_like and text.strip().lower() in {"s", "mm", "rad", "ms", "m", "px", "deg"}:
                raise where.error(f"looks like a units row ({text!r}); units belong in the column names "
                                  f"({TIME_COLUMN}, arm_x_mm)", i)
            raise where.error(f"not a number: {text[:40]!r}", i, c)
        s = col.astype(str).str.strip()
        out[c] = pd.to_numeric(s.where(s != "", None), errors="coerce").to_numpy(dtype=np.float64)
    return pd.DataFrame(out, columns=list(df.columns))


def _decompress(data: bytes, where: _Where) -> bytes:
    try:
        return gzip.decompress(data)
    except (OSError, EOFError, zlib.error) as exc:
        raise where.error(f"not a valid gzip file ({_one_line(exc)})") from None


def read_table(path: Union[str, Path], name: Optional[str] = None) -> tuple[pd.DataFrame, str]:
    """Read one trial table (``.csv``, ``.csv.gz`` or ``.parquet``) without validating its content.

    Parameters
    ----------
    path
        The table.
    name
        How messages name the file (default: ``path`` as given).

    Returns
    -------
    frame : pandas.DataFrame
        ``t_s`` and the six marker columns (or ``t_s`` and ``theta_rad``), float64, NaN where a
        cell was empty; other columns of the file are ignored. Shape ``(N, 7)`` or ``(N, 2)``.
    source : str
        ``"markers"`` or ``"theta"``.

    Raises
    ------
    DatasetError
        Unreadable or empty file, bad gzip, malformed CSV, missing columns, unknown units,
        duplicated columns or a non-numeric cell (one line, naming the file, line and column).
    """
    path = Path(path)
    name = name or str(path)
    kind = _table_kind(path)
    where = _Where(name, kind != ".parquet")
    if not kind:
        raise where.error(f"unknown table format {path.suffix!r} (expected {', '.join(TABLE_SUFFIXES)})")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise where.error("file not found") from None
    except OSError as exc:
        raise where.error(f"cannot read ({exc.strerror or exc})") from None
    if kind == ".parquet":
        return _read_parquet(data, where)
    if kind == ".csv.gz":
        data = _decompress(data, where)
    if not data.strip():
        raise where.error("empty file")
    try:
        text_head = data[: data.find(b"\n") if b"\n" in data else len(data)].decode("utf-8-sig")
    except UnicodeDecodeError:
        raise where.error("not UTF-8 text") from None
    try:
        header = next(csv.reader([text_head]))
    except (csv.Error, StopIteration):
        raise where.error("cannot read the header line") from None
    source, cols = _select_columns(header, where)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            df = pd.read_csv(io.BytesIO(data), skip_blank_lines=False, encoding="utf-8-sig", encoding_errors="strict",
                             engine="c", low_memory=False, index_col=False)
    except UnicodeDecodeError:
        raise where.error("not UTF-8 text") from None
    except Exception as exc:  # noqa: BLE001 - pandas' parser errors are many types; all mean a malformed file
        raise where.error(f"malformed CSV ({_one_line(exc)[:200]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(set(df.columns)) != len(df.columns) or not set(cols) <= set(df.columns):
        raise where.error("malformed header")
    df = df[cols]
    if len(df) == 0:
        raise where.error("no data rows (only a header)")
    return _numeric(df, where), source


def _read_parquet(data: bytes, where: _Where) -> tuple[pd.DataFrame, str]:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise where.error("reading .parquet needs pyarrow (pip install pyarrow)") from None
    if not data:
        raise where.error("empty file")
    try:
        df = pd.read_parquet(io.BytesIO(data))
    except Exception as exc:  # noqa: BLE001 - any pyarrow failure means an unreadable file
        raise where.error(f"not a readable Parquet file ({_one_line(exc)[:200]})") from None
    source, cols = _select_columns([str(c) for c in df.columns], where)
    df.columns = [str(c).strip() for c in df.columns]
    df = df[cols]
    if len(df) == 0:
        raise where.error("no data rows")
    return _numeric(df.reset_index(drop=True), where), source


# ============================================================================ validation
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges of the True runs of a boolean array."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _check_time(t: np.ndarray, fps: float, limits: Limits, where: _Where) -> None:
    miss = ~np.isfinite(t)
    if miss.any():
        i = int(np.flatnonzero(miss)[0])
        raise where.error("t_s is missing" if np.isnan(t[i]) else f"t_s is not finite ({float(t[i])!r})", i, TIME_COLUMN)
    if len(t) < 2:
        return
    with np.errstate(over="ignore", invalid="ignore"):
        dt = np.diff(t)
    dup = dt == 0
    if dup.any():
        i = int(np.flatnonzero(dup)[0]) + 1
        raise where.error(f"duplicated time t_s = {float(t[i])!r} (same as {where.at(i - 1)})", i, TIME_COLUMN)
    back = ~(dt > 0)
    if back.any():
        i = int(np.flatnonzero(back)[0]) + 1
        raise where.error(f"time is not increasing (t_s = {float(t[i])!r} after {float(t[i - 1])!r})", i, TIME_COLUMN)
    step = 1.0 / fps
    med = float(np.median(dt))
    if abs(med / step - 1.0) > limits.fps_rtol:
        raise where.error(f"time step {med:.6g} s means {1.0 / med:.6g} fps, but the manifest says fps = {fps:g}",
                          column=TIME_COLUMN)
    off = np.abs(dt / step - 1.0) > limits.fps_rtol
    if off.any():
        i = int(np.flatnonzero(off)[0]) + 1
        raise where.error(f"time step {dt[i - 1]:.6g} s is not one frame (1/{fps:g} s = {step:.6g} s)", i, TIME_COLUMN)


def _validate(df: pd.DataFrame, source: str, fps: float, limits: Limits, where: _Where) -> tuple[pd.DataFrame, list[str]]:
    """Check a table read by :func:`read_table`; fill short gaps; return the clean frame and flags."""
    n = len(df)
    t = df[TIME_COLUMN].to_numpy()
    _check_time(t, fps, limits, where)
    if source == "markers":
        groups = {m: [f"{m}_x_mm", f"{m}_y_mm"] for m in MARKERS}
    else:
        groups = {"theta": [THETA_COLUMN]}
    values = {c: df[c].to_numpy(copy=True) for cols in groups.values() for c in cols}
    for c, v in values.items():
        bad = np.isinf(v)
        if bad.any():
            raise where.error(f"value is not finite ({float(v[np.flatnonzero(bad)[0]])!r})", int(np.flatnonzero(bad)[0]), c)
    flags: list[str] = []
    missing = {g: np.isnan(np.stack([values[c] for c in cols])).any(axis=0) for g, cols in groups.items()}
    label = {g: (f"the {g} marker" if source == "markers" else THETA_COLUMN) for g in groups}
    for g, miss in missing.items():
        k = int(miss.sum())
        if k > limits.max_missing_fraction * n or k == n:
            raise where.error(f"too many missing frames: {label[g]} is missing in {k} of {n} frames "
                              f"({100.0 * k / n:.1f} %, limit {100.0 * limits.max_missing_fraction:g} %)")
    # interior gaps and jumps
    for g, miss in missing.items():
        runs = _runs(miss)
        for a, b in runs:
            if a == 0 or b == n - 1:
                continue
            if b - a + 1 > limits.max_gap_frames:
                raise where.error(f"gap of {b - a + 1} frames ({1e3 * (b - a + 1) / fps:.3g} ms) in {label[g]} "
                                  f"at {where.span(a, b)} (limit {limits.max_gap_frames} frames)")
        ok = np.flatnonzero(~miss)
        if ok.size < 2:
            continue
        frames = np.diff(ok)
        if source == "markers":
            x, y = values[groups[g][0]][ok], values[groups[g][1]][ok]
            with np.errstate(over="ignore", invalid="ignore"):
                step = np.hypot(np.diff(x), np.diff(y)) / frames
            lim, unit = limits.max_jump_mm, "mm"
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                step = np.abs(np.diff(values[THETA_COLUMN][ok])) / frames
            lim, unit = limits.max_jump_rad, "rad"
        jump = ~(step <= lim)
        if jump.any():
            j = int(np.flatnonzero(jump)[0])
            i = int(ok[j + 1])
            per = f" per frame over {int(frames[j])} frames" if frames[j] > 1 else " in one frame"
            raise where.error(f"{label[g]} jumps {step[j] * frames[j]:.4g} {unit}{per} "
                              f"(limit {lim:g} {unit} per frame; a tracking swap?)", i)
    # trim the ends where the leg's track is missing
    leg = "arm" if source == "markers" else "theta"
    ok_leg = np.flatnonzero(~missing[leg])
    i0, i1 = int(ok_leg[0]), int(ok_leg[-1])
    if i0 > 0:
        flags.append(f"trimmed {i0} leading frame{'s' if i0 > 1 else ''} ({label[leg]} not tracked)")
    if i1 < n - 1:
        flags.append(f"trimmed {n - 1 - i1} trailing frame{'s' if n - 1 - i1 > 1 else ''} ({label[leg]} not tracked)")
    keep = slice(i0, i1 + 1)
    t = t[keep]
    m = len(t)
    if m < limits.min_frames:
        raise where.error(f"only {m} usable frames (at least {limits.min_frames} needed)")
    interp = np.zeros(m, dtype=bool)
    n_gaps = 0
    out = {TIME_COLUMN: t}
    for g, cols in groups.items():
        miss = missing[g][keep]
        if miss.any():
            interp |= miss
            n_gaps += sum(1 for a, b in _runs(miss) if a > 0 and b < m - 1)
            ok = np.flatnonzero(~miss)
            for c in cols:
                v = values[c][keep]
                if ok.size >= 2:
                    from scipy.interpolate import PchipInterpolator

                    filled = PchipInterpolator(t[ok], v[ok], extrapolate=False)(t)
                else:
                    filled = np.full(m, v[ok[0]])
                # the femur's markers do not move: ends are held at the nearest tracked value
                filled = np.where(np.isnan(filled) & (np.arange(m) < ok[0]), v[ok[0]], filled)
                filled = np.where(np.isnan(filled) & (np.arange(m) > ok[-1]), v[ok[-1]], filled)
                out[c] = np.where(miss, filled, v)
        else:
            for c in cols:
                out[c] = values[c][keep]
    if interp.any():
        flags.append(f"interpolated {int(interp.sum())} frame{'s' if interp.sum() > 1 else ''} "
                     f"in {n_gaps} gap{'s' if n_gaps != 1 else ''}")
    frame = pd.DataFrame(out)
    frame["interpolated"] = interp
    return frame, flags


# ============================================================================ manifest
def read_manifest(root: Union[str, Path]) -> pd.DataFrame:
    """The manifest of dataset ``root`` as text cells (stripped), with its required columns checked.

    Raises
    ------
    DatasetError
        No or unreadable ``manifest.csv``, missing columns, or no rows.
    """
    root = Path(root)
    path = root / MANIFEST
    name = str(path)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a dataset folder (no such directory)")
    if not path.is_file():
        raise DatasetError(f"{name}: not found (a dataset folder holds manifest.csv and the trial tables)")
    try:
        raw = path.read_bytes()
        if not raw.strip():
            raise DatasetError(f"{name}: empty file")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            man = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, skip_blank_lines=True,
                              encoding="utf-8-sig")
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(f"{name}: malformed CSV ({_one_line(exc)[:200]})") from None
    man.columns = [str(c).strip() for c in man.columns]
    missing = [c for c in MANIFEST_COLUMNS if c not in man.columns]
    if missing:
        raise DatasetError(f"{name}: missing column(s) {', '.join(repr(c) for c in missing)} "
                           f"(expected {', '.join(MANIFEST_COLUMNS)}[, notes])")
    if len(man) == 0:
        raise DatasetError(f"{name}: no trials listed")
    man = man.apply(lambda s: s.str.strip())
    if "notes" not in man.columns:
        man["notes"] = ""
    man.attrs["name"] = name
    return man


def _manifest_number(cell: str, col: str, where: str, positive: bool = False) -> float:
    if cell == "":
        raise DatasetError(f"{where}: {col} is empty")
    try:
        v = float(cell)
    except ValueError:
        raise DatasetError(f"{where}: {col} is not a number ({cell[:40]!r})") from None
    if not math.isfinite(v):
        raise DatasetError(f"{where}: {col} is not finite ({cell!r})")
    if positive and v <= 0:
        raise DatasetError(f"{where}: {col} must be > 0, got {cell}")
    return v


def _parse_row(row: pd.Series, line: int, name: str) -> tuple[str, str, str, float, ProfileSpec, str]:
    where = f"{name}: line {line}"
    trial_id, profile_id, file = row["trial_id"], row["profile_id"], row["file"]
    for col, v in (("trial_id", trial_id), ("profile_id", profile_id), ("file", file)):
        if not v:
            raise DatasetError(f"{where}: {col} is empty")
    fps = _manifest_number(row["fps"], "fps", where, positive=True)
    kind = row["profile_kind"]
    if kind not in PROFILE_KINDS:
        raise DatasetError(f"{where}: unknown profile_kind {kind[:40]!r} (expected poly or knots)")
    if kind == "poly":
        spec = ProfileSpec("poly", f0_N=_manifest_number(row["f0_N"], "f0_N", where),
                           t_d_s=_manifest_number(row["t_d_s"], "t_d_s", where, positive=True),
                           n=_manifest_number(row["n"], "n", where, positive=True))
    else:
        dt = _manifest_number(row["knot_dt_s"], "knot_dt_s", where, positive=True)
        cells = row["knots_N"].split(";") if row["knots_N"] else []
        if not cells:
            raise DatasetError(f"{where}: knots_N is empty (knot forces in N joined by ';')")
        vals = tuple(_manifest_number(c.strip(), f"knots_N value {k + 1}", where) for k, c in enumerate(cells))
        spec = ProfileSpec("knots", knot_dt_s=dt, knots_N=vals)
    return trial_id, profile_id, file, fps, spec, row.get("notes", "")


# ============================================================================ loading
def load_trial(path: Union[str, Path], fps: float, *, trial_id: Optional[str] = None, profile_id: str = "",
               profile: Optional[ProfileSpec] = None, limits: Limits = Limits(), name: Optional[str] = None,
               notes: str = "") -> Trial:
    """Read and validate one trial table.

    Parameters
    ----------
    path
        ``.csv``, ``.csv.gz`` or ``.parquet`` table.
    fps
        Camera frame rate [1/s] (the manifest's ``fps``); every time step must be one frame.
    trial_id, profile_id, profile
        Identifiers and command (from the manifest); ``trial_id`` defaults to the file name.
    limits
        Validation limits.
    name
        How messages name the file (default ``path``).

    Returns
    -------
    Trial

    Raises
    ------
    DatasetError
        Any format violation (see the module notes), one line naming the file and line/row.
    """
    path = Path(path)
    name = name or str(path)
    df, source = read_table(path, name)
    frame, flags = _validate(df, source, float(fps), limits, _Where(name, _table_kind(path) != ".parquet"))
    tid = trial_id if trial_id is not None else path.name.split(".")[0]
    return Trial(trial_id=tid, profile_id=profile_id, file=path, fps=float(fps),
                 profile=profile,
                 frames=frame, source=source, flags=tuple(flags), notes=notes)


def load_dataset(root: Union[str, Path], *, limits: Limits = Limits(), strict: bool = False,
                 profile_id: Optional[str] = None, progress: bool = False) -> Dataset:
    """Load every trial of a dataset folder, skipping (with a warning) the ones that cannot be trusted.

    Parameters
    ----------
    root
        Folder with ``manifest.csv``.
    limits
        Validation limits of the trial tables.
    strict
        Raise the first trial's problem instead of skipping the trial.
    profile_id
        Load only the trials of this profile (the manifest is still checked whole).
    progress
        Show a progress bar (tqdm, on stderr) over the trials.

    Returns
    -------
    Dataset
        Usable trials and :attr:`Dataset.rejected`; one :class:`DatasetWarning` is issued per
        rejected trial (``"<file>: skipped: <why>"``).

    Raises
    ------
    DatasetError
        The dataset itself is unusable (no folder, no or malformed manifest, missing manifest
        columns), or any trial problem when ``strict``.
    """
    root = Path(root)
    man = read_manifest(root)
    mname = man.attrs["name"]
    trials: list[Trial] = []
    rejected: list[Rejection] = []
    seen_ids: dict[str, int] = {}
    profile_first: dict[str, tuple[ProfileSpec, int]] = {}
    rows = list(man.iterrows())
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc="loading trials", unit="trial", leave=False, disable=None)
    for idx, row in rows:
        line = int(idx) + 2
        tid = row["trial_id"] or f"<line {line}>"
        fname = str(root / row["file"]) if row["file"] else f"{mname}: line {line}"
        try:
            trial_id, pid, file, fps, spec, notes = _parse_row(row, line, mname)
            if profile_id is not None and pid != profile_id:
                continue
            if trial_id in seen_ids:
                raise DatasetError(f"{mname}: line {line}: duplicated trial_id {trial_id!r} (first on line {seen_ids[trial_id]})")
            seen_ids[trial_id] = line
            if pid in profile_first and profile_first[pid][0] != spec:
                raise DatasetError(f"{mname}: line {line}: profile {pid!r} has a different command than on "
                                   f"line {profile_first[pid][1]}")
            profile_first.setdefault(pid, (spec, line))
            path = root / file
            trials.append(load_trial(path, fps, trial_id=trial_id, profile_id=pid, profile=spec, limits=limits,
                                     name=fname, notes=notes))
        except DatasetError as exc:
            if strict:
                raise
            msg = str(exc)
            reason = msg[len(fname) + 2:] if msg.startswith(fname + ": ") else msg
            rej = Rejection(trial_id=tid, file=fname, reason=reason)
            rejected.append(rej)
            warnings.warn(str(rej), DatasetWarning, stacklevel=2)
    return Dataset(root=root, manifest=man, trials=tuple(trials), rejected=tuple(rejected))
