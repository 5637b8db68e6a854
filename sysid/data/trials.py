"""The one trial preparation: from a loaded dataset to the windows every consumer fits or scores.

The trial fit (:class:`sysid.identify.trial_fit.TrialFitter`), the residual network's data module
(:class:`learned.residual.data.TrialDataModule`) and its evaluation (:mod:`learned.residual.evaluate`)
all start from :func:`prepare_trials`, so that they see the same frames, the same rest-corrected
angles and the same start-up trigger offsets, and treat a bad trial the same way.

Per trial of a :class:`~sysid.data.dataset.Dataset`:

1. A trial without a command in the manifest, one that :func:`sysid.data.preprocess.process_trial`
   refuses (a one-line :class:`~sysid.InputError`), one that did not launch (``stuck``,
   ``no_launch``), and one with fewer than ``min_frames`` decimated frames in its window is
   **skipped**, with the reason (:class:`SkippedTrial`); it never raises.
2. The window: the frames from ``pre_onset_s`` before the detected motion onset up to
   ``launch_margin_s`` after the detected launch, once at every frame (``*_full``) and once
   decimated to about ``sample_hz`` (every ``round(fps / sample_hz)``-th frame, from the first
   one of the window). The angle is rest-corrected to the model's rest angle,
   ``theta - theta_rest + theta0`` [rad]; the rate is the Savitzky-Golay ``theta_dot`` [rad/s].
   The rate mask stops ``rate_guard_s`` before the launch (the Savitzky-Golay window smooths the
   launch kink).
3. The start-up trigger offset (camera time of the command start) [s]: the detected onset minus
   the time at which the model at the given parameters (:class:`sysid.model.rotor.RotorModel`,
   one batched dense simulation from the command start) turns by the same threshold above
   ``theta0`` (``max(onset_sigmas * noise, onset_min_rad)``), read on a grid of
   :data:`STARTUP_GRID` points over ``[0, t_end]`` of the Hermite interpolant
   (:func:`sysid.solver.dense.hermite`), with ``t_end`` the longest onset-to-launch span of the
   prepared trials plus :data:`STARTUP_HORIZON_S`. Offsets given by the caller (a fit report's)
   replace it.

:func:`summarize_dataset` is the per-trial launch summary of a dataset folder (what a
pipeline's data stage reports), with the same skip reasons.

A trial whose launch disagrees with the other trials of its profile is flagged, not dropped
(:func:`inconsistent_launches`; :attr:`PreparedTrials.inconsistent_launches`, and the summary's
``launch_flags`` and warnings): its launch rate, or its time from onset to launch, lies more than
:data:`LAUNCH_FLAG_MADS` robust standard deviations (``1.4826 MAD``) **and** more than
:data:`LAUNCH_FLAG_RATE_RAD_S` (:data:`LAUNCH_FLAG_TIME_S`) from the median of the profile's other
launched trials (at least 2 of them). It is either a misread launch or a trial that really went
otherwise (a braked launch among full strokes): worth a look before fitting it.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from sysid._errors import InputError
from sysid.data.dataset import Dataset, DatasetWarning, Trial
from sysid.data.preprocess import Kinematics, PreprocessConfig, process_trial

__all__ = ["DatasetSummary", "LAUNCH_FLAG_MADS", "LAUNCH_FLAG_RATE_RAD_S", "LAUNCH_FLAG_TIME_S", "PreparedTrial",
           "PreparedTrials", "STARTUP_GRID", "STARTUP_HORIZON_S", "SkippedTrial", "TrialWindow", "inconsistent_launches",
           "onset_offsets", "prepare_trials", "summarize_dataset"]

#: Points of the grid over ``[0, t_end]`` on which the simulated threshold crossing is read.
STARTUP_GRID = 4001
#: Simulated time beyond the longest onset-to-launch span of the prepared trials [s].
STARTUP_HORIZON_S = 0.15
#: A launch this many robust standard deviations from its profile's other trials is flagged ...
LAUNCH_FLAG_MADS = 4.0
#: ... if it is also this far from their median rate [rad/s] ...
LAUNCH_FLAG_RATE_RAD_S = 2.0
#: ... or this far from their median time from onset to launch [s].
LAUNCH_FLAG_TIME_S = 0.002


def inconsistent_launches(rows: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Launched trials that disagree with the other trials of their profile (module notes).

    Parameters
    ----------
    rows : sequence of mapping
        Per launched trial: ``trial_id``, ``profile_id``, ``omega_launch_rad_s`` [rad/s] and
        ``launch_after_onset_s`` [s] (launch minus motion onset, camera time).

    Returns
    -------
    list of dict
        Per flagged trial: ``trial_id``, ``profile_id``, ``what`` (``"rate"`` or ``"time"``),
        ``value``, ``profile_median`` (of the other trials), ``robust_std`` and ``message`` (one
        line naming the trial), in the order of ``rows``.
    """
    by: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by.setdefault(str(r["profile_id"]), []).append(r)
    out = []
    for r in rows:
        others = [q for q in by[str(r["profile_id"])] if q is not r]
        if len(others) < 2:
            continue
        for what, key, floor, unit, scale in (("rate", "omega_launch_rad_s", LAUNCH_FLAG_RATE_RAD_S, "rad/s", 1.0),
                                              ("time", "launch_after_onset_s", LAUNCH_FLAG_TIME_S, "ms", 1e3)):
            v = np.array([float(q[key]) for q in others], dtype=float)
            x = float(r[key])
            med = float(np.median(v))
            sd = 1.4826 * float(np.median(np.abs(v - med)))
            d = abs(x - med)
            if d > floor and d > LAUNCH_FLAG_MADS * sd:
                name = "launch rate" if what == "rate" else "time from onset to launch"
                msg = (f"trial {r['trial_id']}: {name} {scale * x:.1f} {unit} is {scale * d:.1f} {unit} "
                       f"{'above' if x > med else 'below'} the median of the other {len(others)} launched trials of "
                       f"profile {r['profile_id']} ({scale * med:.1f} {unit}, robust spread {scale * sd:.2f} {unit}): "
                       "a misread launch or an odd trial")
                out.append({"trial_id": str(r["trial_id"]), "profile_id": str(r["profile_id"]), "what": what,
                            "value": x, "profile_median": med, "robust_std": sd, "message": msg})
                break
    return out


@dataclass(frozen=True)
class TrialWindow:
    """Which frames of a trial enter a fit or a score.

    Attributes
    ----------
    sample_hz : float
        Decimated rate [1/s] (every ``round(fps / sample_hz)``-th frame).
    pre_onset_s : float
        Frames before the detected onset [s].
    launch_margin_s : float
        Frames after the detected launch [s] (0: the window ends at the launch).
    rate_guard_s : float
        The rate mask ends this long before the detected launch [s].
    min_frames : int
        Fewer decimated frames in the window: the trial is skipped.
    """

    sample_hz: float = 1000.0
    pre_onset_s: float = 0.005
    launch_margin_s: float = 0.0
    rate_guard_s: float = 0.002
    min_frames: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.sample_hz, (int, float)) and math.isfinite(self.sample_hz) and self.sample_hz > 0):
            raise InputError(f"sample_hz must be a number > 0, got {self.sample_hz!r}")
        for name in ("pre_onset_s", "launch_margin_s", "rate_guard_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a number >= 0, got {v!r}")


@dataclass(frozen=True)
class SkippedTrial:
    """A trial left out of every fit and score, and why (one line)."""

    trial_id: str
    profile_id: str
    why: str

    def to_dict(self) -> dict[str, str]:
        """``{"trial_id", "why"}``, the form of the reports' ``skipped_trials``."""
        return {"trial_id": self.trial_id, "why": self.why}


@dataclass(frozen=True, eq=False)
class PreparedTrial:
    """One usable, launched trial: its window at full and at decimated rate (module notes).

    Attributes
    ----------
    trial_id, profile_id : str
    spec : ProfileSpec
        The command (:class:`sysid.data.dataset.ProfileSpec`).
    kin : Kinematics
        The preprocessed trial (every frame, onset, launch, noise).
    t, theta, omega : ndarray, shape (M,)
        Decimated window: camera time [s], rest-corrected angle [rad], rate [rad/s].
    rate_mask : ndarray of bool, shape (M,)
        Frames of ``t`` up to ``rate_guard_s`` before the launch.
    t_full, theta_full, omega_full, rate_mask_full : ndarray, shape (Mf,)
        The same window at every frame.
    offset : float
        Trigger offset [s] (camera time of the command start); NaN when not estimated.
    t_trigger_s, t_trigger_sd_s : float
        The manifest's synchronised command start in camera time and its uncertainty [s] (NaN
        without a ``t_trigger_s`` column): the offset then starts there and the fit keeps it within
        two uncertainties of it.
    """

    trial_id: str
    profile_id: str
    spec: Any
    kin: Kinematics
    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    rate_mask: np.ndarray
    t_full: np.ndarray
    theta_full: np.ndarray
    omega_full: np.ndarray
    rate_mask_full: np.ndarray
    offset: float = math.nan
    t_trigger_s: float = math.nan
    t_trigger_sd_s: float = math.nan

    @property
    def synced(self) -> bool:
        """Whether the manifest synchronises this trial's trigger (``t_trigger_s``)."""
        return math.isfinite(self.t_trigger_s)

    @property
    def t_launch(self) -> float:
        """Recorded launch, camera time [s] (the launch detector, :mod:`sysid.data.launch`)."""
        return float(self.kin.t_launch_s)

    @property
    def omega_launch(self) -> float:
        """Recorded launch rate [rad/s]."""
        return float(self.kin.omega_launch_rad_s)

    @property
    def t_w(self) -> np.ndarray:
        """Decimated camera times of the rate samples ``(Mw,)`` [s]."""
        return self.t[self.rate_mask]

    @property
    def omega_w(self) -> np.ndarray:
        """Decimated rate samples ``(Mw,)`` [rad/s]."""
        return self.omega[self.rate_mask]

    @property
    def t_full_w(self) -> np.ndarray:
        """Every camera time of the rate window ``(Mfw,)`` [s]."""
        return self.t_full[self.rate_mask_full]

    @property
    def omega_full_w(self) -> np.ndarray:
        """Every rate sample of the rate window ``(Mfw,)`` [rad/s]."""
        return self.omega_full[self.rate_mask_full]


@dataclass(frozen=True)
class PreparedTrials:
    """The prepared trials of a dataset and the skipped ones (module notes).

    Attributes
    ----------
    root : Path
        The dataset folder.
    trials : tuple of PreparedTrial
        In manifest order.
    skipped : tuple of SkippedTrial
        Loaded trials left out, with the reason.
    n_rejected : int
        Trials the loader rejected (their warnings name them).
    theta0 : float
        Rest angle of the model [rad] (the angles are corrected to it).
    window : TrialWindow
    preprocess : PreprocessConfig
    """

    root: Path
    trials: tuple[PreparedTrial, ...]
    skipped: tuple[SkippedTrial, ...]
    n_rejected: int
    theta0: float
    window: TrialWindow = TrialWindow()
    preprocess: PreprocessConfig = PreprocessConfig()

    def __len__(self) -> int:
        return len(self.trials)

    @property
    def ids(self) -> list[str]:
        """Trial ids of :attr:`trials`."""
        return [p.trial_id for p in self.trials]

    @property
    def t_end(self) -> float:
        """Simulation horizon of the start-up [s]: the longest onset-to-launch span plus :data:`STARTUP_HORIZON_S`."""
        if not self.trials:
            return STARTUP_HORIZON_S
        return float(max(p.kin.t_launch_s - p.kin.t_onset_s for p in self.trials)) + STARTUP_HORIZON_S

    @property
    def offsets(self) -> dict[str, float]:
        """``{trial_id: trigger offset [s]}``."""
        return {p.trial_id: float(p.offset) for p in self.trials}

    def skipped_dicts(self) -> list[dict[str, str]]:
        """:attr:`skipped` as the reports' ``skipped_trials`` list."""
        return [s.to_dict() for s in self.skipped]

    @property
    def inconsistent_launches(self) -> list[dict]:
        """The prepared trials whose launch disagrees with their profile's others (:func:`inconsistent_launches`)."""
        return inconsistent_launches([{"trial_id": p.trial_id, "profile_id": p.profile_id,
                                       "omega_launch_rad_s": p.omega_launch,
                                       "launch_after_onset_s": p.kin.t_launch_s - p.kin.t_onset_s} for p in self.trials])

    def first_skip_reason(self) -> str:
        """The first skip reason (or what the loader did), for a one-line error."""
        return self.skipped[0].why if self.skipped else f"{self.n_rejected} rejected by the loader"

    def with_offsets(self, offsets: Mapping[str, float]) -> "PreparedTrials":
        """A copy whose trials named in ``offsets`` take those trigger offsets [s]."""
        trials = tuple(dataclasses.replace(p, offset=float(offsets[p.trial_id])) if p.trial_id in offsets else p
                       for p in self.trials)
        return dataclasses.replace(self, trials=trials)

    def select(self, ids: Sequence[str]) -> tuple[PreparedTrial, ...]:
        """The trials with the given ids, in that order."""
        by = {p.trial_id: p for p in self.trials}
        return tuple(by[i] for i in ids)


# ---------------------------------------------------------------------------- preparation
def _kinematics(trial: Trial, preprocess: PreprocessConfig) -> tuple[Optional[Kinematics], Optional[str]]:
    """``(kinematics, None)`` of a usable launched trial, else ``(kinematics or None, reason)``."""
    if trial.profile is None:
        return None, "no command in the manifest"
    try:
        k = process_trial(trial, preprocess)
    except InputError as exc:
        return None, str(exc)
    if not k.launched:
        return k, f"status {k.status}"
    return k, None


def _window(trial: Trial, k: Kinematics, theta0: float, window: TrialWindow) -> Optional[PreparedTrial]:
    step = max(1, int(round(k.fps / window.sample_hz)))
    t, th, om = k.t_s, k.theta_rad - k.theta_rest_rad + theta0, k.theta_dot_rad_s
    win = (t >= k.t_onset_s - window.pre_onset_s) & (t <= k.t_launch_s + window.launch_margin_s)
    rate = t <= k.t_launch_s - window.rate_guard_s
    idx = np.flatnonzero(win)[::step]
    if idx.size < window.min_frames:
        return None
    nan = math.nan
    return PreparedTrial(trial_id=trial.trial_id, profile_id=trial.profile_id, spec=trial.profile, kin=k,
                         t=t[idx], theta=th[idx], omega=om[idx], rate_mask=rate[idx],
                         t_full=t[win], theta_full=th[win], omega_full=om[win], rate_mask_full=rate[win],
                         t_trigger_s=nan if trial.t_trigger_s is None else float(trial.t_trigger_s),
                         t_trigger_sd_s=nan if trial.t_trigger_sd_s is None else float(trial.t_trigger_sd_s))


def prepare_trials(dataset: Dataset, params, window: TrialWindow = TrialWindow(), *,
                   preprocess: PreprocessConfig = PreprocessConfig(),
                   offsets: Optional[Mapping[str, float]] = None, startup: bool = True) -> PreparedTrials:
    """Windows and start-up trigger offsets of every usable launched trial of ``dataset`` (module notes).

    Parameters
    ----------
    dataset : Dataset
        A loaded dataset (:func:`sysid.data.dataset.load_dataset`).
    params : CatapultParams
        The model's parameters: ``leg.theta0`` for the rest correction, all of them for the
        start-up simulation.
    window : TrialWindow
        Which frames enter.
    preprocess : PreprocessConfig
        Settings of :func:`sysid.data.preprocess.process_trial` (and of the onset threshold).
    offsets : mapping or None
        ``{trial_id: offset [s]}`` known already (a fit report's); they replace the start-up
        estimate of those trials.
    startup : bool
        Estimate the other trials' offsets by the start-up simulation (False: they stay NaN).

    Returns
    -------
    PreparedTrials
        Possibly with no trial (each caller words its own error); nothing is raised for a bad trial.
    """
    theta0 = float(params.leg.theta0)
    trials, skipped = [], []
    for tr in dataset.trials:
        k, why = _kinematics(tr, preprocess)
        if why is None:
            prepared = _window(tr, k, theta0, window)
            if prepared is not None:
                trials.append(prepared)
                continue
            why = "too few frames between onset and launch"
        skipped.append(SkippedTrial(tr.trial_id, tr.profile_id, why))
    out = PreparedTrials(root=Path(dataset.root), trials=tuple(trials), skipped=tuple(skipped),
                         n_rejected=len(dataset.rejected), theta0=theta0, window=window, preprocess=preprocess)
    given = {str(k): float(v) for k, v in (offsets or {}).items() if v is not None}
    # a synchronised trigger is the offset (unless the caller gives one)
    given = {**{p.trial_id: p.t_trigger_s for p in out.trials if p.synced}, **given}
    need = [p for p in out.trials if p.trial_id not in given]
    if startup and need:
        from sysid.model.rotor import RotorModel
        from sysid.solver.dense import DenseRows
        from sysid.solver.simulator import simulate
        from sysid.model.profiles import batch_profile
        import torch

        with torch.no_grad():
            res = simulate(RotorModel(), params, batch_profile([p.spec for p in need]), dense=True, t_end=out.t_end,
                           throw=False)
        est = onset_offsets(need, DenseRows(res, theta0), 0, out.t_end, preprocess)
        given = {**{p.trial_id: float(o) for p, o in zip(need, est)}, **given}
    return out.with_offsets(given)


def onset_offsets(trials: Sequence[PreparedTrial], rows, base: int, t_end: float,
                  preprocess: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """Detected onset minus the simulated time to turn by the same threshold (module notes, step 3).

    Parameters
    ----------
    trials : sequence of PreparedTrial
        ``K`` trials; trial ``k`` was simulated in row ``base + k`` of ``rows``.
    rows : DenseRows
        The dense simulation (:class:`sysid.solver.dense.DenseRows`), at rest at ``rows.theta0``.
    t_end : float
        The grid spans ``[0, t_end]`` [s] (:attr:`PreparedTrials.t_end`).

    Returns
    -------
    ndarray, shape (K,)
        Trigger offsets [s] (camera time of the command start); a row that never crosses the
        threshold counts its crossing at 0.
    """
    out = np.zeros(len(trials))
    tq = np.linspace(0.0, t_end, STARTUP_GRID)
    for k, p in enumerate(trials):
        thr = max(preprocess.onset_sigmas * p.kin.noise_rad, preprocess.onset_min_rad)
        th, _, _ = rows.eval(base + k, tq)
        above = np.flatnonzero(th - rows.theta0 > thr)
        out[k] = p.kin.t_onset_s - (tq[above[0]] if above.size else 0.0)
    return out


# ---------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class DatasetSummary:
    """Per-trial launch summary of a dataset folder (:func:`summarize_dataset`).

    Attributes
    ----------
    dataset : str
        The folder as given.
    synthetic : bool
        Recorded by the virtual rig.
    trials : tuple of dict
        Per loaded trial: ``trial_id``, ``profile_id``, ``kind`` (command kind or None),
        ``n_frames``, ``launched``, ``status`` (``launched``/``stuck``/``no_launch``, or
        ``not preprocessed: <why>``; absent without a command), ``omega_launch_rad_s`` and
        ``t_launch_s`` (None unless launched), ``launch_flag`` (None, or the one-line message of
        :func:`inconsistent_launches`).
    rejected : tuple of str
        The loader's rejections.
    warnings : tuple of str
        The loader's warnings, then one line per flagged launch.
    sources : tuple of dict
        Per folder, its provenance (:meth:`sysid.data.sources.DatasetSource.to_dict`: name, path,
        synthetic or not, README line, counts).
    """

    dataset: str
    synthetic: bool
    trials: tuple[dict, ...]
    rejected: tuple[str, ...]
    warnings: tuple[str, ...]
    sources: tuple[dict, ...] = ()

    @property
    def n_launched(self) -> int:
        return sum(bool(r["launched"]) for r in self.trials)

    @property
    def launch_rates(self) -> list[float]:
        """Recorded launch rates [rad/s] of the launched trials."""
        return [r["omega_launch_rad_s"] for r in self.trials if r["launched"]]

    def to_dict(self) -> dict:
        """The summary as a JSON-ready dict (counts, range of launch rates, per profile, per trial)."""
        rows, omegas = list(self.trials), self.launch_rates
        profiles = sorted({r["profile_id"] for r in rows})
        per_profile = []
        for p in profiles:
            mine = [r for r in rows if r["profile_id"] == p]
            w = [r["omega_launch_rad_s"] for r in mine if r["launched"]]
            per_profile.append({"profile_id": p, "n_trials": len(mine), "n_launched": sum(r["launched"] for r in mine),
                                "omega_launch_median_rad_s": float(np.median(w)) if w else None,
                                "omega_launch_mean_rad_s": float(np.mean(w)) if w else None,
                                "n_launch_flags": sum(r.get("launch_flag") is not None for r in mine)})
        return {
            "dataset": self.dataset, "synthetic": self.synthetic,
            "n_profiles": len(profiles), "n_trials": len(rows), "n_rejected": len(self.rejected),
            "rejected": list(self.rejected), "n_launched": self.n_launched,
            "n_frames": int(sum(r["n_frames"] for r in rows)),
            "omega_launch_min_rad_s": min(omegas) if omegas else None,
            "omega_launch_max_rad_s": max(omegas) if omegas else None,
            "profiles": per_profile, "trials": [dict(r) for r in rows], "warnings": list(self.warnings),
            "launch_flags": [r["launch_flag"] for r in rows if r.get("launch_flag") is not None],
            "sources": [dict(src) for src in self.sources],
        }


def summarize_dataset(dataset: Union[str, Path, Sequence[Union[str, Path]]], *,
                      preprocess: PreprocessConfig = PreprocessConfig(), progress: bool = False) -> DatasetSummary:
    """Load ``dataset`` and preprocess every trial to summarise its launches (:class:`DatasetSummary`).

    ``dataset`` may be several folders (:func:`sysid.data.sources.load_datasets`: ids
    ``<folder name>/<id>``, one :attr:`DatasetSummary.sources` entry per folder). The loader's
    :class:`~sysid.data.dataset.DatasetWarning` are collected into the summary, not shown. A
    folder with no usable trial gives an empty summary (the caller words the error).
    """
    from sysid.data.sources import load_datasets

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        ds = load_datasets(dataset, progress=progress)
    items = ds.trials
    if progress:
        import sys

        from tqdm import tqdm

        items = tqdm(items, desc="data: preprocess", unit="trial", file=sys.stderr, leave=False)
    rows: list[dict[str, Any]] = []
    after: dict[str, float] = {}
    for tr in items:
        row: dict[str, Any] = {"trial_id": tr.trial_id, "profile_id": tr.profile_id,
                               "kind": tr.profile.kind if tr.profile else None, "n_frames": tr.n_frames,
                               "launched": False, "omega_launch_rad_s": None, "t_launch_s": None, "launch_flag": None}
        if tr.profile is not None:
            k, why = _kinematics(tr, preprocess)
            if k is None:
                row["status"] = f"not preprocessed: {why}"
            else:
                row["launched"] = bool(k.launched)
                row["status"] = str(k.status)
                if k.launched:
                    row["omega_launch_rad_s"] = float(k.omega_launch_rad_s)
                    row["t_launch_s"] = float(k.t_launch_s)
                    after[tr.trial_id] = float(k.t_launch_s - k.t_onset_s)
        rows.append(row)
    flags = inconsistent_launches([{**r, "launch_after_onset_s": after[r["trial_id"]]} for r in rows if r["launched"]])
    for f in flags:
        next(r for r in rows if r["trial_id"] == f["trial_id"])["launch_flag"] = f["message"]
    name = str(dataset) if isinstance(dataset, (str, Path)) else " + ".join(map(str, dataset))
    return DatasetSummary(dataset=name, synthetic=bool(ds.synthetic), trials=tuple(rows),
                          rejected=tuple(str(r) for r in ds.rejected),
                          warnings=tuple(str(w.message) for w in caught) + tuple(f["message"] for f in flags),
                          sources=tuple(src.to_dict() for src in ds.sources))
