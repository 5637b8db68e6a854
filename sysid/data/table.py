"""Reading one trial table (``.csv``, ``.csv.gz`` or ``.parquet``) into numbers, without judging its content.

:func:`read_table` checks what a table must have before its values can be looked at: a header
with the format's columns (:mod:`sysid.data.format`) and units (``arm_x_px`` or ``t_ms`` are
unknown units), no column twice, every row as many fields as the header (a row cut short is a
damaged file; a missing value is an empty field) and a number or an empty cell (NaN) everywhere.
:class:`Where` names locations in a table for the messages: ``line L`` in a CSV (the header is
line 1), ``row R`` in a Parquet file (counted from 1 over the data rows).

The file is read through :mod:`sysid._io`: only a regular file (a FIFO or a device is refused
without blocking), at most :data:`~sysid._io.MAX_TABLE_BYTES` on disk and, for ``.csv.gz``,
after decompression (a small "gzip bomb" is refused while it is being expanded).
"""

from __future__ import annotations

import csv
import io
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Optional, Union

import numpy as np
import pandas as pd

from sysid._io import MAX_TABLE_BYTES, gunzip_bounded, read_bytes
from sysid.data.format import (MARKER_COLUMNS, MARKERS, TABLE_SUFFIXES, THETA_COLUMN, TIME_COLUMN, DatasetError,
                               one_line)

__all__ = ["read_table", "table_kind", "Where"]

# quantity -> expected unit, for the unit check of column names
_QUANTITIES = {"t": "s", "theta": "rad", **{f"{m}_{c}": "mm" for m in MARKERS for c in ("x", "y")}}
_NAME_UNIT = re.compile(r"^(?P<q>t|theta|(?:pivot|base|arm)_[xy])(?:_(?P<u1>[^\s_]+)|\s*[\[(](?P<u2>[^\])]*)[\])])?$")


class Where:
    """Locations in one table, for messages: ``line L`` (CSV, header = line 1) or ``row R`` (Parquet)."""

    def __init__(self, name: str, csv_like: bool, fps_source: str = "the manifest"):
        #: how messages name where the frame rate came from (the manifest's line and trial id, when known)
        self.name, self.csv_like, self.fps_source = name, csv_like, fps_source

    def at(self, i: int) -> str:
        """Data row ``i`` (0-based)."""
        return f"line {i + 2}" if self.csv_like else f"row {i + 1}"

    def span(self, i: int, j: int) -> str:
        """Data rows ``i`` to ``j`` (0-based, inclusive)."""
        return f"lines {i + 2}-{j + 2}" if self.csv_like else f"rows {i + 1}-{j + 1}"

    def error(self, msg: str, i: Optional[int] = None, column: Optional[str] = None) -> DatasetError:
        """A one-line :class:`DatasetError` naming the table, the data row ``i`` and the column."""
        loc = []
        if i is not None:
            loc.append(self.at(i))
        if column is not None:
            loc.append(f"column {column}")
        where = (", ".join(loc) + ": ") if loc else ""
        return DatasetError(one_line(f"{self.name}: {where}{msg}"))


def table_kind(path: Path) -> str:
    """The table format of ``path`` by its name: ``".csv.gz"``, ``".csv"``, ``".parquet"``, or ``""``."""
    name = path.name.lower()
    for suffix in (".csv.gz", ".csv", ".parquet"):
        if name.endswith(suffix):
            return suffix
    return ""


def _select_columns(header: Sequence[str], where: Where) -> tuple[str, list[str]]:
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


def _numeric(df: pd.DataFrame, where: Where) -> pd.DataFrame:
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
        Missing, unreadable or empty file, not a regular file (FIFO, device), larger than
        :data:`~sysid._io.MAX_TABLE_BYTES` (for gzip: once decompressed), bad gzip, malformed CSV,
        missing columns, unknown units, duplicated columns, a row with fewer fields than the
        header (cut short or truncated) or a non-numeric cell (one line, naming the file, line and
        column).
    """
    path = Path(path)
    name = name or str(path)
    kind = table_kind(path)
    where = Where(name, kind != ".parquet")
    if not kind:
        raise where.error(f"unknown table format {path.suffix!r} (expected {', '.join(TABLE_SUFFIXES)})")
    if not path.exists() and not path.is_symlink():
        raise where.error("file not found")
    try:
        data = read_bytes(path, "trial table", max_bytes=MAX_TABLE_BYTES, error=DatasetError)
    except DatasetError as exc:   # _io names the path as given; the messages name the file as `name`
        msg = str(exc)
        raise DatasetError(one_line(name + msg[len(str(path)):] if msg.startswith(str(path)) else msg)) from None
    if kind == ".parquet":
        return _read_parquet(data, where)
    if kind == ".csv.gz":
        data = gunzip_bounded(data, name, max_bytes=MAX_TABLE_BYTES, error=DatasetError)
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
        raise where.error(f"malformed CSV ({one_line(exc)[:200]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(set(df.columns)) != len(df.columns) or not set(cols) <= set(df.columns):
        raise where.error("malformed header")
    df = df[cols]
    if len(df) == 0:
        raise where.error("no data rows (only a header)")
    _check_row_lengths(data, len(header), where)
    return _numeric(df, where), source


def _check_row_lengths(data: bytes, n_fields: int, where: Where) -> None:
    """Refuse a data row with fewer fields than the header (a cut or ragged row), naming its line.

    A missing value is an empty field of a complete row (``0.001,,,1.2,...``); a row that stops
    early is a damaged file, not tracking loss. Empty or blank lines are left as they are read.
    The last line of a file that does not end in a line break is reported as the file ending
    mid-row.
    """
    text = data.decode("utf-8-sig")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        next(reader)                                  # the header
        for row in reader:
            k = len(row)
            if k >= n_fields or k == 0 or (k == 1 and not row[0].strip()):
                continue
            line = reader.line_num
            if not text.endswith(("\n", "\r")) and next(reader, None) is None:   # the last line, unterminated
                raise DatasetError(one_line(f"{where.name}: line {line}: the file ends mid-row "
                                            f"(truncated: {k} of {n_fields} fields)"))
            raise DatasetError(one_line(f"{where.name}: line {line}: {k} of {n_fields} fields (a row cut short; "
                                        f"a missing value is an empty field)"))
    except csv.Error as exc:
        raise where.error(f"malformed CSV ({one_line(exc)[:200]})") from None


def _read_parquet(data: bytes, where: Where) -> tuple[pd.DataFrame, str]:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise where.error("reading .parquet needs pyarrow (pip install pyarrow)") from None
    if not data:
        raise where.error("empty file")
    try:
        df = pd.read_parquet(io.BytesIO(data))
    except Exception as exc:  # noqa: BLE001 - any pyarrow failure means an unreadable file
        raise where.error(f"not a readable Parquet file ({one_line(exc)[:200]})") from None
    source, cols = _select_columns([str(c) for c in df.columns], where)
    df.columns = [str(c).strip() for c in df.columns]
    df = df[cols]
    if len(df) == 0:
        raise where.error("no data rows")
    return _numeric(df.reset_index(drop=True), where), source
