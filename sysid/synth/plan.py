"""Recording a plan on the virtual rig: a table's profiles, recorded as a dataset for the next round.

A recording plan (``RUN/export/record``, written by :mod:`learned.deploy.record_plan`) is a dataset
manifest whose trial tables do not exist yet, and a ``plan.csv`` naming each profile's target.
:func:`read_plan` reads its profiles (each ``knots`` command, checked by the dataset format's own
manifest parser) and how many trials each lists; :func:`rig_from_truth` rebuilds a rig from a
rig dataset's ``truth.json`` (its base parameters, its film ``kappa, lam``, its trial-to-trial
variation, its camera constants: the rig that made the dataset, which the pipeline's closed-loop
stage replays tables on); :func:`record_plan` simulates the plan's trials on that rig
(:func:`sysid.synth.rig.run_rig`) and writes them as a dataset folder (labelled synthetic, the
trigger synchronised: ``t_trigger_s``) with the plan's ``plan.csv`` beside its manifest.

Only the virtual rig, which stands in for the hardware, reads ``truth.json`` here; the fit and the
networks never do.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Optional

from sysid._errors import InputError
from sysid.data.format import MANIFEST, DatasetError, parse_manifest_row, read_manifest
from sysid.data.sources import PLAN_FILE
from sysid.model.params import CatapultParams
from sysid.synth.profile_sets import RigProfile
from sysid.synth.rig import run_rig
from sysid.synth.settings import RigSettings
from sysid.synth.writer import write_dataset

__all__ = ["read_plan", "rig_from_truth", "record_plan"]


def read_plan(plan_dir: str | Path, what: str = "plan") -> tuple[tuple[RigProfile, ...], int]:
    """The plan's profiles (first-seen order) and its trials per profile.

    Raises
    ------
    InputError
        One line naming the plan folder: no manifest, a bad row, profiles with different numbers
        of trials, or no ``plan.csv``.
    """
    root = Path(plan_dir)
    if not (root / MANIFEST).is_file():
        raise InputError(f"{what}: {plan_dir} has no {MANIFEST} (a recording plan, e.g. RUN/export/record, is expected)")
    if not (root / PLAN_FILE).is_file():
        raise InputError(f"{what}: {plan_dir} has no {PLAN_FILE} (the targets of its profiles)")
    try:
        man = read_manifest(root)
        specs: dict[str, object] = {}
        counts: dict[str, int] = {}
        for idx, row in man.iterrows():
            _, pid, _, _, spec, _ = parse_manifest_row(row, int(idx) + 2, f"{plan_dir}/{MANIFEST}")
            if pid in specs and specs[pid] != spec:
                raise DatasetError(f"{plan_dir}/{MANIFEST}: line {int(idx) + 2}: profile {pid!r} has two commands")
            specs.setdefault(pid, spec)
            counts[pid] = counts.get(pid, 0) + 1
    except DatasetError as exc:
        raise InputError(f"{what}: {exc}") from None
    if not specs:
        raise InputError(f"{what}: {plan_dir}/{MANIFEST} lists no trial")
    if len(set(counts.values())) != 1:
        raise InputError(f"{what}: {plan_dir}/{MANIFEST}: profiles list different numbers of trials "
                         f"({min(counts.values())}-{max(counts.values())})")
    return tuple(RigProfile(pid, spec) for pid, spec in specs.items()), next(iter(counts.values()))


def rig_from_truth(truth_path: str | Path, what: str = "truth") -> tuple[CatapultParams, RigSettings]:
    """The plain parameter set and the :class:`RigSettings` of the rig that wrote ``truth.json``."""
    p = Path(truth_path)
    try:
        doc = json.loads(p.read_text())
        base = dict(doc["base_parameters"])
        base.setdefault("friction", {})
        base["friction"] = {**base["friction"], "law": "coulomb"}     # the rig replaces it by its own law
        params = CatapultParams.from_dict(base, source=f"{p}: base_parameters")
        s = doc.get("settings") or {}
        fields = {f.name: f for f in dataclasses.fields(RigSettings)}
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in s.items() if k in fields and k != "post_launch"}
    except FileNotFoundError:
        raise InputError(f"{what}: {p} does not exist") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{what}: cannot read the rig from {p} ({type(exc).__name__}: {exc})") from None
    return params, RigSettings(**kw)


def record_plan(plan_dir: str | Path, out: str | Path, *, params: CatapultParams, settings: RigSettings = RigSettings(),
                seed: int = 0, trials: Optional[int] = None, command: str = "", progress: bool = False,
                what: str = "out") -> list[Path]:
    """Record the plan on the rig ``(params, settings)`` into the dataset folder ``out`` (module notes).

    ``trials`` overrides the plan's trials per profile. Returns the written files (the rig's and
    ``plan.csv``). ``out`` may be new, empty or an earlier rig dataset (:func:`sysid.synth.writer.check_destination`).
    """
    profiles, n = read_plan(plan_dir)
    run = run_rig(params, profiles, int(trials or n), int(seed), settings, progress=progress)
    written = write_dataset(Path(out), run, command=command or f"sysid.synth.plan.record_plan({plan_dir})",
                            progress=progress, what=what, sync=True)
    dst = Path(out) / PLAN_FILE
    tmp = dst.with_name(f".{PLAN_FILE}.tmp")
    shutil.copyfile(Path(plan_dir) / PLAN_FILE, tmp)
    tmp.replace(dst)
    return written + [dst]
