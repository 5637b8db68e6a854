"""Rounds that learn from recordings of the exported table: the measured outcomes, the correction, the loop.

A table exported by one pipeline run is recorded (on the hardware, or on the virtual rig:
:mod:`sysid.synth.plan`) into a dataset folder that carries the plan's ``plan.csv``
(:mod:`learned.deploy.record_plan`). The next run, given that folder besides the base data
(``--dataset base --dataset recordings``), corrects every target from its own recorded outcome,
keeping the models of the base folders (``rounds.retrain: false``, the default) or refitting and
retraining on both (``true``; a recorded trial of a table then weighs ``rounds.recording_weight``
base trials in the fit and the residual's loss: they are the very profiles the table plays):

**The recorded outcome** (:func:`recorded_outcomes`, the ``recorded`` stage): per planned profile
the mean and standard deviation over its launched trials of the launch rate (the launch detector
of :mod:`sysid.data.launch`) and of the launch time after the command start (the detected launch
in camera time minus the manifest's synchronised ``t_trigger_s``; without one the fit's trigger
offset of that trial). The standard deviation over a profile's trials is the rig's repeatability.

**The correction** (:mod:`learned.orchestration.correction`): every target is re-aimed by the
model's error on its own recording, ``aim = model + L (target - recorded)`` (``L``: the learning
gains ``rounds.learning_gain_*``; at 1, ``target - (recorded - model)``), and its knots are solved
from its recorded knots (iterative learning control on the knots).

**The loop** (:func:`run_rounds`, ``learned.pipeline --rounds N``): round ``k`` is a whole
pipeline run in ``RUN/round<k>`` on the base folders plus the recordings of rounds ``1 .. k - 1`` (with
``rounds.retrain: false``, the default, the round keeps the round before's models, fitted and trained on
the base folders, and only corrects the targets: a minute instead of a full run); its table
(``round<k>/export/record``) is recorded on the virtual rig of the base data's ``truth.json`` into
``RUN/recordings/round<k>`` (3 trials a profile by default, the trigger synchronised) for round
``k + 1`` (the last round's too: its spread is the rig's repeatability in the loop's report). Every round resumes like a single run (the engine's stage folders); a recordings folder
whose ``plan.csv`` matches its round's plan is kept. ``RUN/report.json`` / ``report.html``
(:mod:`learned.orchestration.round_report`) compare the rounds' closed loops.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from sysid._errors import InputError

__all__ = ["recorded_outcomes", "repeatability", "finite_or_none", "run_rounds", "RECORDED_FILE", "ROUND_DIR",
           "RECORDINGS_DIR"]

RECORDED_FILE = "recorded.json"
ROUND_DIR = "round{k}"
RECORDINGS_DIR = "recordings"


# ============================================================================ the recorded outcomes
def _plan_rows(root: Path) -> list[dict]:
    from sysid.data.sources import PLAN_FILE

    with open(root / PLAN_FILE, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    need = ("profile_id", "target_omega_rad_s", "target_t_launch_s")
    for i, r in enumerate(rows):
        for c in need:
            try:
                float(r[c]) if c != "profile_id" else r[c]
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{root / PLAN_FILE}: line {i + 2}: no valid {c}") from None
    return rows


def finite_or_none(v) -> Optional[float]:
    """``float(v)`` when it is a finite number, else None (JSON-ready cells of the loop's records)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def recorded_outcomes(roots: Sequence[Path], offsets: Optional[Mapping[str, float]] = None,
                      fizzle_rad_s: Optional[float] = 15.0) -> list[dict]:
    """Per planned profile of every folder in ``roots`` that has a ``plan.csv``: target, knots, recorded outcome.

    Parameters
    ----------
    roots
        The run's dataset folders (those without a plan are passed over).
    offsets
        ``{trial id: trigger offset [s]}`` (a fit's ``offsets_s``; ids namespaced as the run's
        dataset names them) for trials without a synchronised trigger.
    fizzle_rad_s
        A trial whose detected launch rate is further than this from its profile's target
        (``rounds.max_move_rad_s``) fizzled (the leg stuck mid-stroke and the detector read a crawl):
        it counts as not launched, so a profile with one fizzled trial of three keeps the mean and
        spread of the two that launched (None: every detected launch counts).

    Returns
    -------
    list of dict
        ``folder, profile_id, index, target_omega_rad_s, target_t_launch_s, aim_omega_rad_s,
        aim_t_launch_s, knot_dt_s, knots_N, n_trials, n_launched, omega_mean_rad_s, omega_sd_rad_s,
        t_mean_s, t_sd_s`` (means and standard deviations over the launched trials, fizzles not
        counted; None where none launched, sd None with fewer than 2).
    """
    from sysid.data.dataset import DatasetWarning, load_dataset
    from sysid.data.preprocess import process_trial
    from sysid.data.sources import PLAN_FILE, namespaced

    several = len(roots) > 1
    out: list[dict] = []
    for root in roots:
        root = Path(root)
        if not (root / PLAN_FILE).is_file():
            continue
        name = root.resolve().name if several else ""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)
            ds = load_dataset(root)
        for r in _plan_rows(root):
            pid = r["profile_id"]
            trials = ds.by_profile(pid)
            w, t = [], []
            for tr in trials:
                try:
                    k = process_trial(tr)
                except InputError:
                    continue
                if not k.launched:
                    continue
                if fizzle_rad_s is not None and abs(float(k.omega_launch_rad_s) - float(r["target_omega_rad_s"])) > fizzle_rad_s:
                    continue
                w.append(float(k.omega_launch_rad_s))
                trig = tr.t_trigger_s
                if trig is None and offsets:
                    trig = offsets.get(namespaced(name, tr.trial_id))
                if trig is not None:
                    t.append(float(k.t_launch_s) - float(trig))
            spec = trials[0].profile if trials else None
            tw, tt = float(r["target_omega_rad_s"]), float(r["target_t_launch_s"])
            out.append({
                "folder": str(root), "profile_id": namespaced(name, pid), "index": finite_or_none(r.get("index")),
                "target_omega_rad_s": tw, "target_t_launch_s": tt,
                "aim_omega_rad_s": finite_or_none(r.get("aim_omega_rad_s")) or tw, "aim_t_launch_s": finite_or_none(r.get("aim_t_launch_s")) or tt,
                "knot_dt_s": None if spec is None else float(spec.knot_dt_s),
                "knots_N": None if spec is None else [float(v) for v in spec.knots_N],
                "n_trials": len(trials), "n_launched": len(w),
                "omega_mean_rad_s": float(np.mean(w)) if w else None,
                "omega_sd_rad_s": float(np.std(w, ddof=1)) if len(w) > 1 else None,
                "t_mean_s": float(np.mean(t)) if t else None,
                "t_sd_s": float(np.std(t, ddof=1)) if len(t) > 1 else None,
            })
    return out


def repeatability(rows: Sequence[Mapping]) -> dict:
    """The rig's repeatability: median over the recorded profiles of the per-profile sd of omega [rad/s] and t [s]."""
    sw = [r["omega_sd_rad_s"] for r in rows if r.get("omega_sd_rad_s") is not None]
    st = [r["t_sd_s"] for r in rows if r.get("t_sd_s") is not None]
    return {"omega_sd_median_rad_s": float(np.median(sw)) if sw else None,
            "t_sd_median_s": float(np.median(st)) if st else None, "n_profiles": len(sw)}


# ============================================================================ the loop
def _same_plan(plan_dir: Path, rec: Path) -> bool:
    from sysid.data.format import MANIFEST
    from sysid.data.sources import PLAN_FILE

    try:
        return ((rec / MANIFEST).is_file() and (rec / PLAN_FILE).read_bytes() == (plan_dir / PLAN_FILE).read_bytes())
    except OSError:
        return False


#: The stages a round that does not retrain takes from the round before (they see the base folders only).
MODEL_STAGES = ("data", "fit", "residual", "reachable", "inverse", "inverse_physics")


def _carry_models(prev: Path, run_dir: Path) -> None:
    """Copy the model stages' folders of ``prev`` into ``run_dir`` where it has none (the engine then checks
    their hashes: a copy that does not match its inputs is redone)."""
    import shutil

    for name in MODEL_STAGES:
        src, dst = prev / name, run_dir / name
        if src.is_dir() and not dst.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copytree(src, dst, symlinks=True)


def run_rounds(datasets: Sequence[Path], out: Path, config: Path, settings: Mapping[str, Any], n_rounds: int, *,
               resume: bool = False, progress: bool = True, log: Callable[[str], None] = print) -> list[dict]:
    """Run ``n_rounds`` rounds of the loop (module notes) into ``out``; returns one summary per round.

    Raises
    ------
    InputError
        No ``truth.json`` in the base folders (the loop records on their virtual rig), or a round
        that exported no table to record.
    """
    import time

    from sysid.synth.plan import record_plan, rig_from_truth

    from learned.deploy.record_plan import RECORD_DIR
    from learned.orchestration.engine import Pipeline
    from learned.orchestration.report import retire_report, write_report
    from learned.orchestration.stages import build_stages, rig_truth

    truth = rig_truth(datasets)
    if truth is None:
        raise InputError("--rounds: the base datasets have no truth.json: the loop records on a virtual rig "
                         "(with real recordings, run one round per pipeline run)")
    params, rig = rig_from_truth(truth, "--rounds: truth")
    out = Path(out)
    rounds: list[dict] = []
    recordings: list[Path] = []                  # every round's, oldest first: a fizzle falls back to earlier knots
    seed = int(settings["rounds"]["seed"])
    for k in range(1, int(n_rounds) + 1):
        run_dir = out / ROUND_DIR.format(k=k)
        roots = list(datasets) + recordings
        stages = build_stages(roots if len(roots) > 1 else roots[0], config, settings)
        keep = k > 1 and not settings["rounds"]["retrain"]
        if keep:                                 # the models of the round before, unchanged: resumed, not redone
            _carry_models(out / ROUND_DIR.format(k=k - 1), run_dir)
        retire_report(run_dir)
        t0 = time.perf_counter()
        results = Pipeline(stages, run_dir, resume=resume or keep, progress=progress).run()
        wall = time.perf_counter() - t0
        write_report(run_dir, results, settings=settings, dataset=roots if len(roots) > 1 else roots[0], config=config,
                     total_wall_s=wall)
        log(f"round {k}: {run_dir} ({wall:.0f} s)")
        rounds.append({"round": k, "run_dir": str(run_dir), "datasets": [str(r) for r in roots], "wall_s": wall})
        # every round's table is recorded, the last one's too: its recordings measure the rig's repeatability
        plan = run_dir / "export" / RECORD_DIR
        if not plan.is_dir():
            raise InputError(f"--rounds: round {k} wrote no recording plan ({plan})")
        rec = out / RECORDINGS_DIR / ROUND_DIR.format(k=k)
        if not (resume and _same_plan(plan, rec)):
            t1 = time.perf_counter()
            record_plan(plan, rec, params=params, settings=rig, seed=seed + k, progress=progress,
                        command=f"learned.pipeline --rounds: round {k}'s table on the rig of {truth}")
            log(f"recorded round {k}'s table on the virtual rig: {rec} ({time.perf_counter() - t1:.0f} s)")
        rounds[-1]["recordings"] = str(rec)
        recordings.append(rec)
    return rounds


def read_json(p: Path) -> Optional[dict]:
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError):
        return None
