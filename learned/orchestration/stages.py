"""The stages of ``python -m learned.pipeline``: dataset to firmware, each a composition of library calls.

Each stage writes into its own folder of the run (:mod:`learned.orchestration.engine` runs them,
hashes them and resumes them); :func:`build_stages` lists them with their inputs and settings::

    data/             the trials loaded and checked -> summary.json
    fit/              physics fit -> params.yaml, report.json (estimates, intervals, regimes)
    residual/         residual network on the fitted physics (learned.residual.training), its
                      evaluation (evaluate/), result.json (best checkpoint)
    reachable/        reachable set of the fitted model and the export grid inside it
                      (sysid.control.target_map.reachable_grid) -> reachable.csv, summary.json, grid.json
    inverse/          only with ``export.source: inverse``: the inverse model for the hybrid model
                      (fitted physics + residual), result.json
    inverse_physics/  the same for the physics-only model (with ``export.physics_table`` too)
    recorded/         only when a dataset folder records an earlier table (its plan.csv): per planned
                      profile the recorded mean and spread of its launch (learned.orchestration.rounds)
                      -> recorded.json
    export/           profile table of the hybrid model on the export grid (learned.deploy.export):
                      knots from the shooting solver on that model (``export.source: shooting``, the
                      default: its seed library is an amortised inverse, cold solves of the grid take
                      seconds) or from inverse/ -> profiles.h/.csv/.json, report.txt, and its
                      recording plan record/ (manifest.csv, plan.csv, README.md:
                      learned.deploy.record_plan); with recorded/ the grid is the plan's targets, each
                      re-aimed from its recorded outcome and solved from its recorded knots
                      (correction.json: how far the recordings moved each target)
    export_physics/   only with ``export.physics_table``: the same for the physics alone (no recording plan)
    firmware/         the project's firmware/ sketch + export/profiles.h, BUILD.txt, build.sh
                      (built when avr-gcc is installed)
    closed_loop/      the tables replayed on the dataset's virtual rig (learned.deploy.closed_loop;
                      truth.json, the ONLY stage that reads it; skipped without one)

A stage learns what an upstream stage produced from that stage's folder (``result.json``,
``grid.json``, ``params.yaml``): the folder is what a resumed run keeps.

The export grid is the reachable stage's grid with its bounds to 6 significant digits
(:meth:`sysid.control.targets.TargetGrid.rounded`: the numbers ``grid.json``'s ``args`` hold), so
that ``python -m learned.export --grid <args>`` rebuilds the same table. ``export.extra_args``
may hold ``--refine``, ``--pwm-hz HZ``, ``--supply-v V``, ``--tol-omega RAD_S`` and ``--tol-t S``
(:func:`export_options`), with their ``python -m learned.export`` meaning.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from sysid._cli import json_ready
from sysid._errors import InputError

from learned.orchestration.engine import Stage, StageContext
from learned.orchestration.settings import REPO_ROOT
from learned.orchestration.table_stages import _num, export_options, stage_export, stage_recorded

__all__ = ["build_stages", "export_options", "REPO_ROOT"]


def _dataset_files(roots: Sequence[Path]) -> list[tuple[str, Path]]:
    """Each folder's manifest, every trial table it lists and its recording plan (never ``truth.json``).

    Labels are ``dataset/<file>`` for one folder, ``dataset/<folder name>/<file>`` for several.
    """
    from sysid.data.format import MANIFEST, read_manifest
    from sysid.data.sources import PLAN_FILE

    items = []
    for root in roots:
        pre = "dataset/" if len(roots) == 1 else f"dataset/{root.name}/"
        man = read_manifest(root)
        items.append((f"{pre}{MANIFEST}", root / MANIFEST))
        for f in man["file"].tolist():
            p = root / str(f)
            if p.is_file():                    # a missing table is the loader's (reported) rejection
                items.append((f"{pre}{f}", p))
        if (root / PLAN_FILE).is_file():
            items.append((f"{pre}{PLAN_FILE}", root / PLAN_FILE))
    return items


def _arg(roots: Sequence[Path]):
    """One folder as a path, several as a list (what the library functions take)."""
    return roots[0] if len(roots) == 1 else list(roots)


def rig_truth(roots: Sequence[Path]) -> Optional[Path]:
    """The ``truth.json`` of the first folder that has one (a virtual rig's dataset), else None."""
    for root in roots:
        if (root / "truth.json").is_file():
            return root / "truth.json"
    return None


def _quiet(enabled: bool):
    """With ``enabled``, send what the called library code prints on stdout to stderr (stdout stays the
    command's); otherwise change nothing."""
    return contextlib.redirect_stdout(sys.stderr) if enabled else contextlib.nullcontext()


# ============================================================================ data
def _summarise_dataset(dataset, progress: bool) -> dict:
    """The data stage's ``summary.json`` (:func:`sysid.data.trials.summarize_dataset`; ``sources``: per folder)."""
    from sysid.data.trials import summarize_dataset

    summary = summarize_dataset(dataset, progress=progress)
    if not summary.trials:
        rejected = summary.rejected
        raise InputError(f"--dataset: {dataset}: no usable trial ({len(rejected)} rejected: "
                         f"{rejected[0] if rejected else 'empty manifest'})")
    return summary.to_dict()


def _stage_data(dataset: Path):
    def run(ctx: StageContext) -> dict:
        summary = _summarise_dataset(dataset, ctx.progress)
        (ctx.out / "summary.json").write_text(json.dumps(json_ready(summary), indent=1, allow_nan=False) + "\n")
        out = {k: summary[k] for k in ("n_profiles", "n_trials", "n_rejected", "n_launched", "n_frames",
                                       "omega_launch_min_rad_s", "omega_launch_max_rad_s")}
        return {**out, "sources": summary["sources"]}
    return run


# ============================================================================ fit
def _run_fit(dataset, config: Path, out: Path, s: Mapping[str, Any], log, progress: bool = False) -> dict:
    """Fit the physics into ``out`` (``params.yaml``, ``report.json``, figures); returns the stage summary.

    The stage's settings are :class:`sysid.identify.FitOptions`'s: ``fit`` (comma-separated names or
    null for the default set), ``friction``, ``exclude_below``, ``starts``.
    """
    from sysid.identify import DEFAULT_FIT, FitOptions, fit_dataset
    from sysid.model.params import load_params

    if s["extra_args"]:
        raise InputError(f"--settings: fit.extra_args {list(s['extra_args'])!r}: the fit stage takes its settings "
                         "as fit.fit, fit.friction, fit.exclude_below and fit.starts")
    names = tuple(n.strip() for n in str(s["fit"]).split(",") if n.strip()) if s["fit"] else DEFAULT_FIT
    options = FitOptions(fit=names, friction=s["friction"] or None, exclude_below=s["exclude_below"],
                         n_starts=int(s["starts"]), progress=progress, weights=dict(s.get("weights") or {}))
    outcome = fit_dataset(dataset, load_params(config), options, config=config)
    for w in outcome.warnings[:5]:
        log(f"warning: {w}")
    outcome.write(out, force=True)
    rep = outcome.report
    if not outcome.converged:
        log(f"warning: the fit did not converge ({rep.get('message')}); continuing with its parameters")
    return {"converged": bool(rep.get("converged")), "cost": rep.get("cost"),
            "estimates": rep.get("estimates"), "regime": (rep.get("regime") or {}).get("summary")}


def _stage_fit(dataset, config: Path):
    def run(ctx: StageContext) -> dict:
        return _run_fit(dataset, config, ctx.out, ctx.settings, ctx.log, ctx.progress)
    return run


# ============================================================================ residual
def _run_evaluate(checkpoint: Path, dataset, out: Path) -> dict:
    """Evaluate the residual checkpoint on the dataset into ``out``; returns its report."""
    from learned.residual.evaluate import evaluate_checkpoint

    report = evaluate_checkpoint(checkpoint, dataset)
    report.write(out, force=True)
    return json_ready(report.data)


def _stage_residual(dataset, seed: int):
    def run(ctx: StageContext) -> dict:
        from learned.residual.training import train_residual

        fit = ctx.dep("fit")
        with _quiet(True):
            tr = train_residual(root_dir=ctx.out, dataset=dataset, physics=fit / "params.yaml",
                                fit_report=fit / "report.json", max_epochs=ctx.settings["max_epochs"], seed=seed,
                                progress=ctx.progress, extra_args=ctx.settings["extra_args"],
                                weights=ctx.settings.get("weights") or None)
            ev = _run_evaluate(tr.checkpoint, dataset, ctx.out / "evaluate")
        res = {"checkpoint": tr.relative_checkpoint(), "best_score": tr.best_score, "epochs_run": tr.epochs_run}
        (ctx.out / "result.json").write_text(json.dumps(json_ready(res), indent=1) + "\n")
        return {**res, "regimes": ev.get("regimes")}
    return run


# ============================================================================ reachable set and export grid
def _stage_reachable():
    def run(ctx: StageContext) -> dict:
        from sysid.control.target_map import reachable_grid
        from sysid.model.params import load_params
        from sysid.model.rotor import RotorModel

        s, g = ctx.settings, ctx.settings["grid"]
        params = load_params(ctx.dep("fit") / "params.yaml")
        t0 = time.perf_counter()
        rg = reachable_grid(RotorModel(), params, n_search=int(s["n_t"]), n_omega=int(g["n_omega"]), n_t=int(g["n_t"]),
                            omega_margin=g["omega_margin_rad_s"], t_margin=g["t_margin_s"],
                            max_iter=int(s["max_iter"]), continuation_rounds=int(s["continuation_rounds"]),
                            progress=ctx.progress)
        rs, grid = rg.reachable_set, rg.to_dict()
        (ctx.out / "reachable.csv").write_text(rs.csv_text())
        (ctx.out / "summary.json").write_text(json.dumps(json_ready(rs.summary()), indent=1, allow_nan=False) + "\n")
        (ctx.out / "grid.json").write_text(json.dumps(json_ready(grid), indent=1, allow_nan=False) + "\n")
        return {"wall_time_s": time.perf_counter() - t0, "grid": {k: v for k, v in grid.items() if k != "targets"},
                "omega_min_rad_s": _num(np.nanmin(rs.omega_min)), "omega_max_rad_s": _num(np.nanmax(rs.omega_max)),
                "t_fastest_s": float(rs.t_fastest), "t_latest_s": float(rs.t_latest)}
    return run


# ============================================================================ inverse models
def _stage_inverse(hybrid: bool, seed: int):
    def run(ctx: StageContext) -> dict:
        from learned.inversion.training import train_inverse

        residual = None
        if hybrid:
            res = json.loads((ctx.dep("residual") / "result.json").read_text())
            residual = ctx.dep("residual") / res["checkpoint"]
        with _quiet(True):
            tr = train_inverse(root_dir=ctx.out, physics=ctx.dep("fit") / "params.yaml", hybrid=residual,
                               max_epochs=ctx.settings["max_epochs"], seed=seed, progress=ctx.progress,
                               extra_args=ctx.settings["extra_args"])
        out = {"checkpoint": tr.relative_checkpoint(), "hybrid": hybrid, "best_score": tr.best_score,
               "epochs_run": tr.epochs_run}
        (ctx.out / "result.json").write_text(json.dumps(json_ready(out), indent=1) + "\n")
        return out
    return run


# ============================================================================ firmware, closed loop, the list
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
        cmd = "make -C firmware PROFILES=../profiles.h all hex"
        flash = "make -C firmware PROFILES=../profiles.h flash PORT=/dev/ttyACM0"
        (ctx.out / "build.sh").write_text("#!/bin/sh\n# builds the sketch with the exported table (needs avr-gcc):\n"
                                          "# firmware/build/catapult_player.elf and .hex\n"
                                          "set -e\ncd \"$(dirname \"$0\")\"\n" + cmd + "\n")
        os.chmod(ctx.out / "build.sh", 0o755)
        lines = [f"build command (from this folder): {cmd}", "the table: profiles.h (from export/)",
                 f"flash the board (avrdude; the port is yours): {flash}",
                 "then: python -m learned.play --port PORT --table ../export --list"]
        info: dict[str, Any] = {"built": False, "command": cmd}
        if not ctx.settings["build"]:
            info["note"] = "build disabled in the settings"
        elif shutil.which("avr-gcc") is None:
            info["note"] = "avr-gcc is not installed: not built (apt-get install gcc-avr avr-libc binutils-avr)"
        else:
            proc = subprocess.run(["make", "-C", "firmware", "PROFILES=../profiles.h", "all", "hex"], cwd=ctx.out,
                                  capture_output=True, text=True, timeout=ctx.settings["make_timeout_s"])
            (ctx.out / "build.log").write_text(proc.stdout + proc.stderr)
            info["make_status"] = proc.returncode
            if proc.returncode != 0:
                info["note"] = f"make failed (status {proc.returncode}); see build.log"
            else:
                info["built"] = True
                info.update(_avr_size(ctx.out / "firmware"))
                hexes = sorted((ctx.out / "firmware").rglob("*.hex"))
                if hexes:
                    info["hex"] = hexes[0].relative_to(ctx.out).as_posix()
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


def _stage_closed_loop(roots: Path | Sequence[Path], physics_table: bool):
    roots = (Path(roots),) if isinstance(roots, (str, Path)) else tuple(roots)

    def run(ctx: StageContext) -> dict:
        from learned.deploy.closed_loop import run_closed_loop

        truth = rig_truth(roots)
        if truth is None:
            note = (f"{' + '.join(map(str, roots))} has no truth.json (not a virtual-rig dataset): "
                    "closed-loop check skipped")
            (ctx.out / "closed_loop.json").write_text(json.dumps({"skipped": True, "note": note}, indent=1) + "\n")
            ctx.log(note)
            return {"skipped": True, "note": note}
        tables = {"hybrid": ctx.dep("export") / "profiles.json"}
        if physics_table:
            tables = {"physics": ctx.dep("export_physics") / "profiles.json", **tables}
        s = ctx.settings
        rep = run_closed_loop(tables, truth, ctx.out, variations=s["variations"], seed=s["seed"],
                              split_rad_s=s["split_rad_s"], progress=ctx.progress)
        return {"skipped": False, "closed_loop": {k: v["all"] for k, v in rep["closed_loop"].items()},
                "play_check": rep.get("play_check")}
    return run


def build_stages(dataset: Path | Sequence[Path], config: Path, settings: Mapping[str, Any]) -> list[Stage]:
    """The pipeline's stages for ``dataset`` (one folder or several) and ``config`` (module notes)."""
    from sysid.data.sources import PLAN_FILE

    roots = (Path(dataset),) if isinstance(dataset, (str, Path)) else tuple(Path(d) for d in dataset)
    plan_roots = tuple(r for r in roots if (r / PLAN_FILE).is_file())
    if not settings["rounds"]["retrain"]:         # keep the models of the base folders: only correct the targets
        roots = tuple(r for r in roots if r not in plan_roots) or roots
    # retraining on base + recordings: a recorded trial of a table weighs recording_weight base trials
    weights = ({r.resolve().name: float(settings["rounds"]["recording_weight"]) for r in plan_roots if r in roots}
               if len(roots) > 1 else {})
    w_set = {"weights": weights} if weights else {}
    dataset = _arg(roots)
    ds_files = lambda: _dataset_files(roots)                                     # noqa: E731
    cfg = [("config", config)]
    seed = int(settings["seed"])
    res_cfg = REPO_ROOT / "configs" / "residual.yaml"
    inv_cfg = REPO_ROOT / "configs" / "inverse.yaml"
    res_in = [("configs/residual.yaml", res_cfg)] if res_cfg.is_file() else []
    inv_in = lambda: [("configs/inverse.yaml", inv_cfg)] if inv_cfg.is_file() else []   # noqa: E731
    truth = lambda: [("dataset/truth.json", rig_truth(roots))] if rig_truth(roots) is not None else []  # noqa: E731
    stages = [
        Stage("data", _stage_data(dataset), (), ds_files, {}),
        Stage("fit", _stage_fit(dataset, config), ("data",), lambda: ds_files() + cfg, {**settings["fit"], **w_set}),
        Stage("residual", _stage_residual(dataset, seed), ("fit",), lambda: ds_files() + res_in,
              {**settings["residual"], "seed": seed, **w_set}),
        Stage("reachable", _stage_reachable(), ("fit",), (), {**settings["reachable"], "grid": settings["grid"]}),
    ]
    src, physics_table = settings["export"]["source"], settings["export"]["physics_table"]
    inv_set = {**settings["inverse"], "seed": seed}
    if src == "inverse":                      # the inverse models, trained only when they make the tables
        stages.append(Stage("inverse", _stage_inverse(True, seed), ("fit", "residual"), inv_in, inv_set))
        if physics_table:
            stages.append(Stage("inverse_physics", _stage_inverse(False, seed), ("fit",), inv_in, inv_set))
    corrected = bool(plan_roots)
    rec = ("recorded",) if corrected else ()
    if corrected:
        all_roots = tuple(dict.fromkeys(roots + plan_roots))
        stages.append(Stage("recorded", stage_recorded(all_roots), ("fit",), lambda: _dataset_files(all_roots),
                            {"max_move_rad_s": settings["rounds"]["max_move_rad_s"]}))
    # the plan's trials always; how a correction solves and what it ignores only where there is one
    ex_set = {**settings["export"], "trials": settings["rounds"]["trials"]}
    if corrected:
        ex_set.update({k: settings["rounds"][k] for k in ("iterations", "max_move_rad_s", "max_move_s", "max_knot_move_N",
                                                           "learning_gain_omega", "learning_gain_t")})
        ex_set["corrected_robust_friction_scale"] = settings["rounds"]["robust_friction_scale"]
    hyb_src, phy_src = ("inverse", "inverse_physics") if src == "inverse" else ("shooting", "shooting")
    hyb_deps = ("fit", "residual", "reachable") if src == "shooting" else ("fit", "inverse", "reachable")
    phy_deps = ("fit", "reachable") if src == "shooting" else ("fit", "inverse_physics", "reachable")
    stages.append(Stage("export", stage_export(hyb_src, True, config, corrected=corrected, plan=True),
                        hyb_deps + rec, (), ex_set))
    if physics_table:
        stages.append(Stage("export_physics", stage_export(phy_src, False, config, corrected=corrected),
                            phy_deps + rec, (), ex_set))
    stages.append(Stage("firmware", _stage_firmware(), ("export",), _firmware_files, settings["firmware"]))
    stages.append(Stage("closed_loop", _stage_closed_loop(roots, physics_table),
                        ("export", "export_physics") if physics_table else ("export",), truth, settings["closed_loop"]))
    return stages
