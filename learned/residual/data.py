"""Recorded trials as a :class:`lightning.LightningDataModule` (issue 6, part 2).

:class:`TrialDataModule` loads a dataset folder (``datasets/README.md`` format) in
:meth:`~TrialDataModule.setup`, preprocesses every trial (:func:`sysid.data.preprocess.process_trial`:
theta from the markers, Savitzky-Golay theta_dot, onset and launch) and keeps, per launched trial,
its frames from ``pre_onset_s`` before the onset to ``launch_margin_s`` after the launch,
decimated to about ``sample_hz``:

* ``t`` camera time [s], ``theta`` the recorded angle rest-corrected to ``theta0`` [rad]
  (``theta - theta_rest + theta0``), ``omega`` the recorded rate [rad/s];
* ``mask_theta`` (all kept frames) and ``mask_omega`` (up to ``launch - rate_guard_s``: the
  Savitzky-Golay window smooths the launch kink), padded batches carry zeros beyond each trial;
* ``offset`` the trigger offset [s] (camera time of the command start): read from a
  ``sysid.fit`` ``report.json`` (``offsets_s``) when ``fit_report`` is given, otherwise the
  detected onset minus the time at which the physics model (``physics``) turns by the same
  threshold (the initialisation of :class:`sysid.identify.trial_fit.TrialFitter`).

Train and validation are split by **profile** (never by trial), seeded.
"""

from __future__ import annotations

import json
import math
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from sysid.data.dataset import load_dataset
from sysid.data.preprocess import PreprocessConfig, process_trial

from learned._paths import resolve_path
from learned.physics import load_physics

__all__ = ["DEFAULT_DATASET", "TrialDataModule", "TrialSpecs", "load_physics", "resolve_path"]

DEFAULT_DATASET = "datasets/virtual-rig-v2"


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
    # the recorded launch (hinge fit of the tracked angle, sysid.preprocess): camera time [s], rate [rad/s]
    out["t_launch"] = torch.tensor([it["t_launch"] for it in items], dtype=torch.float64)
    out["omega_launch"] = torch.tensor([it["omega_launch"] for it in items], dtype=torch.float64)
    out["trial_id"] = [it["trial_id"] for it in items]
    out["profile_id"] = [it["profile_id"] for it in items]
    out["specs"] = TrialSpecs([it["spec"] for it in items])
    return out


class TrialDataModule(L.LightningDataModule):
    """Launched trials of a dataset, split by profile (module notes).

    Parameters
    ----------
    dataset : str
        Dataset folder (``manifest.csv``); relative paths that do not exist are taken from the
        repository root.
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
    """

    def __init__(self, dataset: str = DEFAULT_DATASET, physics: str | None = None, fit_report: str | None = None,
                 val_fraction: float = 0.25, val_profiles: list[str] | None = None, split_seed: int = 0,
                 split: str = "random", friction_law: str | None = None, batch_size: int = 0, sample_hz: float = 1000.0, pre_onset_s: float = 0.005,
                 launch_margin_s: float = 0.0, rate_guard_s: float = 0.002):
        super().__init__()
        if not (0.0 < val_fraction < 1.0):
            raise ValueError(f"TrialDataModule: val_fraction must lie in (0, 1), got {val_fraction!r}")
        if split not in ("random", "stratified"):
            raise ValueError(f"TrialDataModule: split must be 'random' or 'stratified', got {split!r}")
        if int(batch_size) < 0:
            raise ValueError(f"TrialDataModule: batch_size must be >= 0 (0: the whole split), got {batch_size!r}")
        for name, v in (("sample_hz", sample_hz),):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TrialDataModule: {name} must be > 0, got {v!r}")
        for name, v in (("pre_onset_s", pre_onset_s), ("launch_margin_s", launch_margin_s), ("rate_guard_s", rate_guard_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TrialDataModule: {name} must be >= 0, got {v!r}")
        self.save_hyperparameters()
        self.dataset, self.physics, self.fit_report = str(dataset), physics, fit_report
        self.val_fraction, self.val_profiles, self.split_seed = float(val_fraction), val_profiles, int(split_seed)
        self.split, self.friction_law = split, friction_law
        self.batch_size, self.sample_hz = int(batch_size), float(sample_hz)
        self.pre_onset_s, self.launch_margin_s, self.rate_guard_s = float(pre_onset_s), float(launch_margin_s), float(rate_guard_s)
        self.preprocess = PreprocessConfig()
        self.train_items_: list[dict] | None = None

    # ------------------------------------------------------------------ setup
    def setup(self, stage: str | None = None) -> None:
        if self.train_items_ is not None:
            return
        root = resolve_path(self.dataset)
        if not (root / "manifest.csv").is_file():
            raise FileNotFoundError(f"--data.dataset: {self.dataset} has no manifest.csv (a dataset folder is expected)")
        params = load_physics(self.physics, self.friction_law)
        theta0 = float(params.leg.theta0)
        ds = load_dataset(root)
        items, self.skipped_ = [], []
        for tr in ds.trials:
            if tr.profile is None:
                self.skipped_.append((tr.trial_id, "no command"))
                continue
            k = process_trial(tr, self.preprocess)
            if not k.launched:
                self.skipped_.append((tr.trial_id, k.status))
                continue
            step = max(1, round(k.fps / self.sample_hz))
            t = k.t_s
            win = (t >= k.t_onset_s - self.pre_onset_s) & (t <= k.t_launch_s + self.launch_margin_s)
            idx = np.flatnonzero(win)[::step]
            if idx.size < 5:
                self.skipped_.append((tr.trial_id, "too few frames"))
                continue
            items.append({"trial_id": tr.trial_id, "profile_id": tr.profile_id, "spec": tr.profile, "kin": k,
                          "t_launch": float(k.t_launch_s), "omega_launch": float(k.omega_launch_rad_s),
                          "t": t[idx].astype(np.float64),
                          "theta": (k.theta_rad[idx] - k.theta_rest_rad + theta0).astype(np.float64),
                          "omega": k.theta_dot_rad_s[idx].astype(np.float64),
                          "mask_omega": t[idx] <= k.t_launch_s - self.rate_guard_s})
        if not items:
            raise ValueError(f"--data.dataset: {root}: no launched trial to train on")
        self._offsets(items, params)
        launch = {}
        for it in items:
            launch.setdefault(it["profile_id"], []).append(float(it["kin"].omega_launch_rad_s))
            del it["kin"]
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

    def _offsets(self, items: list[dict], params) -> None:
        """Trigger offsets: the fit report's, else onset minus the physics model's time to the same threshold."""
        given: dict[str, float] = {}
        if self.fit_report:
            rep = json.loads(resolve_path(self.fit_report).read_text())
            given = {str(k): float(v) for k, v in (rep.get("offsets_s") or {}).items() if v is not None}
        need = [it for it in items if it["trial_id"] not in given]
        for it in items:
            if it["trial_id"] in given:
                it["offset"] = given[it["trial_id"]]
        if not need:
            return
        from sysid.synth.rig import batch_profile
        from sysid.model.rotor import RotorModel
        from sysid.solver.simulator import simulate

        theta0 = float(params.leg.theta0)
        t_end = max(it["kin"].t_launch_s - it["kin"].t_onset_s for it in need) + 0.15
        with torch.no_grad():
            res = simulate(RotorModel(), params, batch_profile([it["spec"] for it in need]), dense=True,
                           t_end=t_end, throw=False)
        tr = res.trajectory
        for i, it in enumerate(need):
            k = it["kin"]
            thr = max(self.preprocess.onset_sigmas * k.noise_rad, self.preprocess.onset_min_rad)
            v = tr.valid[i]
            ts, th = tr.t[i][v].numpy(), tr.x[i][v, 0].numpy()
            above = np.flatnonzero(th - theta0 > thr)
            if above.size == 0:
                t_sim = 0.0
            else:   # linear interpolation of the crossing between dense points
                j = int(above[0])
                if j == 0:
                    t_sim = float(ts[0])
                else:
                    a, b = th[j - 1] - theta0 - thr, th[j] - theta0 - thr
                    t_sim = float(ts[j - 1] + (ts[j] - ts[j - 1]) * (-a / (b - a) if b != a else 1.0))
            it["offset"] = float(k.t_onset_s - t_sim)

    # ------------------------------------------------------------------ loaders
    def _loader(self, items: list[dict], shuffle: bool) -> DataLoader:
        bs = self.batch_size or max(1, len(items))
        return DataLoader(_Trials(items), batch_size=bs, shuffle=shuffle, collate_fn=collate_trials, num_workers=0)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_items_, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_items_, shuffle=False)
