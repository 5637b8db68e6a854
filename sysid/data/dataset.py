"""Camera-tracking datasets: the typed :class:`Trial` and :class:`Dataset`, and their validating loaders.

:func:`load_dataset` reads a dataset folder (the format: :mod:`sysid.data.format`) and validates
everything. Problems of the dataset as a whole (no manifest, missing manifest columns, a ``file``
entry that is absolute, leaves the dataset folder or lists one table under two trial ids) raise
:class:`~sysid.data.format.DatasetError`; a trial that cannot be trusted is skipped with a
:class:`DatasetWarning` naming its file and why, and listed in :attr:`Dataset.rejected`, never
dropped silently. :func:`load_trial` reads one table (:mod:`sysid.data.table`) and validates it
(:mod:`sysid.data.validation`), raising instead. Every message is one line that names the file
and the line (CSV; the header is line 1) or the row (Parquet, counted from 1 over the data rows)
and the column.
"""

from __future__ import annotations

import dataclasses

import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np
import pandas as pd

from sysid.data.format import (TIME_COLUMN, DatasetError, ProfileSpec, one_line, parse_manifest_row, parse_trigger,
                               read_manifest)
from sysid.data.orientation import check_orientation
from sysid.data.table import Where, read_table, table_kind
from sysid.data.validation import Limits, validate_table

__all__ = ["DatasetWarning", "Trial", "Rejection", "Dataset", "load_dataset", "load_trial"]


class DatasetWarning(UserWarning):
    """A trial was skipped by :func:`load_dataset` (the message names the file and why)."""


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
    t_trigger_s, t_trigger_sd_s : float or None
        The command start in camera time [s] and its uncertainty [s] when the manifest synchronises
        the trigger (``t_trigger_s`` column; :func:`sysid.data.format.parse_trigger`), else ``None``.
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
    t_trigger_s: Optional[float] = None
    t_trigger_sd_s: Optional[float] = None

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
    sources : tuple
        Where the trials came from, one :class:`sysid.data.sources.DatasetSource` per folder
        (:func:`sysid.data.sources.load_datasets` fills it; empty from :func:`load_dataset`).
    """

    root: Path
    manifest: pd.DataFrame
    trials: tuple[Trial, ...]
    rejected: tuple[Rejection, ...] = ()
    sources: tuple = ()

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


def load_trial(path: Union[str, Path], fps: float, *, trial_id: Optional[str] = None, profile_id: str = "",
               profile: Optional[ProfileSpec] = None, limits: Limits = Limits(), name: Optional[str] = None,
               notes: str = "", fps_source: str = "the manifest") -> Trial:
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
    fps_source
        How a frame-rate mismatch names where ``fps`` came from (:func:`load_dataset`: the
        manifest's line and the trial id).

    Returns
    -------
    Trial

    Raises
    ------
    DatasetError
        Any format violation (see the module notes), one line naming the file and line/row, or a
        recording the wrong way round (mirrored, base/arm markers swapped, metres labelled
        millimetres: :func:`sysid.data.orientation.check_orientation`).
    """
    path = Path(path)
    name = name or str(path)
    df, source = read_table(path, name)
    where = Where(name, table_kind(path) != ".parquet", fps_source)
    frame, flags = validate_table(df, source, float(fps), limits, where)
    wrong_way = check_orientation(frame)
    if wrong_way is not None:
        raise DatasetError(f"{name}: {wrong_way}")
    tid = trial_id if trial_id is not None else path.name.split(".")[0]
    return Trial(trial_id=tid, profile_id=profile_id, file=path, fps=float(fps),
                 profile=profile,
                 frames=frame, source=source, flags=tuple(flags), notes=notes)


def _check_manifest_files(root: Path, man: pd.DataFrame, mname: str) -> None:
    """Refuse a manifest whose ``file`` cells leave the dataset folder or name one table twice.

    Every row is checked, before any table is read: an absolute path, a path that leaves
    ``root`` (``../x``, or a symbolic link inside the folder that points out of it) and a table
    listed under two trial ids (after resolving ``.``, ``..`` and links) raise a one-line
    :class:`DatasetError` naming the manifest, the line and the entry. Empty cells are left to
    :func:`~sysid.data.format.parse_manifest_row`.
    """
    base = root.resolve()
    first: dict[Path, int] = {}
    for idx, cell in man["file"].items():
        if not cell:
            continue
        line = int(idx) + 2
        where = f"{mname}: line {line}: file {cell[:200]!r}"
        if Path(cell).is_absolute() or re.match(r"^[A-Za-z]:[\\/]", cell) or cell.startswith("\\"):
            raise DatasetError(f"{where} is an absolute path (trial files are named relative to the dataset folder)")
        try:
            resolved = (base / cell).resolve()
        except (OSError, RuntimeError, ValueError) as exc:
            raise DatasetError(f"{where} cannot be resolved ({one_line(exc)})") from None
        if resolved != base and base not in resolved.parents:
            raise DatasetError(f"{where} is outside the dataset folder {str(root)!r}")
        if resolved in first:
            raise DatasetError(f"{where} is listed twice (first on line {first[resolved]}); one recording is one trial")
        first[resolved] = line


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
        columns, a ``file`` entry that is absolute, leaves the folder or repeats another row's
        table), or any trial problem when ``strict``.
    """
    root = Path(root)
    man = read_manifest(root)
    mname = man.attrs["name"]
    _check_manifest_files(root, man, mname)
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
            trial_id, pid, file, fps, spec, notes = parse_manifest_row(row, line, mname)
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
            t_trig, t_trig_sd = parse_trigger(row, fps, f"{mname}: line {line}")
            trial = load_trial(path, fps, trial_id=trial_id, profile_id=pid, profile=spec, limits=limits,
                               name=fname, notes=notes, fps_source=f"{mname} line {line} (trial {trial_id!r})")
            if t_trig is not None:
                t0, t1 = float(trial.t_s[0]), float(trial.t_s[-1])
                if not t0 - 1.0 <= t_trig <= t1:
                    raise DatasetError(f"{mname}: line {line}: t_trigger_s = {t_trig:g} s lies outside the recording "
                                       f"({t0:g}-{t1:g} s, camera time)")
                trial = dataclasses.replace(trial, t_trigger_s=t_trig, t_trigger_sd_s=t_trig_sd)
            trials.append(trial)
        except DatasetError as exc:
            if strict:
                raise
            msg = str(exc)
            reason = msg[len(fname) + 2:] if msg.startswith(fname + ": ") else msg
            rej = Rejection(trial_id=tid, file=fname, reason=reason)
            rejected.append(rej)
            warnings.warn(str(rej), DatasetWarning, stacklevel=2)
    return Dataset(root=root, manifest=man, trials=tuple(trials), rejected=tuple(rejected))
