"""Recorded trials as a :class:`lightning.LightningDataModule`.

:class:`TrialDataModule` loads a dataset folder (``datasets/README.md`` format) in
:meth:`~TrialDataModule.setup` and prepares its trials with the trial fit's own preparation,
:func:`sysid.data.trials.prepare_trials` (theta from the markers, Savitzky-Golay theta_dot, onset
and launch; the same skip rule for a bad trial: skipped and named in ``skipped_``). Per launched
trial it keeps its frames from ``pre_onset_s`` before the onset to ``launch_margin_s`` after the
launch, decimated to about ``sample_hz``:

* ``t`` camera time [s], ``theta`` the recorded angle rest-corrected to ``theta0`` [rad]
  (``theta - theta_rest + theta0``), ``omega`` the recorded rate [rad/s];
* ``mask_theta`` (all kept frames) and ``mask_omega`` (up to ``launch - rate_guard_s``: the
  Savitzky-Golay window smooths the launch kink), padded batches carry zeros beyond each trial;
* ``offset`` the trigger offset [s] (camera time of the command start): read from a
  ``sysid.fit`` ``report.json`` (``offsets_s``) when ``fit_report`` is given, otherwise the
  start-up estimate of :func:`sysid.data.trials.prepare_trials` with the physics model
  (``physics``): the initialisation of :class:`sysid.identify.trial_fit.TrialFitter`.

Train and validation are split by **profile** (never by trial), seeded.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from sysid.data.preprocess import PreprocessConfig
from sysid.data.sources import folder_weight, folder_weights
from sysid.data.trials import PreparedTrial, TrialWindow, prepare_trials

from learned._paths import resolve_path
from learned.physics import load_physics

__all__ = ["DEFAULT_DATASET", "TrialDataModule", "TrialSpecs", "dataset_folders", "load_physics", "read_fit_offsets",
           "resolve_path", "trial_item"]

DEFAULT_DATASET = "datasets/virtual-rig-v2"


def dataset_folders(dataset: str | Path | list) -> list[Path]:
    """The data module's ``dataset`` (one folder, or a list of them) as resolved paths (:func:`resolve_path`)."""
    items = [dataset] if isinstance(dataset, (str, Path)) else list(dataset)
    return [resolve_path(str(d)) for d in items]


class TrialSpecs:
    """The command specs of a batch's trials, in a holder that Lightning moves as is (not a sequence)."""

    def __init__(self, specs):
        self.specs = list(specs)

    def __len__(self) -> int:
        return len(self.specs)


class _Trials(Dataset):
    def __init__(self, items: list[dict]):
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def collate_trials(items: list[dict]) -> dict[str, Any]:
    """Pad a list of trials to ``(B, M_max)`` tensors (masks are 0 on the padding)."""
    B = len(items)
    M = max(it["t"].size for it in items)
    out = {k: torch.zeros(B, M, dtype=torch.float64) for k in ("t", "theta", "omega", "mask_theta", "mask_omega")}
    for i, it in enumerate(items):
        m = it["t"].size
        out["t"][i, :m] = torch.from_numpy(it["t"])
        out["t"][i, m:] = float(it["t"][-1])
        out["theta"][i, :m] = torch.from_numpy(it["theta"])
        out["omega"][i, :m] = torch.from_numpy(it["omega"])
        out["mask_theta"][i, :m] = 1.0
        out["mask_omega"][i, :m] = torch.from_numpy(it["mask_omega"].astype(np.float64))
    out["offset"] = torch.tensor([it["offset"] for it in items], dtype=torch.float64)
    out["weight"] = torch.tensor([float(it.get("weight", 1.0)) for it in items], dtype=torch.float64)
    # the recorded launch (hinge fit of the tracked angle, sysid.preprocess): camera time [s], rate [rad/s]
    out["t_launch"] = torch.tensor([it["t_launch"] for it in items], dtype=torch.float64)
    out["omega_launch"] = torch.tensor([it["omega_launch"] for it in items], dtype=torch.float64)
    out["trial_id"] = [it["trial_id"] for it in items]
    out["profile_id"] = [it["profile_id"] for it in items]
    out["specs"] = TrialSpecs([it["spec"] for it in items])
    return out


def trial_item(trial: PreparedTrial, *, full: bool = False) -> dict[str, Any]:
    """A prepared trial as the dict :func:`collate_trials` batches.

    ``full=False``: the decimated window (training); ``full=True``: every frame of it (scoring).
    Keys: ``trial_id``, ``profile_id``, ``spec``, ``t``, ``theta``, ``omega``, ``mask_omega``
    (``(M,)`` arrays [s], [rad], [rad/s], bool), ``offset`` [s], ``t_launch`` [s], ``omega_launch`` [rad/s].
    """
    if full:
        t, theta, omega, mask = trial.t_full, trial.theta_full, trial.omega_full, trial.rate_mask_full
    else:
        t, theta, omega, mask = trial.t, trial.theta, trial.omega, trial.rate_mask
    return {"trial_id": trial.trial_id, "profile_id": trial.profile_id, "spec": trial.spec,
            "t_launch": trial.t_launch, "omega_launch": trial.omega_launch,
            "t": np.asarray(t, dtype=np.float64), "theta": np.asarray(theta, dtype=np.float64),
            "omega": np.asarray(omega, dtype=np.float64), "mask_omega": np.asarray(mask, dtype=bool),
            "offset": float(trial.offset)}


def read_fit_offsets(fit_report: str | Path | None) -> Mapping[str, float]:
    """``{trial_id: offset [s]}`` of a ``sysid.fit`` ``report.json`` (``offsets_s``); ``{}`` for None."""
    from sysid._errors import InputError
    from sysid._io import read_text

    if not fit_report:
        return {}
    path = resolve_path(fit_report)
    try:
        rep = json.loads(read_text(path, "fit report"))
    except ValueError as exc:                 # InputError (unreadable) or json.JSONDecodeError
        raise InputError(str(exc) if isinstance(exc, InputError) else f"{path}: not a JSON fit report ({exc})") from None
    offsets = rep.get("offsets_s") if isinstance(rep, dict) else None
    if offsets is not None and not isinstance(offsets, dict):
        raise InputError(f"{path}: offsets_s must be a mapping of trial id to offset [s]")
    try:
        return {str(k): float(v) for k, v in (offsets or {}).items() if v is not None}
    except (TypeError, ValueError):
        raise InputError(f"{path}: offsets_s holds a value that is not a number") from None


class TrialDataModule(L.LightningDataModule):
    """Launched trials of a dataset, split by profile (module notes).

    Parameters
    ----------
    dataset : str or list of str
        Dataset folder (``manifest.csv``), or several (``--data.dataset "[A, B]"``: loaded together by
        :func:`sysid.data.sources.load_datasets`, ids ``<folder name>/<id>``); relative paths that
        do not exist are taken from the repository root.
    physics : str or None
        Parameter file (``configs/catapult.yaml`` or a ``sysid.fit`` ``params.yaml``) used for
        ``theta0`` and the onset-based trigger offsets; None: the project's config. The training
        CLI links it to ``--model.physics``.
    friction_law : str or None
        Replace the parameter file's ``friction.law`` (linked to ``--model.friction_law``).
    fit_report : str or None
        A ``sysid.fit`` ``report.json`` whose ``offsets_s`` give the trigger offsets (trials it
        lacks fall back to the onset estimate).
    val_fraction : float
        Fraction of the profiles held out for validation (at least one; ``0 < f < 1``).
    val_profiles : list of str or None
        Explicit validation profiles (overrides ``val_fraction``).
    split_seed : int
        Seed of the profile split.
    split : str
        ``random`` (a seeded permutation of the profiles) or ``stratified``: the profiles sorted by
        their recorded launch speed (median over their trials, from the tracking alone) are cut
        into as many equal strata as there are validation profiles, and one seeded pick per
        stratum is held out, so that slow and fast launches are both validated.
    batch_size : int
        Trials per batch; 0: all of a split in one batch (one batched simulation per step).
    sample_hz : float
        Frames are decimated to about this rate [1/s].
    pre_onset_s, launch_margin_s, rate_guard_s : float
        Window before the onset, after the launch, and the rate mask's stop before the launch [s].
    weights : dict or None
        ``{folder name: w}`` with several folders: their trials (ids ``<folder name>/<id>``) weigh
        ``w`` (> 0) in the loss, the others 1 (:class:`learned.residual.system.ResidualSystem`).

    Attributes (after :meth:`setup`)
    --------------------------------
    trials_ : PreparedTrials
        The prepared dataset (:func:`sysid.data.trials.prepare_trials`), offsets included.
    skipped_ : list of dict
        ``{"trial_id", "why"}`` of the trials left out (also warned about, once).
    train_items_, val_items_ : list of dict
        The split's trials (:func:`trial_item`).
    train_profiles_, val_profiles_ : list of str
    offsets_ : dict
        ``{trial_id: trigger offset [s]}``.
    """

    def __init__(self, dataset: str | list[str] = DEFAULT_DATASET, physics: str | None = None, fit_report: str | None = None,
                 val_fraction: float = 0.25, val_profiles: list[str] | None = None, split_seed: int = 0,
                 split: str = "random", friction_law: str | None = None, batch_size: int = 0, sample_hz: float = 1000.0, pre_onset_s: float = 0.005,
                 launch_margin_s: float = 0.0, rate_guard_s: float = 0.002, weights: dict[str, float] | None = None):
        super().__init__()
        if not (0.0 < val_fraction < 1.0):
            raise ValueError(f"TrialDataModule: val_fraction must lie in (0, 1), got {val_fraction!r}")
        if split not in ("random", "stratified"):
            raise ValueError(f"TrialDataModule: split must be 'random' or 'stratified', got {split!r}")
        if not 0 <= int(batch_size) <= 100_000:
            raise ValueError(f"TrialDataModule: --data.batch_size must be between 0 (the whole split) and 100000, "
                             f"got {batch_size!r}")
        for name, v in (("sample_hz", sample_hz),):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TrialDataModule: {name} must be > 0, got {v!r}")
        for name, v in (("pre_onset_s", pre_onset_s), ("launch_margin_s", launch_margin_s), ("rate_guard_s", rate_guard_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TrialDataModule: {name} must be >= 0, got {v!r}")
        try:
            self.weights = folder_weights(weights)
        except ValueError as exc:
            raise ValueError(f"TrialDataModule: --data.weights: {exc}") from None
        self.save_hyperparameters()
        dataset = str(dataset) if isinstance(dataset, (str, Path)) else [str(d) for d in dataset]
        self.dataset, self.physics, self.fit_report = dataset, physics, fit_report
        self.val_fraction, self.val_profiles, self.split_seed = float(val_fraction), val_profiles, int(split_seed)
        self.split, self.friction_law = split, friction_law
        self.batch_size, self.sample_hz = int(batch_size), float(sample_hz)
        self.pre_onset_s, self.launch_margin_s, self.rate_guard_s = float(pre_onset_s), float(launch_margin_s), float(rate_guard_s)
        self.preprocess = PreprocessConfig()
        self.train_items_: list[dict] | None = None

    # ------------------------------------------------------------------ setup
    def check_inputs(self) -> None:
        """Refuse a missing dataset folder or an unreadable ``fit_report`` before the trainer starts.

        One-line :class:`~sysid.InputError` naming the flag (``--data.dataset``, ``--data.fit_report``).
        """
        from sysid._errors import InputError

        from sysid.data.sources import dataset_roots

        for root in dataset_folders(self.dataset):
            if not (root / "manifest.csv").is_file():
                raise InputError(f"--data.dataset: {root} has no manifest.csv (a dataset folder is expected)")
        dataset_roots(dataset_folders(self.dataset), "--data.dataset")      # the same folder twice, a name twice
        if self.fit_report:
            try:
                read_fit_offsets(self.fit_report)
            except InputError as exc:
                raise InputError(f"--data.fit_report: {exc}") from None

    def setup(self, stage: str | None = None) -> None:
        if self.train_items_ is not None:
            return
        from sysid.data.sources import load_datasets

        roots = dataset_folders(self.dataset)
        for root in roots:
            if not (root / "manifest.csv").is_file():
                raise FileNotFoundError(f"--data.dataset: {root} has no manifest.csv (a dataset folder is expected)")
        root = roots[0] if len(roots) == 1 else " + ".join(map(str, roots))
        params = load_physics(self.physics, self.friction_law)
        window = TrialWindow(sample_hz=self.sample_hz, pre_onset_s=self.pre_onset_s,
                             launch_margin_s=self.launch_margin_s, rate_guard_s=self.rate_guard_s)
        prepared = prepare_trials(load_datasets(roots, what="--data.dataset"), params, window, preprocess=self.preprocess,
                                  offsets=read_fit_offsets(self.fit_report))
        self.trials_, self.skipped_ = prepared, prepared.skipped_dicts()
        if not prepared.trials:
            raise ValueError(f"--data.dataset: {root}: no launched trial to train on "
                             f"({len(prepared.skipped)} skipped: {prepared.first_skip_reason()})")
        if prepared.skipped:
            names = "; ".join(f"{s.trial_id}: {s.why}" for s in prepared.skipped[:3])
            more = f"; and {len(prepared.skipped) - 3} more" if len(prepared.skipped) > 3 else ""
            warnings.warn(f"TrialDataModule: {len(prepared.skipped)} of {len(prepared.skipped) + len(prepared)} "
                          f"trials skipped ({names}{more})", stacklevel=2)
        items = [trial_item(p) for p in prepared.trials]
        for it in items:
            it["weight"] = folder_weight(it["trial_id"], self.weights)
        launch = {}
        for it in items:
            launch.setdefault(it["profile_id"], []).append(float(it["omega_launch"]))
        profiles = sorted({it["profile_id"] for it in items})
        if self.val_profiles:
            unknown = [p for p in self.val_profiles if p not in profiles]
            if unknown:
                raise ValueError(f"--data.val_profiles: unknown profiles {unknown} (known: {profiles})")
            val = sorted(self.val_profiles)
        else:
            if len(profiles) < 2:
                raise ValueError(f"{root}: one launched profile only; a split by profile needs at least two")
            n_val = min(len(profiles) - 1, max(1, round(self.val_fraction * len(profiles))))
            rng = np.random.default_rng(self.split_seed)
            if self.split == "stratified":
                by_speed = sorted(profiles, key=lambda q: (float(np.median(launch[q])), q))
                strata = np.array_split(np.arange(len(profiles)), n_val)
                val = sorted(by_speed[int(rng.choice(s))] for s in strata)
            else:
                perm = rng.permutation(len(profiles))
                val = sorted(profiles[i] for i in perm[:n_val])
        self.val_profiles_ = val
        self.train_profiles_ = [p for p in profiles if p not in val]
        self.train_items_ = [it for it in items if it["profile_id"] not in val]
        self.val_items_ = [it for it in items if it["profile_id"] in val]
        self.offsets_ = {it["trial_id"]: it["offset"] for it in items}

    # ------------------------------------------------------------------ loaders
    def _loader(self, items: list[dict], shuffle: bool) -> DataLoader:
        bs = self.batch_size or max(1, len(items))
        return DataLoader(_Trials(items), batch_size=bs, shuffle=shuffle, collate_fn=collate_trials, num_workers=0)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_items_, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_items_, shuffle=False)
