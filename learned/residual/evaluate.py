"""Evaluation of a residual checkpoint: physics-only against hybrid model, per profile.

The library of ``python -m learned.evaluate`` (:mod:`learned.evaluate` parses the arguments):
:func:`evaluate_checkpoint` (or :func:`evaluate` on a loaded system) returns an
:class:`EvaluationReport`, whose :meth:`~EvaluationReport.write` writes the run folder.

The checkpoint (written by ``python -m learned.train``) is read with
``torch.load(weights_only=True)``: the :class:`~learned.residual.system.ResidualSystem` is rebuilt from its
saved hyper-parameters and ``state_dict`` (nothing else is unpickled). Every launched trial of the
dataset (any folder in the ``datasets/README.md`` format; prepared by
:func:`sysid.data.trials.prepare_trials`, the trial fit's preparation: a bad trial is skipped and
named in ``skipped_trials``) is simulated once with the physics-only
model (:class:`sysid.model.rotor.RotorModel`) and once with the hybrid model (one batched simulation
each), from the command start; the trigger offset of a trial is the data module's (the onset-based
estimate, or the training run's ``fit_report`` when the dataset is the training one), refined per
model by the training's offset search (``offset_search_s``), so that each model is scored at its
best alignment, as ``sysid.fit`` does with its fitted offsets.

Metric (the paper's Fig. 6, as in ``sysid.fit``): per profile, the largest angle error over its
trials' frames from ``pre_onset_s`` before the onset to the launch, and the largest rate error up
to ``rate_guard_s`` before the launch (every recorded frame, no decimation); and the largest
launch-rate and launch-time errors: the recorded launch (the hinge fit of :mod:`sysid.data.preprocess`)
against the simulated launch event (camera time: offset plus the aligned shift; null where the
model does not launch within the recorded window).

Split: when the dataset is the one the checkpoint was trained on, the training run's profile split
is rebuilt (``split`` is ``train`` or ``val``); on any other dataset every profile is ``test``
(never seen). ``regimes`` holds, for ``low`` (launch speed below 80 rad/s: the median of the
profile's recorded launch rates) and ``high``, the medians
over the **held-out** profiles (``val``/``test``) of the per-profile errors for ``physics`` and
``hybrid`` and their ratio (hybrid / physics); ``regimes_all_profiles`` the same over every profile.

Outputs, written together (atomic): ``OUT/report.json`` and ``OUT/errors.png`` (per-profile
errors against launch speed, physics against hybrid). ``OUT`` must be new or empty unless
``force``, and outside the dataset. Errors are one line naming the parameter (``dataset: ...``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sysid._cli import AtomicOutputs, check_run_folder, json_ready
from sysid._errors import InputError
from sysid.data.dataset import DatasetWarning
from sysid.data.sources import load_datasets
from sysid.data.trials import TrialWindow, prepare_trials
from sysid.model.rotor import RotorModel
from sysid.solver.dense import sample_trajectory
from sysid.solver.simulator import simulate
from sysid.model.profiles import batch_profile

from learned.residual.checkpoint import load_checkpoint
from learned.residual.data import (TrialDataModule, collate_trials, dataset_folders, read_fit_offsets, resolve_path,
                                   trial_item)
from learned.residual.system import ResidualSystem

__all__ = ["EvaluationReport", "REGIME_SPLIT_RAD_S", "evaluate", "evaluate_checkpoint", "load_checkpoint",
           "plot_errors"]

REGIME_SPLIT_RAD_S = 80.0
_METRICS = ("max_angle_error_rad", "max_omega_error_rad_s", "max_launch_omega_error_rad_s", "max_launch_time_error_s")
_DM_KEYS = ("pre_onset_s", "rate_guard_s", "sample_hz", "launch_margin_s", "split_seed", "split", "val_fraction",
            "val_profiles", "fit_report", "physics", "friction_law", "dataset", "batch_size")


# ---------------------------------------------------------------------------- data
def _same_folder(a: str | Path | list | None, b: Path | list) -> bool:
    """Whether ``a`` (the training run's ``data.dataset``) names the same folder(s) as ``b``, in order."""
    if not a:
        return False
    try:
        return [p.resolve() for p in dataset_folders(a)] == [p.resolve() for p in dataset_folders(b)]
    except OSError:
        return False


def _load_trials(root: Path | list, system: ResidualSystem, dm_hp: dict, trained_here: bool) -> tuple[list[dict], list[dict], dict]:
    """Launched trials at full frame rate with their offsets; ``(items, skipped, split)``."""
    kw = {k: dm_hp[k] for k in _DM_KEYS if k in dm_hp}
    window = TrialWindow(sample_hz=float(kw.get("sample_hz", 1000.0)), pre_onset_s=float(kw.get("pre_onset_s", 0.005)),
                         rate_guard_s=float(kw.get("rate_guard_s", 0.002)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        ds = load_datasets(dataset_folders(root))
    # trigger offsets: the data module's rule (fit report of the training run only on its own dataset)
    report = kw.get("fit_report") if trained_here else None
    if report and not resolve_path(report).is_file():
        report = None
    prepared = prepare_trials(ds, system.params, window, preprocess=TrialDataModule().preprocess,
                              offsets=read_fit_offsets(report))
    skipped = prepared.skipped_dicts()
    if not prepared.trials:
        raise InputError(f"dataset: {root}: no usable (launched) trial to evaluate ({len(skipped)} skipped: "
                         f"{prepared.first_skip_reason()})")
    items = [trial_item(p, full=True) for p in prepared.trials]
    # the training run's profile split, rebuilt on its own dataset
    profiles = sorted({it["profile_id"] for it in items})
    split = {p: "test" for p in profiles}
    if trained_here:
        try:
            tdm = TrialDataModule(**{**{k: v for k, v in kw.items() if k != "batch_size"},
                                     "dataset": [str(p) for p in dataset_folders(root)] if isinstance(root, list)
                                     else str(root),
                                     "physics": system.hparams.physics})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")          # its skipped trials are this report's
                tdm.setup("fit")
            split = {p: ("val" if p in tdm.val_profiles_ else "train") for p in profiles}
        except (ValueError, FileNotFoundError, TypeError):
            pass   # cannot rebuild the split: every profile counts as unseen
    return items, skipped, split


# ---------------------------------------------------------------------------- evaluation
def _trial_errors(system: ResidualSystem, model, batch: dict) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per-trial max angle and rate errors ``(B,)`` of one batched simulation of ``model``."""
    hp = system.hparams
    p = system.params.as_tensors(dtype=torch.float64)
    tq = batch["t"] - batch["offset"][:, None]
    t_end = float((tq * batch["mask_theta"]).max()) + 0.005 + float(hp.offset_search_s)
    with torch.no_grad():
        res = simulate(model, p, batch_profile(batch["specs"].specs), dt=hp.dt, t_end=t_end, dense=True,
                       max_events=hp.max_events, throw=False)
        tr = res.trajectory
        shift = system.align_offsets(tr, tq, batch)
        th, om = sample_trajectory(tr, tq - shift[:, None], system.theta0)
    mt, mo = batch["mask_theta"] > 0, batch["mask_omega"] > 0
    e_th = (batch["theta"] - th).abs()
    e_om = (batch["omega"] - om).abs()
    nan = torch.full_like(e_th, math.nan)
    # a non-finite simulated point makes the trial's error NaN (reported as null), never hidden
    e_th = torch.where(mt, torch.where(torch.isfinite(e_th), e_th, torch.full_like(e_th, math.inf)), torch.zeros_like(e_th))
    e_om = torch.where(mo, torch.where(torch.isfinite(e_om), e_om, torch.full_like(e_om, math.inf)), torch.zeros_like(e_om))
    a, w = e_th.max(1).values, e_om.max(1).values
    a = torch.where(torch.isinf(a), nan[:, 0], a)
    w = torch.where(torch.isinf(w), nan[:, 0], w)
    # the launch: recorded (hinge fit) against the simulated event, in camera time (NaN: no simulated launch)
    t_sim = res.t_launch + batch["offset"] + shift
    info = {"launched": res.launched.cpu().numpy(), "shift_s": shift.cpu().numpy(),
            "launch_omega_error": (batch["omega_launch"] - res.omega_launch).abs().cpu().numpy(),
            "launch_time_error": (batch["t_launch"] - t_sim).abs().cpu().numpy()}
    return a.cpu().numpy(), w.cpu().numpy(), info


def _nanmax(v: list[float]) -> float:
    arr = np.asarray(v, dtype=float)
    return math.nan if np.isnan(arr).any() else float(arr.max())


def _median(v: list[float]) -> float | None:
    arr = np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
    return float(np.median(arr)) if arr.size else None


def _regimes(profiles: list[dict]) -> dict:
    out = {}
    for name, sel in (("low", lambda w: w < REGIME_SPLIT_RAD_S), ("high", lambda w: w >= REGIME_SPLIT_RAD_S)):
        P = [p for p in profiles if sel(p["launch_omega_rad_s"])]
        d: dict[str, Any] = {"n_profiles": len(P), "profiles": [p["profile_id"] for p in P]}
        for model in ("physics", "hybrid"):
            d[model] = {m: _median([p[model][m] for p in P]) for m in _METRICS}
        d["ratio_hybrid_over_physics"] = {
            m: (d["hybrid"][m] / d["physics"][m] if d["hybrid"][m] is not None and d["physics"][m] else None)
            for m in _METRICS}
        out[name] = d
    out["split_launch_omega_rad_s"] = REGIME_SPLIT_RAD_S
    return out


def evaluate(system: ResidualSystem, dm_hp: dict, dataset: str | Path) -> "EvaluationReport":
    """The report (module notes) of ``system`` on the dataset folder ``dataset``.

    ``dm_hp`` are the training data module's hyper-parameters (:func:`load_checkpoint`): its
    window, its fit report and its profile split. Raises :class:`~sysid.InputError` (one line,
    naming ``dataset``) for a folder without a manifest or without a usable launched trial.
    """
    folders = [Path(dataset)] if isinstance(dataset, (str, Path)) else [Path(d) for d in dataset]
    for root in folders:
        if not (root / "manifest.csv").is_file():
            raise InputError(f"dataset: {root} has no manifest.csv (a dataset folder is expected)")
    root = folders[0]
    trained_here = _same_folder(dm_hp.get("dataset"), folders)
    items, skipped, split = _load_trials(folders if len(folders) > 1 else root, system, dm_hp, trained_here)
    batch = collate_trials(items)
    a_p, w_p, info_p = _trial_errors(system, RotorModel(), batch)
    a_h, w_h, info_h = _trial_errors(system, system.hybrid, batch)
    by: dict[str, dict] = {}
    for i, it in enumerate(items):
        d = by.setdefault(it["profile_id"], {"omegas": [], "ids": [], **{k: [] for k in
                                                                        ("a_p", "w_p", "a_h", "w_h", "lw_p", "lt_p", "lw_h", "lt_h")}})
        d["omegas"].append(it["omega_launch"])
        d["ids"].append(it["trial_id"])
        d["a_p"].append(a_p[i]), d["w_p"].append(w_p[i]), d["a_h"].append(a_h[i]), d["w_h"].append(w_h[i])
        for m, inf in (("p", info_p), ("h", info_h)):
            d[f"lw_{m}"].append(inf["launch_omega_error"][i]), d[f"lt_{m}"].append(inf["launch_time_error"][i])
    profiles = []
    for pid, d in by.items():
        # median over the trials, as the stratified split: one trial that stalls mid-stroke (the detector's
        # first deceleration, e.g. k06_t1 of virtual-rig-v2 at 5 rad/s) must not move a profile's regime
        w = float(np.median(d["omegas"]))
        profiles.append({"profile_id": pid, "split": split[pid],
                         "regime": "low" if w < REGIME_SPLIT_RAD_S else "high",
                         "launch_omega_rad_s": w, "n_trials": len(d["ids"]),
                         **{name: {"max_angle_error_rad": _nanmax(d[f"a_{m}"]), "max_omega_error_rad_s": _nanmax(d[f"w_{m}"]),
                                   "max_launch_omega_error_rad_s": _nanmax(d[f"lw_{m}"]),
                                   "max_launch_time_error_s": _nanmax(d[f"lt_{m}"])}
                            for name, m in (("physics", "p"), ("hybrid", "h"))}})
    profiles.sort(key=lambda p: p["launch_omega_rad_s"])
    held = [p for p in profiles if p["split"] != "train"]
    return EvaluationReport({
        "dataset": str(dataset) if len(folders) == 1 else [str(f) for f in folders],
        "trained_on_this_dataset": trained_here,
        "n_trials": len(items),
        "skipped_trials": skipped,
        "held_out_profiles": [p["profile_id"] for p in held],
        "metric": ("per profile: max |theta error| [rad] over its trials from pre_onset_s before the onset to the "
                   "launch, and max |theta_dot error| [rad/s] up to rate_guard_s before the launch; each model at "
                   "its best trigger offset within +-offset_search_s"),
        "profiles": profiles,
        "regimes": _regimes(held),
        "regimes_all_profiles": _regimes(profiles),
        "trials": [{"trial_id": it["trial_id"], "profile_id": it["profile_id"], "offset_s": it["offset"],
                    **{name: {"max_angle_error_rad": float(a[i]), "max_omega_error_rad_s": float(w[i]),
                              "launched": bool(inf["launched"][i]), "offset_shift_s": float(inf["shift_s"][i]),
                              "launch_omega_error_rad_s": float(inf["launch_omega_error"][i]),
                              "launch_time_error_s": float(inf["launch_time_error"][i])}
                       for name, a, w, inf in (("physics", a_p, w_p, info_p), ("hybrid", a_h, w_h, info_h))}}
                   for i, it in enumerate(items)],
    }, dataset_dir=root)


def evaluate_checkpoint(checkpoint: str | Path, dataset: str | Path) -> "EvaluationReport":
    """:func:`evaluate` of the checkpoint file ``checkpoint`` (read by :func:`load_checkpoint`), which the report names."""
    system, dm_hp = load_checkpoint(checkpoint)
    return evaluate(system, dm_hp, dataset).with_checkpoint(checkpoint)


@dataclass(frozen=True, eq=False)
class EvaluationReport(Mapping):
    """The evaluation's report (module notes), read like the dict ``report.json`` holds.

    Attributes
    ----------
    data : dict
        ``dataset``, ``trained_on_this_dataset``, ``n_trials``, ``skipped_trials``,
        ``held_out_profiles``, ``metric``, ``profiles``, ``regimes``, ``regimes_all_profiles``,
        ``trials`` and, from :func:`evaluate_checkpoint`, ``checkpoint``.
    dataset_dir : Path
        The evaluated dataset folder (never written).
    """

    data: dict
    dataset_dir: Path

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def to_dict(self) -> dict:
        """A copy of :attr:`data`."""
        return dict(self.data)

    def with_checkpoint(self, checkpoint: str | Path) -> "EvaluationReport":
        """A copy that names the evaluated checkpoint file."""
        return dataclasses.replace(self, data={**self.data, "checkpoint": str(checkpoint)})

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        """Write ``report.json`` and ``errors.png`` into ``out_dir`` together; returns the files.

        Raises :class:`~sysid.InputError` when ``out_dir`` lies inside the dataset, or exists and
        is not empty unless ``force``.
        """
        out = Path(out_dir)
        check_run_folder(out, self.dataset_dir, force=force, tool="evaluation", out_name="out_dir",
                         force_name="force=True")
        text = json.dumps(json_ready(self.data), indent=2, allow_nan=False) + "\n"
        with AtomicOutputs() as ao:
            ao.stage(out / "report.json", lambda p: p.write_text(text), "report.json")
            ao.stage(out / "errors.png", lambda p: plot_errors(self.data, p), "errors.png")
        return [out / "report.json", out / "errors.png"]

    def summary(self) -> str:
        """One line: profiles, trials, and per regime the held-out medians of both models ("-" where none is finite)."""
        def num(v, fmt: str) -> str:
            return "-" if v is None or not math.isfinite(v) else format(v, fmt)

        parts = []
        for name in ("low", "high"):
            r = self.data["regimes"][name]
            if r["n_profiles"]:
                lw = {m: r[m]["max_launch_omega_error_rad_s"] for m in ("physics", "hybrid")}
                parts.append(f"{name} ({r['n_profiles']} held-out profiles): median max angle error physics "
                             f"{num(r['physics']['max_angle_error_rad'], '.4g')} rad, hybrid "
                             f"{num(r['hybrid']['max_angle_error_rad'], '.4g')} rad"
                             + (f", launch rate physics {num(lw['physics'], '.3g')} rad/s, hybrid "
                                f"{num(lw['hybrid'], '.3g')} rad/s" if None not in lw.values() else ""))
        return (f"{len(self.data['profiles'])} profiles, {self.data['n_trials']} trials; "
                + ("; ".join(parts) or "no held-out profile"))


# ---------------------------------------------------------------------------- outputs
def plot_errors(report: dict, path) -> None:
    """Per-profile errors against launch speed, physics (red) against hybrid (blue)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P = report["profiles"]
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.2))
    for a, key, lab in ((ax[0], "max_angle_error_rad", "max angle error [rad]"),
                        (ax[1], "max_omega_error_rad_s", "max rate error [rad/s]"),
                        (ax[2], "max_launch_omega_error_rad_s", "max launch-rate error [rad/s]")):
        for model, c, mk in (("physics", "tab:red", "o"), ("hybrid", "tab:blue", "s")):
            for held, fill in ((True, True), (False, False)):
                S = [p for p in P if (p["split"] != "train") == held and p[model][key] is not None
                     and math.isfinite(p[model][key])]
                if not S:
                    continue
                a.scatter([p["launch_omega_rad_s"] for p in S], [p[model][key] for p in S], marker=mk,
                          facecolors=c if fill else "none", edgecolors=c,
                          label=f"{model} ({'held out' if held else 'train'})")
        for p in P:
            if p["physics"][key] is not None and p["hybrid"][key] is not None:
                a.plot([p["launch_omega_rad_s"]] * 2, [p["physics"][key], p["hybrid"][key]], c="gray", lw=0.6, zorder=0)
        a.axvline(REGIME_SPLIT_RAD_S, ls="--", c="gray")
        a.set_yscale("log")
        a.set_xlabel("recorded launch speed [rad/s]")
        a.set_ylabel(lab)
        a.legend(fontsize=7)
    fig.suptitle("model error per profile: physics-only vs hybrid (filled: held-out profiles)")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)
