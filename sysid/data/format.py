"""The dataset format: its file and column names, its error, the manifest and the command it records.

The format is fixed by ``datasets/README.md``. A dataset is a folder with

* ``manifest.csv`` (:data:`MANIFEST`): one row per trial, columns ``trial_id, profile_id, file,
  fps, profile_kind`` (``poly`` or ``knots``), ``f0_N, t_d_s, n`` (poly), ``knot_dt_s,
  knots_N`` (knots, values joined by ``;``) and an optional ``notes``
  (:data:`MANIFEST_COLUMNS`);
* one table per trial (``.csv``, ``.csv.gz`` or ``.parquet``, :data:`TABLE_SUFFIXES`) with the
  camera time ``t_s`` [s] and the tracked markers ``pivot_x_mm, pivot_y_mm, base_x_mm,
  base_y_mm, arm_x_mm, arm_y_mm`` [mm] in the image plane (:data:`MARKER_COLUMNS`), or instead
  of the markers an already-computed ``theta_rad`` [rad]. Missing tracking is an empty cell
  (NaN). The tables are read by :mod:`sysid.data.table` and checked by
  :mod:`sysid.data.validation`.

:func:`read_manifest` reads the manifest as text cells and checks its columns;
:func:`parse_manifest_row` turns one row into its identifiers, frame rate and command
(:class:`ProfileSpec`). Every problem is a :class:`DatasetError`: one line that names the file
and the line (the header is line 1).
"""

from __future__ import annotations

import io
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import pandas as pd

from sysid._defaults import MAX_TRIALS
from sysid._errors import InputError
from sysid._io import read_bytes

__all__ = [
    "DatasetError",
    "ProfileSpec",
    "read_manifest",
    "parse_manifest_row",
    "one_line",
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "OPTIONAL_MANIFEST_COLUMNS",
    "TIME_COLUMN",
    "MARKERS",
    "MARKER_COLUMNS",
    "THETA_COLUMN",
    "TABLE_SUFFIXES",
    "PROFILE_KINDS",
    "MAX_TRIALS",
    "MAX_MANIFEST_BYTES",
]

MANIFEST = "manifest.csv"
#: Required manifest columns, in the file's order; ``notes`` may follow.
MANIFEST_COLUMNS = ("trial_id", "profile_id", "file", "fps", "profile_kind", "f0_N", "t_d_s", "n",
                    "knot_dt_s", "knots_N")
OPTIONAL_MANIFEST_COLUMNS = ("notes", "t_trigger_s", "t_trigger_sd_s")
PROFILE_KINDS = ("poly", "knots")
TIME_COLUMN = "t_s"
MARKERS = ("pivot", "base", "arm")
MARKER_COLUMNS = tuple(f"{m}_{c}_mm" for m in MARKERS for c in ("x", "y"))
THETA_COLUMN = "theta_rad"
TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet")
#: Most trials (data rows) a manifest may list: ``MAX_TRIALS`` of :mod:`sysid._defaults`, imported above.
#: Largest manifest file: room for :data:`MAX_TRIALS` rows of a few hundred bytes (a knots command).
MAX_MANIFEST_BYTES = 32 * 2**20


class DatasetError(InputError):
    """A dataset or trial table violates the format (one line naming the file, line/row and column)."""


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


def one_line(text: str) -> str:
    """``text`` on one line: line breaks and the white space around them become one space."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


def read_manifest(root: Union[str, Path]) -> pd.DataFrame:
    """The manifest of dataset ``root`` as text cells (stripped), with its required columns checked.

    Raises
    ------
    DatasetError
        No or unreadable ``manifest.csv`` (also: not a regular file, over
        :data:`MAX_MANIFEST_BYTES`), missing columns, no rows or more than :data:`MAX_TRIALS`.
    """
    root = Path(root)
    path = root / MANIFEST
    name = str(path)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a dataset folder (no such directory)")
    if not path.exists():
        raise DatasetError(f"{name}: not found (a dataset folder holds manifest.csv and the trial tables)")
    raw = read_bytes(path, "manifest", max_bytes=MAX_MANIFEST_BYTES, error=DatasetError)
    try:
        if not raw.strip():
            raise DatasetError(f"{name}: empty file")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            man = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, skip_blank_lines=True,
                              encoding="utf-8-sig")
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(f"{name}: malformed CSV ({one_line(exc)[:200]})") from None
    man.columns = [str(c).strip() for c in man.columns]
    missing = [c for c in MANIFEST_COLUMNS if c not in man.columns]
    if missing:
        raise DatasetError(f"{name}: missing column(s) {', '.join(repr(c) for c in missing)} "
                           f"(expected {', '.join(MANIFEST_COLUMNS)}[, notes])")
    if len(man) == 0:
        raise DatasetError(f"{name}: no trials listed")
    if len(man) > MAX_TRIALS:
        raise DatasetError(f"{name}: {len(man)} trials listed, more than the limit of {MAX_TRIALS} per manifest")
    man = man.apply(lambda s: s.str.strip())
    for col in OPTIONAL_MANIFEST_COLUMNS:
        if col not in man.columns:
            man[col] = ""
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


def parse_trigger(row: pd.Series, fps: float, where: str) -> tuple[Optional[float], Optional[float]]:
    """The optional trigger synchronisation of a manifest row: ``(t_trigger_s, t_trigger_sd_s)``.

    ``t_trigger_s`` is the command start in camera time [s] (an LED in view, or a trigger line to
    the camera); ``t_trigger_sd_s`` its standard uncertainty [s], default one frame (``1 / fps``).
    ``(None, None)`` when the row has no ``t_trigger_s``. A ``t_trigger_sd_s`` without a
    ``t_trigger_s``, a non-finite value or a non-positive uncertainty is a :class:`DatasetError`.
    """
    cell, sd_cell = row.get("t_trigger_s", ""), row.get("t_trigger_sd_s", "")
    if cell == "":
        if sd_cell != "":
            raise DatasetError(f"{where}: t_trigger_sd_s is given without t_trigger_s")
        return None, None
    t = _manifest_number(cell, "t_trigger_s", where)
    sd = _manifest_number(sd_cell, "t_trigger_sd_s", where, positive=True) if sd_cell != "" else 1.0 / fps
    return t, sd


def parse_manifest_row(row: pd.Series, line: int, name: str) -> tuple[str, str, str, float, ProfileSpec, str]:
    """One manifest row, checked: ``(trial_id, profile_id, file, fps, command, notes)``.

    Parameters
    ----------
    row : pandas.Series
        A row of :func:`read_manifest` (text cells).
    line : int
        Its line in the file (the header is line 1), for the messages.
    name : str
        How messages name the manifest.

    Raises
    ------
    DatasetError
        An empty identifier, a frame rate that is not a number > 0, an unknown profile kind, or a
        command cell that is empty or not a (positive, where needed) number.
    """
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
