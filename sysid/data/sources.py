"""Several dataset folders as one dataset: namespaced ids, each folder's own triggers and provenance.

A lab's data grows by folders: the first recordings, then the recordings of an exported table,
round after round (``learned.pipeline --dataset base --dataset recordings``). :func:`load_datasets`
loads each folder with :func:`sysid.data.dataset.load_dataset` and merges them into one
:class:`~sysid.data.dataset.Dataset`:

* **One folder** is loaded as it is: ids unchanged (a fit report's ``offsets_s`` of a one-folder
  run keep their keys).
* **Several folders**: every trial id and profile id becomes ``<folder name>/<id>`` (two folders
  that both number their trials from ``p01_t1`` never collide, and a profile of one folder never
  merges with a profile of the same name in another, whose command may differ). The folder name
  is the folder's last path component; two folders with the same name, or the same folder twice,
  are refused (:func:`dataset_roots`).
* Each trial keeps what its own folder's manifest says: its file (an absolute path), its ``notes``
  and its synchronised trigger (``t_trigger_s``, ``t_trigger_sd_s``); offsets a fit estimates are
  keyed by the namespaced trial id, so every folder's trials carry their own.
* :attr:`Dataset.sources` lists each folder's provenance (:class:`DatasetSource`): its name and
  path, whether it is synthetic (its manifest's ``notes`` say so), the first line of its
  ``README.md``, its counts, and, for recordings of an exported table, that its ``plan.csv``
  says which table target each profile is (:mod:`learned.orchestration.rounds`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional, Union

import pandas as pd

from sysid.data.dataset import Dataset, DatasetWarning, Rejection, load_dataset
from sysid.data.format import MANIFEST, DatasetError
from sysid.data.validation import Limits

__all__ = ["DatasetSource", "PLAN_FILE", "SEPARATOR", "dataset_roots", "folder_weight", "folder_weights", "load_datasets",
           "namespaced"]

#: Between a folder's name and an id in a merged dataset.
SEPARATOR = "/"
#: A recordings folder's record of which exported target each profile is (written by ``sysid.rig --plan``).
PLAN_FILE = "plan.csv"

PathLike = Union[str, Path]


@dataclass(frozen=True)
class DatasetSource:
    """Where part of a merged dataset came from.

    Attributes
    ----------
    name : str
        The namespace of its ids (the folder's name; ``""`` for a one-folder dataset).
    root : pathlib.Path
        The folder.
    synthetic : bool
        Its manifest's notes say ``synthetic`` (a virtual rig's recording).
    readme : str or None
        The first non-empty line of its ``README.md`` (``#`` stripped), None without one.
    n_trials, n_profiles, n_rejected : int
        Usable trials, profiles in its manifest, trials the loader skipped.
    n_synchronised : int
        Usable trials with a synchronised trigger (``t_trigger_s``).
    plan : bool
        The folder has a ``plan.csv``: it records an exported table's profiles.
    """

    name: str
    root: Path
    synthetic: bool
    readme: Optional[str]
    n_trials: int
    n_profiles: int
    n_rejected: int
    n_synchronised: int = 0
    plan: bool = False

    def to_dict(self) -> dict:
        """JSON-ready: every attribute, ``root`` as a string."""
        return {"name": self.name, "root": str(self.root), "synthetic": self.synthetic, "readme": self.readme,
                "n_trials": self.n_trials, "n_profiles": self.n_profiles, "n_rejected": self.n_rejected,
                "n_synchronised": self.n_synchronised, "plan": self.plan}


def namespaced(name: str, ident: str) -> str:
    """``<name>/<ident>`` (``ident`` itself when ``name`` is empty: a one-folder dataset)."""
    return f"{name}{SEPARATOR}{ident}" if name else ident


def folder_weights(weights) -> dict[str, float]:
    """``{folder name: weight}`` checked: each weight a number in (0, 1000]; ValueError ``"<folder>: ..."``."""
    out: dict[str, float] = {}
    for folder, w in dict(weights or {}).items():
        if not (isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and 0 < w <= 1000):
            raise ValueError(f"{folder}: a weight must be a number in (0, 1000], got {w!r}")
        out[str(folder)] = float(w)
    return out


def folder_weight(trial_id: str, weights: dict[str, float]) -> float:
    """The weight of a merged dataset's trial ``<folder name>/<id>``: its folder's in ``weights``, else 1."""
    if not weights or SEPARATOR not in trial_id:
        return 1.0
    return weights.get(trial_id.split(SEPARATOR, 1)[0], 1.0)


def dataset_roots(folders: Union[PathLike, Sequence[PathLike]], what: str = "dataset") -> tuple[Path, ...]:
    """The dataset folders as paths, checked: each a folder with a manifest, none twice, no two of one name.

    Raises
    ------
    DatasetError
        One line naming ``what`` and the folder: no folder given, not a folder, no ``manifest.csv``,
        the same folder twice (after resolving links), or two folders with the same name (their ids
        would share a namespace).
    """
    items = [folders] if isinstance(folders, (str, Path)) else list(folders)
    if not items:
        raise DatasetError(f"{what}: no dataset folder given")
    roots: list[Path] = []
    seen: dict[Path, str] = {}
    names: dict[str, str] = {}
    for f in items:
        p = Path(f)
        if not p.is_dir():
            raise DatasetError(f"{what}: {f} is not a folder")
        if not (p / MANIFEST).is_file():
            raise DatasetError(f"{what}: {f} has no {MANIFEST}")
        r = p.resolve()
        if r in seen:
            raise DatasetError(f"{what}: {f} is given twice (also as {seen[r]}); each folder counts once")
        if len(items) > 1 and r.name in names:
            raise DatasetError(f"{what}: {f} and {names[r.name]} have the same folder name {r.name!r}; ids are "
                               "namespaced by folder name, so rename one")
        seen[r], names[r.name] = str(f), str(f)
        roots.append(p)
    return tuple(roots)


def _readme_line(root: Path) -> Optional[str]:
    p = root / "README.md"
    try:
        text = p.read_text(encoding="utf-8", errors="replace")[:4096]
    except OSError:
        return None
    for line in text.splitlines():
        line = line.strip().lstrip("#").strip()
        if line:
            return line[:200]
    return None


def _source(name: str, ds: Dataset) -> DatasetSource:
    return DatasetSource(name=name, root=Path(ds.root), synthetic=bool(ds.synthetic), readme=_readme_line(Path(ds.root)),
                         n_trials=len(ds.trials), n_profiles=len(ds.profile_ids), n_rejected=len(ds.rejected),
                         n_synchronised=sum(t.t_trigger_s is not None for t in ds.trials),
                         plan=(Path(ds.root) / PLAN_FILE).is_file())


def load_datasets(folders: Union[PathLike, Sequence[PathLike]], *, limits: Limits = Limits(), strict: bool = False,
                  progress: bool = False, what: str = "dataset") -> Dataset:
    """Load one or several dataset folders as one :class:`~sysid.data.dataset.Dataset` (module notes).

    Parameters
    ----------
    folders
        A folder, or a sequence of them (:func:`dataset_roots` checks them).
    limits, strict, progress
        As :func:`sysid.data.dataset.load_dataset`, per folder.
    what
        How errors name the argument (``--dataset``).

    Returns
    -------
    Dataset
        ``root`` is the first folder; ``manifest`` the folders' manifests one after the other,
        ids namespaced, with a ``dataset`` column (the folder's name); ``trials`` and ``rejected``
        likewise; ``sources`` one :class:`DatasetSource` per folder.
    """
    roots = dataset_roots(folders, what)
    if len(roots) == 1:
        ds = load_dataset(roots[0], limits=limits, strict=strict, progress=progress)
        return replace(ds, sources=(_source("", ds),))
    trials, rejected, manifests, sources = [], [], [], []
    for root in roots:
        name = root.resolve().name
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DatasetWarning)
            ds = load_dataset(root, limits=limits, strict=strict, progress=progress)
        for w in caught:                       # re-issued here so that the caller's filters apply
            warnings.warn(w.message, w.category, stacklevel=2)
        trials += [replace(t, trial_id=namespaced(name, t.trial_id), profile_id=namespaced(name, t.profile_id))
                   for t in ds.trials]
        rejected += [Rejection(trial_id=namespaced(name, r.trial_id), file=r.file, reason=r.reason) for r in ds.rejected]
        man = ds.manifest.copy()
        for col in ("trial_id", "profile_id"):
            man[col] = [namespaced(name, str(v)) for v in man[col]]
        man.insert(0, "dataset", name)
        manifests.append(man)
        sources.append(_source(name, ds))
    manifest = pd.concat(manifests, ignore_index=True).fillna("")
    manifest.attrs["name"] = " + ".join(str(r / MANIFEST) for r in roots)
    return Dataset(root=roots[0], manifest=manifest, trials=tuple(trials), rejected=tuple(rejected),
                   sources=tuple(sources))
