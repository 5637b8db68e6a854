"""``python -m learned.pipeline``: dataset to firmware in one resumable run (issue 9).

Usage::

    python -m learned.pipeline --dataset DIR [--config configs/catapult.yaml] --out RUN_DIR
        [--resume] [--force] [--settings configs/pipeline.yaml] [--preset tiny] [--no-progress]

Stages (each in its own folder of ``RUN_DIR``; see :func:`build_stages`)::

    data/             load and check the trials -> summary.json
    fit/              python -m sysid.fit -> params.yaml, report.json (estimates, intervals, regimes)
    residual/         learned.train (residual network on the fitted physics) + learned.evaluate
    reachable/        reachable set of the fitted model and the export grid (grid.json)
    inverse/          learned.train_inverse on the hybrid model (fitted physics + residual)
    inverse_physics/  the same on the physics-only model
    export/           learned.export of inverse/ -> profiles.h/.csv/.json, report.txt
    export_physics/   learned.export of inverse_physics/
    firmware/         the project's firmware/ sketch + export/profiles.h, BUILD.txt, build.sh
                      (built when avr-gcc is installed)
    closed_loop/      learned.closed_loop: both tables replayed on the dataset's virtual rig
                      (truth.json; the ONLY stage that reads it; skipped without one)

then ``RUN_DIR/report.json`` and ``RUN_DIR/report.html`` (:mod:`learned.orchestration.report`).

Resume machinery (:class:`Pipeline`)
------------------------------------
* A stage's **input hash** is the SHA-256 of its name, its settings (canonical JSON), the bytes of
  its input files (dataset manifest and trial files, config, ...) and the output hashes of the
  stages it depends on.
* A stage runs in a temporary sibling folder ``RUN_DIR/.<name>.tmp-<pid>``; its ``stage.json``
  (input hash, SHA-256 of every output file, wall time, summary) is written there last,
  atomically, and the folder is then renamed into place. A stage that raises leaves no folder
  and no ``stage.json`` (the temporary folder is removed; one left by a killed process is removed
  on the next start). When a stage starts, the ``stage.json`` of every stage downstream of it is
  removed first, so a run killed later never leaves a dependent that a later run would trust.
* ``--resume`` skips a stage whose ``stage.json`` records the current input hash and whose output
  files still have their recorded hashes; anything else (missing, corrupt, changed input or
  settings) reruns that stage and every stage that depends on it.
* Without ``--resume`` a non-empty ``RUN_DIR`` is refused unless ``--force`` (then every stage
  reruns).

Bad input (missing dataset, unreadable settings, unknown setting): exit status 2 and one line
``error: ...`` naming the file or field (:func:`sysid._cli.run_cli`).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import yaml

from sysid._cli import ArgumentParser, AtomicOutputs, json_ready, run_cli
from sysid._errors import InputError

__all__ = ["Stage", "StageContext", "StageResult", "Pipeline", "DEFAULT_SETTINGS", "load_settings",
           "build_stages", "file_sha256", "main", "build_parser", "STAGE_FILE", "REPO_ROOT"]

PROG = "python -m learned.pipeline"
STAGE_FILE = "stage.json"
REPO_ROOT = Path(__file__).resolve().parents[2]
_TMP_MARK, _OLD_MARK = ".tmp-", ".old-"

#: Stage being run right now (its name; None outside a stage): lets tests audit who reads what.
ACTIVE_STAGE: Optional[str] = None


# ============================================================================ hashing
def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _canonical(obj: Any) -> str:
    return json.dumps(json_ready(obj), sort_keys=True, separators=(",", ":"), default=str)


def _folder_hashes(root: Path) -> dict[str, str]:
    """``{relative posix path: sha256}`` of every file under ``root`` except ``stage.json``."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            rel = p.relative_to(root).as_posix()
            if rel != STAGE_FILE:
                out[rel] = file_sha256(p)
    return out


def _outputs_hash(outputs: Mapping[str, str]) -> str:
    return hashlib.sha256(_canonical(dict(sorted(outputs.items()))).encode()).hexdigest()


# ============================================================================ stages
@dataclass(frozen=True)
class Stage:
    """One step of the pipeline.

    Parameters
    ----------
    name : str
        Folder name inside the run folder (letters, digits, ``_``).
    run : callable
        ``run(ctx) -> dict | None``: writes its outputs under ``ctx.out`` (a temporary folder) and
        returns a JSON-ready summary (kept in ``stage.json``).
    deps : tuple of str
        Stages whose outputs it reads (they must come earlier).
    inputs : callable or sequence
        External input files, as ``(label, path)`` pairs (or a callable returning them); their
        bytes enter the input hash. ``label`` names the file independently of where it lies.
    settings : mapping
        Settings of this stage (enter the input hash).
    """

    name: str
    run: Callable[["StageContext"], Optional[dict]]
    deps: tuple[str, ...] = ()
    inputs: Any = ()
    settings: Mapping[str, Any] = field(default_factory=dict)

    def input_files(self) -> list[tuple[str, Path]]:
        items = self.inputs() if callable(self.inputs) else self.inputs
        return [(str(label), Path(path)) for label, path in items]


@dataclass
class StageContext:
    """What a running stage sees: its temporary output folder and its upstream stages' folders."""

    name: str
    out: Path
    run_dir: Path
    settings: Mapping[str, Any]
    progress: bool
    records: dict[str, dict]

    def dep(self, name: str) -> Path:
        """Final folder of an upstream stage."""
        return self.run_dir / name

    def record(self, name: str) -> dict:
        """``stage.json`` content of an upstream stage."""
        return self.records[name]

    def log(self, message: str) -> None:
        sys.stderr.write(f"[{self.name}] {message}\n")
        sys.stderr.flush()


@dataclass
class StageResult:
    name: str
    status: str          # "ran" or "skipped"
    wall_time_s: float
    record: dict
    reason: str = ""


class Pipeline:
    """Runs :class:`Stage` objects in order, with content-hash resume (module notes).

    Parameters
    ----------
    stages : sequence of Stage
        In dependency order.
    run_dir : path
        The run folder.
    resume : bool
        Skip stages whose ``stage.json`` matches their input hash and outputs.
    progress : bool
        tqdm bar over the stages (stderr).
    """

    def __init__(self, stages: Sequence[Stage], run_dir: str | os.PathLike, *, resume: bool = False,
                 progress: bool = True):
        names: list[str] = []
        for st in stages:
            if not st.name or not st.name.replace("_", "").isalnum():
                raise ValueError(f"Pipeline: bad stage name {st.name!r}")
            if st.name in names:
                raise ValueError(f"Pipeline: stage {st.name!r} twice")
            for d in st.deps:
                if d not in names:
                    raise ValueError(f"Pipeline: stage {st.name!r} depends on {d!r}, which does not come before it")
            names.append(st.name)
        self.stages = list(stages)
        self.run_dir = Path(run_dir)
        self.resume = bool(resume)
        self.progress = bool(progress)

    # ------------------------------------------------------------------ helpers
    def _dependents(self, name: str) -> list[str]:
        out, frontier = [], {name}
        for st in self.stages:
            if frontier & set(st.deps):
                out.append(st.name)
                frontier.add(st.name)
        return out

    def input_hash(self, stage: Stage, records: Mapping[str, dict]) -> tuple[str, dict]:
        files = {}
        for label, path in stage.input_files():
            if not path.is_file():
                raise InputError(f"{stage.name}: input file {str(path)!r} ({label}) does not exist")
            files[label] = file_sha256(path)
        doc = {"stage": stage.name, "settings": dict(stage.settings), "files": files,
               "upstream": {d: records[d]["outputs_hash"] for d in stage.deps}}
        return hashlib.sha256(_canonical(doc).encode()).hexdigest(), files

    def read_record(self, name: str) -> Optional[dict]:
        p = self.run_dir / name / STAGE_FILE
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        return rec if isinstance(rec, dict) else None

    def verify(self, name: str, rec: Optional[dict], input_hash: str) -> str:
        """Why the finished stage ``name`` cannot be trusted ('' when it can)."""
        if rec is None:
            return "not done"
        if rec.get("input_hash") != input_hash:
            return "inputs changed"
        outputs = rec.get("outputs")
        if not isinstance(outputs, dict):
            return "stage.json without outputs"
        folder = self.run_dir / name
        for rel, sha in outputs.items():
            p = folder / rel
            if not p.is_file():
                return f"output {rel} missing"
            if file_sha256(p) != sha:
                return f"output {rel} changed"
        return ""

    def _clean_temporaries(self) -> None:
        if not self.run_dir.is_dir():
            return
        for p in self.run_dir.iterdir():
            if p.name.startswith(".") and (_TMP_MARK in p.name or _OLD_MARK in p.name) and p.is_dir():
                shutil.rmtree(p, ignore_errors=True)

    def _invalidate(self, names: Sequence[str]) -> None:
        for n in names:
            with contextlib.suppress(FileNotFoundError):
                (self.run_dir / n / STAGE_FILE).unlink()

    # ------------------------------------------------------------------ run
    def run(self) -> list[StageResult]:
        """Run (or skip) every stage in order; returns one :class:`StageResult` per stage."""
        global ACTIVE_STAGE
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._clean_temporaries()
        records: dict[str, dict] = {}
        rerun: set[str] = set()
        results: list[StageResult] = []
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(self.stages), desc="pipeline", unit="stage", file=sys.stderr, leave=True)
        try:
            for st in self.stages:
                if bar is not None:
                    bar.set_description(f"pipeline: {st.name}")
                ih, files = self.input_hash(st, records)
                reason = ""
                if not self.resume:
                    reason = "no --resume"
                elif rerun & set(st.deps):
                    reason = "upstream rerun"
                else:
                    reason = self.verify(st.name, self.read_record(st.name), ih)
                if not reason:
                    rec = self.read_record(st.name)
                    records[st.name] = rec
                    results.append(StageResult(st.name, "skipped", float(rec.get("wall_time_s", 0.0)), rec))
                    sys.stderr.write(f"[pipeline] {st.name}: up to date, skipped\n")
                else:
                    sys.stderr.write(f"[pipeline] {st.name}: running ({reason})\n")
                    self._invalidate([st.name, *self._dependents(st.name)])
                    ACTIVE_STAGE = st.name
                    try:
                        rec = self._run_one(st, ih, files, records)
                    finally:
                        ACTIVE_STAGE = None
                    records[st.name] = rec
                    rerun.add(st.name)
                    results.append(StageResult(st.name, "ran", rec["wall_time_s"], rec, reason))
                    sys.stderr.write(f"[pipeline] {st.name}: done in {rec['wall_time_s']:.1f} s\n")
                sys.stderr.flush()
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return results

    def _run_one(self, st: Stage, ih: str, files: dict, records: dict) -> dict:
        final = self.run_dir / st.name
        tmp = self.run_dir / f".{st.name}{_TMP_MARK}{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            ctx = StageContext(st.name, tmp, self.run_dir, st.settings, self.progress, records)
            summary = st.run(ctx) or {}
            wall = time.perf_counter() - t0
            outputs = _folder_hashes(tmp)
            rec = {"stage": st.name, "input_hash": ih, "inputs": files, "upstream": list(st.deps),
                   "settings": dict(st.settings), "outputs": outputs, "outputs_hash": _outputs_hash(outputs),
                   "wall_time_s": wall, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "summary": summary}
            text = json.dumps(json_ready(rec), indent=1, allow_nan=False) + "\n"
            with AtomicOutputs() as ao:                      # written last, atomically
                ao.stage(tmp / STAGE_FILE, lambda p: p.write_text(text), STAGE_FILE)
            old = None
            if final.exists():
                old = self.run_dir / f".{st.name}{_OLD_MARK}{os.getpid()}"
                os.replace(final, old)
            os.replace(tmp, final)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return json.loads((final / STAGE_FILE).read_text())


# ============================================================================ settings
#: Every setting and its default (configs/pipeline.yaml mirrors it; presets override parts).
DEFAULT_SETTINGS: dict[str, Any] = {
    "seed": 0,
    "fit": {"exclude_below": None, "starts": 2, "fit": None, "friction": None, "extra_args": []},
    "residual": {"max_epochs": 30, "extra_args": []},
    "inverse": {"max_epochs": 30, "extra_args": [], "physics_variant": True},
    "reachable": {"n_t": 8, "max_iter": 25, "continuation_rounds": 1},
    "grid": {"n_omega": 8, "n_t": 8, "omega_margin_rad_s": 0.5, "t_margin_s": 0.002},
    "export": {"extra_args": []},
    "firmware": {"build": True, "make_timeout_s": 300},
    "closed_loop": {"variations": 3, "seed": 0, "split_rad_s": 80.0},
}


def _merge(base: dict, over: Mapping, where: str, schema: Mapping) -> dict:
    out = copy.deepcopy(base)
    for key, val in over.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in schema:
            raise InputError(f"unknown setting {name!r} (known: {', '.join(sorted(map(str, schema)))})")
        ref = schema[key]
        if isinstance(ref, dict):
            if not isinstance(val, Mapping):
                raise InputError(f"setting {name!r} must be a mapping, got {type(val).__name__}")
            out[key] = _merge(out[key], val, name, ref)
            continue
        if isinstance(ref, bool):
            ok = isinstance(val, bool)
        elif isinstance(ref, int):
            ok = isinstance(val, int) and not isinstance(val, bool)
        elif isinstance(ref, float):
            ok = isinstance(val, (int, float)) and not isinstance(val, bool) and math.isfinite(val)
        elif isinstance(ref, list):
            ok = isinstance(val, list) and all(isinstance(v, (str, int, float)) for v in val)
        else:                                   # None default: anything scalar, or null
            ok = val is None or isinstance(val, (str, int, float))
        if not ok:
            raise InputError(f"setting {name!r} has the wrong type ({val!r}; default {ref!r})")
        out[key] = val
    return out


def load_settings(path: str | os.PathLike | None, preset: Optional[str] = None) -> dict:
    """Settings: :data:`DEFAULT_SETTINGS`, then the file's top level, then ``presets[preset]``.

    Raises :class:`~sysid.InputError` naming the file and the field on any problem.
    """
    data: dict = {}
    src = "settings"
    if path is not None:
        src = str(path)
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except FileNotFoundError:
            raise InputError(f"--settings: {src} does not exist") from None
        except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:
            raise InputError(f"--settings: cannot read {src} ({str(exc).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise InputError(f"--settings: {src}: expected a mapping at the top level")
    presets = data.pop("presets", {}) or {}
    if not isinstance(presets, dict):
        raise InputError(f"--settings: {src}: 'presets' must be a mapping of name -> settings")
    try:
        out = _merge(DEFAULT_SETTINGS, data, "", DEFAULT_SETTINGS)
        if preset is not None:
            if preset not in presets:
                raise InputError(f"--preset: {preset!r} is not a preset of {src} (presets: "
                                 f"{', '.join(map(str, presets)) or 'none'})")
            if not isinstance(presets[preset], dict):
                raise InputError(f"presets.{preset} must be a mapping")
            out = _merge(out, presets[preset], "", DEFAULT_SETTINGS)
    except InputError as exc:
        raise InputError(f"--settings: {src}: {exc}") from None
    for grp, key, lo in (("residual", "max_epochs", 1), ("inverse", "max_epochs", 1), ("reachable", "n_t", 2),
                         ("grid", "n_omega", 1), ("grid", "n_t", 1), ("fit", "starts", 1),
                         ("closed_loop", "variations", 0)):
        if out[grp][key] < lo:
            raise InputError(f"--settings: {src}: {grp}.{key} must be >= {lo}, got {out[grp][key]}")
    return out


# ============================================================================ stage bodies
def _dataset_files(root: Path) -> list[tuple[str, Path]]:
    """The manifest and every trial table it lists (never ``truth.json``)."""
    from sysid.data.format import MANIFEST, read_manifest

    man = read_manifest(root)
    items = [(f"dataset/{MANIFEST}", root / MANIFEST)]
    for f in man["file"].tolist():
        p = root / str(f)
        if p.is_file():                    # a missing table is the loader's (reported) rejection
            items.append((f"dataset/{f}", p))
    return items


def _quiet(enabled: bool):
    """Redirect stdout of the tools we call into stderr (stdout stays ours)."""
    return contextlib.redirect_stdout(sys.stderr)


def _stage_data(dataset: Path):
    def run(ctx: StageContext) -> dict:
        from sysid.data.dataset import DatasetWarning, load_dataset
        from sysid.data.preprocess import PreprocessConfig, process_trial

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DatasetWarning)
            ds = load_dataset(dataset, progress=ctx.progress)
        if not ds.trials:
            raise InputError(f"--dataset: {dataset}: no usable trial ({len(ds.rejected)} rejected: "
                             f"{ds.rejected[0] if ds.rejected else 'empty manifest'})")
        rows, omegas = [], []
        items = ds.trials
        if ctx.progress:
            from tqdm import tqdm

            items = tqdm(items, desc="data: preprocess", unit="trial", file=sys.stderr, leave=False)
        for tr in items:
            row = {"trial_id": tr.trial_id, "profile_id": tr.profile_id, "kind": tr.profile.kind if tr.profile else None,
                   "n_frames": tr.n_frames, "launched": False, "omega_launch_rad_s": None, "t_launch_s": None}
            if tr.profile is not None:
                try:
                    k = process_trial(tr, PreprocessConfig())
                    row["launched"] = bool(k.launched)
                    row["status"] = str(k.status)
                    if k.launched:
                        row["omega_launch_rad_s"] = float(k.omega_launch_rad_s)
                        omegas.append(float(k.omega_launch_rad_s))
                except InputError as exc:
                    row["status"] = f"not preprocessed: {exc}"
            rows.append(row)
        profiles = sorted({r["profile_id"] for r in rows})
        summary = {
            "dataset": str(dataset), "synthetic": ds.synthetic,
            "n_profiles": len(profiles), "n_trials": len(ds.trials), "n_rejected": len(ds.rejected),
            "rejected": [str(r) for r in ds.rejected], "n_launched": sum(r["launched"] for r in rows),
            "n_frames": int(sum(r["n_frames"] for r in rows)),
            "omega_launch_min_rad_s": min(omegas) if omegas else None,
            "omega_launch_max_rad_s": max(omegas) if omegas else None,
            "profiles": [{"profile_id": p, "n_trials": sum(r["profile_id"] == p for r in rows),
                          "n_launched": sum(r["launched"] for r in rows if r["profile_id"] == p),
                          "omega_launch_mean_rad_s": (float(np.mean(v)) if (v := [r["omega_launch_rad_s"] for r in rows
                                                      if r["profile_id"] == p and r["launched"]]) else None)}
                         for p in profiles],
            "trials": rows, "warnings": [str(w.message) for w in caught],
        }
        (ctx.out / "summary.json").write_text(json.dumps(json_ready(summary), indent=1, allow_nan=False) + "\n")
        return {k: summary[k] for k in ("n_profiles", "n_trials", "n_rejected", "n_launched", "n_frames",
                                        "omega_launch_min_rad_s", "omega_launch_max_rad_s")}
    return run


def _stage_fit(dataset: Path, config: Path):
    def run(ctx: StageContext) -> dict:
        from sysid import fit as sfit
        s = ctx.settings
        argv = ["--dataset", str(dataset), "--config", str(config), "--out", str(ctx.out), "--force",
                "--starts", str(s["starts"])]
        if s["exclude_below"] is not None:
            argv += ["--exclude-below", str(s["exclude_below"])]
        if s["fit"]:
            argv += ["--fit", str(s["fit"])]
        if s["friction"]:
            argv += ["--friction", str(s["friction"])]
        argv += [str(a) for a in s["extra_args"]]
        with _quiet(True):
            status = sfit.main(argv)
        rep = json.loads((ctx.out / "report.json").read_text())
        if status not in (0, None):
            ctx.log(f"warning: the fit did not converge ({rep.get('message')}); continuing with its parameters")
        return {"converged": bool(rep.get("converged")), "cost": rep.get("cost"),
                "estimates": rep.get("estimates"), "regime": (rep.get("regime") or {}).get("summary")}
    return run


def _best_checkpoint(cli, root: Path) -> Path:
    cb = cli.trainer.checkpoint_callback
    best = getattr(cb, "best_model_path", "") if cb is not None else ""
    if not best:
        best = getattr(cb, "last_model_path", "") if cb is not None else ""
    if not best or not Path(best).is_file():
        cands = sorted(root.rglob("*.ckpt"))
        if not cands:
            raise RuntimeError(f"no checkpoint was written under {root}")
        best = str(cands[-1])
    return Path(best)


def _trainer_args(ctx: StageContext, epochs: int, seed: int) -> list[str]:
    return ["--trainer.default_root_dir", str(ctx.out), "--trainer.max_epochs", str(int(epochs)),
            "--seed_everything", str(int(seed)),
            "--trainer.enable_progress_bar", "true" if ctx.progress else "false"]


def _stage_residual(dataset: Path, seed: int):
    def run(ctx: StageContext) -> dict:
        from learned import evaluate as lev
        from learned.train import cli_main

        fit = ctx.dep("fit")
        argv = ["--data.dataset", str(dataset), "--model.physics", str(fit / "params.yaml"),
                "--data.fit_report", str(fit / "report.json"), *_trainer_args(ctx, ctx.settings["max_epochs"], seed),
                *[str(a) for a in ctx.settings["extra_args"]]]
        with _quiet(True):
            cli = cli_main(argv)
            ckpt = _best_checkpoint(cli, ctx.out)
            status = lev.main(["--checkpoint", str(ckpt), "--dataset", str(dataset), "--out",
                               str(ctx.out / "evaluate"), "--force"])
        if status not in (0, None):
            raise RuntimeError(f"learned.evaluate exited with status {status}")
        ev = json.loads((ctx.out / "evaluate" / "report.json").read_text())
        rel = ckpt.resolve().relative_to(ctx.out.resolve()).as_posix()
        res = {"checkpoint": rel, "best_score": _num(getattr(cli.trainer.checkpoint_callback, "best_model_score", None)),
               "epochs_run": int(cli.trainer.current_epoch)}
        (ctx.out / "result.json").write_text(json.dumps(json_ready(res), indent=1) + "\n")
        return {**res, "regimes": ev.get("regimes")}
    return run


def _num(v) -> Optional[float]:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _stage_reachable():
    def run(ctx: StageContext) -> dict:
        from sysid.model.params import load_params
        from sysid.control.reachable import reachable_set
        from sysid.model.rotor import RotorModel

        s = ctx.settings
        params = load_params(ctx.dep("fit") / "params.yaml")
        t0 = time.perf_counter()
        # a first coarse pass for the range of launch times, then the boundary on the settings' grid
        rs = reachable_set(RotorModel(), params, np.linspace(0.03, 0.15, int(s["n_t"])), fizzle=False,
                           max_iter=int(s["max_iter"]), continuation_rounds=int(s["continuation_rounds"]),
                           extend=True, progress=ctx.progress)
        g = s["grid"]
        tn = [t for t, a, b in zip(rs.t, rs.omega_min, rs.omega_max) if np.isfinite(a) and np.isfinite(b)]
        t_lo = float(rs.t_fastest) + g["t_margin_s"]
        t_hi = float(max(tn)) if tn else float(rs.t_latest)
        # the player brakes after the last knot: launches must come before the knot horizon
        from sysid.control.shooting import DEFAULT_HORIZON

        t_hi = min(t_hi, float(rs.t_latest), float(DEFAULT_HORIZON)) - g["t_margin_s"]
        w_lo = float(np.nanmin(rs.omega_min)) + g["omega_margin_rad_s"]
        w_hi = float(np.nanmax(rs.omega_max)) - g["omega_margin_rad_s"]
        if not (t_hi > t_lo and w_hi > w_lo):
            raise RuntimeError(f"reachable set too small for a grid (t {t_lo:.4f}..{t_hi:.4f} s, "
                               f"omega {w_lo:.2f}..{w_hi:.2f} rad/s)")
        ws = np.linspace(w_lo, w_hi, int(g["n_omega"]))
        ts = np.linspace(t_lo, t_hi, int(g["n_t"]))
        W, T = np.meshgrid(ws, ts, indexing="ij")
        inside = rs.contains(W, T)
        grid = {"omega_lo_rad_s": w_lo, "omega_hi_rad_s": w_hi, "n_omega": int(g["n_omega"]),
                "t_lo_s": t_lo, "t_hi_s": t_hi, "n_t": int(g["n_t"]),
                "args": [f"{w_lo:.6g}", f"{w_hi:.6g}", str(int(g["n_omega"])), f"{t_lo:.6g}", f"{t_hi:.6g}",
                         str(int(g["n_t"]))],
                "n_targets": int(W.size), "n_inside": int(inside.sum()),
                "targets": [{"omega_rad_s": float(w), "t_launch_s": float(t), "reachable": bool(c)}
                            for w, t, c in zip(W.ravel(), T.ravel(), inside.ravel())]}
        (ctx.out / "reachable.csv").write_text(rs.csv_text())
        (ctx.out / "summary.json").write_text(json.dumps(json_ready(rs.summary()), indent=1, allow_nan=False) + "\n")
        (ctx.out / "grid.json").write_text(json.dumps(json_ready(grid), indent=1, allow_nan=False) + "\n")
        return {"wall_time_s": time.perf_counter() - t0, "grid": {k: v for k, v in grid.items() if k != "targets"},
                "omega_min_rad_s": _num(np.nanmin(rs.omega_min)), "omega_max_rad_s": _num(np.nanmax(rs.omega_max)),
                "t_fastest_s": float(rs.t_fastest), "t_latest_s": float(rs.t_latest)}
    return run


def _stage_inverse(hybrid: bool, seed: int):
    def run(ctx: StageContext) -> dict:
        from learned.train_inverse import cli_main

        argv = ["--model.physics", str(ctx.dep("fit") / "params.yaml")]
        if hybrid:
            res = json.loads((ctx.dep("residual") / "result.json").read_text())
            argv += ["--model.hybrid", str(ctx.dep("residual") / res["checkpoint"])]
        argv += _trainer_args(ctx, ctx.settings["max_epochs"], seed)
        if not ctx.progress:
            argv += ["--data.progress", "false"]
        argv += [str(a) for a in ctx.settings["extra_args"]]
        with _quiet(True):
            cli = cli_main(argv)
        ckpt = _best_checkpoint(cli, ctx.out)
        rel = ckpt.resolve().relative_to(ctx.out.resolve()).as_posix()
        out = {"checkpoint": rel, "hybrid": hybrid,
               "best_score": _num(getattr(cli.trainer.checkpoint_callback, "best_model_score", None)),
               "epochs_run": int(cli.trainer.current_epoch)}
        (ctx.out / "result.json").write_text(json.dumps(json_ready(out), indent=1) + "\n")
        return out
    return run


def _stage_export(inverse: str):
    def run(ctx: StageContext) -> dict:
        from learned.deploy import export as lex
        res = json.loads((ctx.dep(inverse) / "result.json").read_text())
        grid = json.loads((ctx.dep("reachable") / "grid.json").read_text())
        argv = ["--checkpoint", str(ctx.dep(inverse) / res["checkpoint"]), "--config",
                str(ctx.dep("fit") / "params.yaml"), "--grid", *grid["args"], "--out", str(ctx.out), "--force",
                "--no-progress", *[str(a) for a in ctx.settings["extra_args"]]]
        with _quiet(True):
            status = lex.main(argv)
        if status not in (0, None):
            raise RuntimeError(f"learned.export exited with status {status}")
        table = json.loads((ctx.out / "profiles.json").read_text())
        return {"n_profiles": len(table.get("profiles", [])), "n_left_out": len(table.get("left_out", [])),
                "model_hash": table.get("model_hash"), "knot_dt_s": table.get("knot_dt_s"),
                "newtons_per_count": table.get("newtons_per_count")}
    return run


def _firmware_files() -> list[tuple[str, Path]]:
    root = REPO_ROOT / "firmware"
    if not root.is_dir():
        return []
    skip = {".o", ".elf", ".hex", ".a", ".d", ".map", ".lst"}
    return [(f"firmware/{p.relative_to(root).as_posix()}", p) for p in sorted(root.rglob("*"))
            if p.is_file() and p.suffix not in skip and "build" not in p.relative_to(root).parts]


def _stage_firmware():
    def run(ctx: StageContext) -> dict:
        src = REPO_ROOT / "firmware"
        dst = ctx.out / "firmware"
        header = ctx.dep("export") / "profiles.h"
        if not src.is_dir():
            note = f"the project has no firmware/ folder ({src}); only profiles.h is copied"
            dst.mkdir()
            shutil.copy2(header, dst / "profiles.h")
            (ctx.out / "BUILD.txt").write_text(f"{note}\n")
            ctx.log(note)
            return {"built": False, "note": note}
        for label, p in _firmware_files():
            q = ctx.out / label
            q.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, q)
        shutil.copy2(header, ctx.out / "profiles.h")
        cmd = "make -C firmware PROFILES=../profiles.h"
        (ctx.out / "build.sh").write_text("#!/bin/sh\n# builds the sketch with the exported table (needs avr-gcc)\n"
                                          "set -e\ncd \"$(dirname \"$0\")\"\n" + cmd + "\n")
        os.chmod(ctx.out / "build.sh", 0o755)
        lines = [f"build command (from this folder): {cmd}", "the table: profiles.h (from export/)"]
        info: dict[str, Any] = {"built": False, "command": cmd}
        if not ctx.settings["build"]:
            info["note"] = "build disabled in the settings"
        elif shutil.which("avr-gcc") is None:
            info["note"] = "avr-gcc is not installed: not built (apt-get install gcc-avr avr-libc binutils-avr)"
        else:
            proc = subprocess.run(["make", "-C", "firmware", "PROFILES=../profiles.h"], cwd=ctx.out,
                                  capture_output=True, text=True, timeout=ctx.settings["make_timeout_s"])
            (ctx.out / "build.log").write_text(proc.stdout + proc.stderr)
            info["make_status"] = proc.returncode
            if proc.returncode != 0:
                info["note"] = f"make failed (status {proc.returncode}); see build.log"
            else:
                info["built"] = True
                info.update(_avr_size(ctx.out / "firmware"))
        lines.append(info.get("note", "built: " + ", ".join(f"{k}={v}" for k, v in info.items()
                                                         if k.endswith("_bytes"))))
        (ctx.out / "BUILD.txt").write_text("\n".join(lines) + "\n")
        ctx.log(lines[-1])
        return info
    return run


def _avr_size(folder: Path) -> dict:
    """Flash / RAM use of the (newest) ELF under ``folder`` (avr-size, Berkeley format)."""
    elfs = sorted(folder.rglob("*.elf"), key=lambda p: p.stat().st_mtime)
    if not elfs or shutil.which("avr-size") is None:
        return {"size_note": "no ELF or no avr-size"}
    out = subprocess.run(["avr-size", "-B", str(elfs[-1])], capture_output=True, text=True).stdout.splitlines()
    try:
        text, data, bss = (int(v) for v in out[1].split()[:3])
    except (IndexError, ValueError):
        return {"size_note": "avr-size output not understood"}
    for p in sorted(folder.rglob("*")):       # build outputs are not part of the stage's record
        if p.suffix in (".o", ".d", ".a") and p.is_file():
            p.unlink()
    return {"elf": elfs[-1].name, "flash_bytes": text + data, "ram_bytes": data + bss}


def _stage_closed_loop(dataset: Path):
    def run(ctx: StageContext) -> dict:
        from learned.deploy.closed_loop import run_closed_loop

        truth = dataset / "truth.json"
        if not truth.is_file():
            note = f"{dataset} has no truth.json (not a virtual-rig dataset): closed-loop check skipped"
            (ctx.out / "closed_loop.json").write_text(json.dumps({"skipped": True, "note": note}, indent=1) + "\n")
            ctx.log(note)
            return {"skipped": True, "note": note}
        tables = {"physics": ctx.dep("export_physics") / "profiles.json", "hybrid": ctx.dep("export") / "profiles.json"}
        s = ctx.settings
        rep = run_closed_loop(tables, truth, ctx.out, variations=s["variations"], seed=s["seed"],
                              split_rad_s=s["split_rad_s"], progress=ctx.progress)
        return {"skipped": False, "closed_loop": {k: v["all"] for k, v in rep["closed_loop"].items()},
                "play_check": rep.get("play_check")}
    return run


def build_stages(dataset: Path, config: Path, settings: Mapping[str, Any]) -> list[Stage]:
    """The pipeline's stages for ``dataset`` and ``config`` (module notes)."""
    ds_files = lambda: _dataset_files(dataset)                                   # noqa: E731
    cfg = [("config", config)]
    seed = int(settings["seed"])
    res_cfg = REPO_ROOT / "configs" / "residual.yaml"
    inv_cfg = REPO_ROOT / "configs" / "inverse.yaml"
    res_in = [("configs/residual.yaml", res_cfg)] if res_cfg.is_file() else []
    inv_in = lambda: [("configs/inverse.yaml", inv_cfg)] if inv_cfg.is_file() else []   # noqa: E731
    truth = lambda: [("dataset/truth.json", dataset / "truth.json")] if (dataset / "truth.json").is_file() else []  # noqa: E731
    stages = [
        Stage("data", _stage_data(dataset), (), ds_files, {}),
        Stage("fit", _stage_fit(dataset, config), ("data",), lambda: ds_files() + cfg, settings["fit"]),
        Stage("residual", _stage_residual(dataset, seed), ("fit",), lambda: ds_files() + res_in,
              {**settings["residual"], "seed": seed}),
        Stage("reachable", _stage_reachable(), ("fit",), (), {**settings["reachable"], "grid": settings["grid"]}),
        Stage("inverse", _stage_inverse(True, seed), ("fit", "residual"), inv_in,
              {k: v for k, v in settings["inverse"].items() if k != "physics_variant"} | {"seed": seed}),
    ]
    tables = ["export"]
    if settings["inverse"]["physics_variant"]:
        stages.append(Stage("inverse_physics", _stage_inverse(False, seed), ("fit",), inv_in,
                            {k: v for k, v in settings["inverse"].items() if k != "physics_variant"} | {"seed": seed}))
    stages.append(Stage("export", _stage_export("inverse"), ("fit", "inverse", "reachable"), (), settings["export"]))
    if settings["inverse"]["physics_variant"]:
        stages.append(Stage("export_physics", _stage_export("inverse_physics"), ("fit", "inverse_physics", "reachable"),
                            (), settings["export"]))
        tables.append("export_physics")
    stages.append(Stage("firmware", _stage_firmware(), ("export",), _firmware_files, settings["firmware"]))
    if settings["inverse"]["physics_variant"]:
        stages.append(Stage("closed_loop", _stage_closed_loop(dataset), ("export", "export_physics"), truth,
                            settings["closed_loop"]))
    return stages


# ============================================================================ command line
def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m learned.pipeline``."""
    ap = ArgumentParser(prog=PROG, description="dataset -> fit -> residual -> inverse -> export -> firmware, "
                                               "resumable (learned/pipeline.py)")
    ap.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (manifest.csv)")
    ap.add_argument("--config", default=None, metavar="PATH", help="start parameters (default configs/catapult.yaml)")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder")
    ap.add_argument("--resume", action="store_true", help="skip stages whose inputs and outputs are unchanged")
    ap.add_argument("--force", action="store_true", help="run into an existing run folder (rerunning every stage)")
    ap.add_argument("--settings", default=str(REPO_ROOT / "configs" / "pipeline.yaml"), metavar="PATH",
                    help="pipeline settings (default configs/pipeline.yaml)")
    ap.add_argument("--preset", default=None, metavar="NAME", help="a preset of the settings file (e.g. tiny)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m learned.pipeline`` (module notes)."""
    from sysid.data.format import MANIFEST
    from sysid.model.params import default_config_path, load_params

    args = build_parser().parse_args(argv)
    settings = load_settings(args.settings, args.preset)
    dataset = Path(args.dataset).resolve()
    if not dataset.is_dir():
        raise InputError(f"--dataset: {args.dataset} is not a folder")
    if not (dataset / MANIFEST).is_file():
        raise InputError(f"--dataset: {args.dataset} has no {MANIFEST}")
    config = Path(args.config).resolve() if args.config is not None else default_config_path()
    load_params(config)                                   # ConfigError names the key
    run_dir = Path(args.out).resolve()
    if run_dir == dataset or dataset in run_dir.parents:
        raise InputError(f"--out: {args.out} is inside the dataset folder; the pipeline never writes into it")
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"--out: {args.out} exists and is not a folder")
    if run_dir.is_dir() and any(run_dir.iterdir()) and not (args.resume or args.force):
        raise InputError(f"--out: {args.out} exists; pass --resume to continue it or --force to redo it")
    stages = build_stages(dataset, config, settings)
    t0 = time.perf_counter()
    results = Pipeline(stages, run_dir, resume=args.resume, progress=not args.no_progress).run()
    total = time.perf_counter() - t0
    from learned.orchestration.report import write_report

    write_report(run_dir, results, settings=settings, dataset=dataset, config=config, total_wall_s=total)
    lines = ", ".join(f"{r.name} {r.status} {r.wall_time_s:.1f}s" for r in results)
    sys.stdout.write(f"wrote {run_dir}: {lines}; total {total:.1f} s\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
