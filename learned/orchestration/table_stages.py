"""The pipeline's table stages: the recorded outcomes of an earlier table, its correction, the export.

* :func:`stage_recorded` (``recorded/``): per planned profile of the recordings folders the
  recorded mean and spread of its launch (:func:`learned.orchestration.rounds.recorded_outcomes`);
* :func:`stage_export` (``export/``, ``export_physics/``): the table of the hybrid model or of the
  physics alone on the reachable stage's grid, its knots from the shooting solver on that model or
  from an inverse-model stage, with the hardware limits of the run's config; with ``recorded/`` every
  target re-aimed from its recorded outcome and solved from its recorded knots (:func:`_correction`,
  :func:`learned.orchestration.correction.corrected_source`);
* :func:`export_options`: the ``export.extra_args`` setting as keywords.

:func:`learned.orchestration.stages.build_stages` puts them in the list of stages.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid._cli import json_ready, parse_float
from sysid._errors import InputError

from learned.orchestration.engine import StageContext
from learned.orchestration.rounds import finite_or_none as _num

__all__ = ["export_options", "stage_export", "stage_recorded"]


# ============================================================================ export
_EXPORT_VALUES = {"--pwm-hz": "pwm_hz", "--supply-v": "supply_v", "--tol-omega": "tol_omega", "--tol-t": "tol_t"}


def export_options(extra_args: Sequence[Any]) -> dict[str, Any]:
    """``export.extra_args`` (module notes) as keywords: ``refine`` (bool), ``pwm_hz``, ``supply_v``
    (float or None) and ``tolerances`` (``(omega [rad/s], t [s])``).

    Raises
    ------
    InputError
        An argument not listed in the module notes, a missing or non-finite value, or a value <= 0.
    """
    from learned.deploy.export import DEFAULT_TOLERANCES

    items = [str(a) for a in extra_args]
    out: dict[str, Any] = {"refine": False, "pwm_hz": None, "supply_v": None, "tol_omega": DEFAULT_TOLERANCES[0],
                           "tol_t": DEFAULT_TOLERANCES[1]}
    i = 0
    while i < len(items):
        tok = items[i]
        if tok == "--refine":
            out["refine"] = True
            i += 1
            continue
        if tok not in _EXPORT_VALUES:
            raise InputError(f"setting export.extra_args: unknown argument {tok!r} (known: --refine, "
                             f"{', '.join(_EXPORT_VALUES)})")
        if i + 1 >= len(items):
            raise InputError(f"setting export.extra_args: {tok} needs a value")
        value = parse_float(items[i + 1], f"setting export.extra_args: {tok}")
        if value <= 0:
            raise InputError(f"setting export.extra_args: {tok} must be > 0, got {items[i + 1]}")
        out[_EXPORT_VALUES[tok]] = value
        i += 2
    tol = (out.pop("tol_omega"), out.pop("tol_t"))
    return {**out, "tolerances": tol}


# ============================================================================ recorded outcomes of an earlier table
def stage_recorded(roots: Sequence[Path]):
    """Per planned profile of the recordings folders: target, knots, recorded mean and spread
    (:func:`learned.orchestration.rounds.recorded_outcomes`) -> ``recorded.json``."""
    def run(ctx: StageContext) -> dict:
        from learned.orchestration.rounds import RECORDED_FILE, recorded_outcomes, repeatability

        fit = json.loads((ctx.dep("fit") / "report.json").read_text())
        rows = recorded_outcomes(roots, fit.get("offsets_s") or {}, fizzle_rad_s=float(ctx.settings["max_move_rad_s"]))
        if not rows:
            raise InputError("--dataset: the recordings' plan.csv lists no profile")
        from sysid.data.sources import load_datasets

        rep = repeatability(rows)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sources = [s.to_dict() for s in load_datasets(roots).sources]
        doc = {"profiles": rows, "repeatability": rep, "sources": sources}
        (ctx.out / RECORDED_FILE).write_text(json.dumps(json_ready(doc), indent=1, allow_nan=False) + "\n")
        return {"n_profiles": len(rows), "n_launched": sum(r["n_launched"] for r in rows), "repeatability": rep}
    return run


def _correction(ctx: StageContext, model, params, tol: tuple[float, float]):
    """The corrected export's pieces (:mod:`learned.orchestration.correction`): ``(grid axes, aims_of,
    recorded_knots, in_plan, tolerances, report)``: each target's aim, its own recorded knots (NaN rows:
    none), whether it is one of the recorded table's, the export's tolerances widened by the largest
    model error, ``correction.json``."""
    from learned.orchestration.correction import (below_rig_floor, desired_aims, latest_per_target, model_errors,
                                                  plan_grid, rig_floor, target_key)
    from learned.orchestration.rounds import RECORDED_FILE, repeatability

    rows = json.loads((ctx.dep("recorded") / RECORDED_FILE).read_text())["profiles"]
    e = model_errors(rows, model, params)
    # a recorded outcome far from the model is a fizzle or a misread launch, not a model error to learn
    too_far = (np.abs(e[:, 0]) > ctx.settings["max_move_rad_s"]) | (np.abs(np.nan_to_num(e[:, 1])) > ctx.settings["max_move_s"])
    ignored = [rows[i]["profile_id"] for i in np.flatnonzero(too_far)]
    e[too_far] = np.nan
    sel = latest_per_target(rows)                # several rounds' recordings: per target its latest
    rows, e = [rows[i] for i in sel], e[sel]
    floor = rig_floor(rows, e)
    gain = (float(ctx.settings["learning_gain_omega"]), float(ctx.settings["learning_gain_t"]))
    W, T = plan_grid(rows)
    spacing = (float(np.diff(W).min()) if W.size > 1 else 1.0, float(np.diff(T).min()) if T.size > 1 else 1e-3)

    # aims stay inside the model's reachable ranges: of launch rates (its slowest and fastest full strokes:
    # beyond, the rig may not launch at all) and of launch times (its earliest launch: a rig slower than the
    # model at the table's earliest column is aimed earlier, into the margin the table's grid keeps)
    rs = json.loads((ctx.dep("reachable") / "summary.json").read_text())
    w_lo, w_hi = _num(rs.get("omega_min_rad_s")), _num(rs.get("omega_max_rad_s"))
    t_lo, t_hi = _num(rs.get("t_fastest_s")), _num(rs.get("t_latest_s"))
    bounds = (min(float(W.min()), w_lo if w_lo is not None else np.inf),
              max(float(W.max()), w_hi if w_hi is not None else -np.inf),
              min(float(T.min()), t_lo if t_lo is not None else np.inf),
              max(float(T.max()), t_hi if t_hi is not None else -np.inf))

    def aims_of(targets):
        return desired_aims(targets, rows, e, spacing, bounds, floor, learning_gain=gain)[0]

    keys = {target_key(r["target_omega_rad_s"], r["target_t_launch_s"]): i for i, r in enumerate(rows)}

    def recorded_knots(targets):
        """Each target's own recorded knots (a usable recording: finite error), NaN rows where none."""
        K = max((len(r["knots_N"] or []) for r in rows), default=0)
        u0 = np.full((len(targets), K), np.nan)
        for n, (w, t) in enumerate(np.asarray(targets, dtype=float)):
            i = keys.get(target_key(w, t))
            if i is not None and np.isfinite(e[i, 0]) and rows[i]["knots_N"] and len(rows[i]["knots_N"]) == K:
                u0[n] = rows[i]["knots_N"]
        return u0

    def in_plan(targets):
        """Whether each target is one of the recorded table's (recorded, fizzled or not)."""
        return np.array([target_key(w, t) in keys for w, t in np.asarray(targets, dtype=float).reshape(-1, 2)],
                        dtype=bool)
    row_targets = np.array([[r["target_omega_rad_s"], r["target_t_launch_s"]] for r in rows], dtype=float).reshape(-1, 2)
    row_aims = aims_of(row_targets)
    spread = repeatability([r for r, ok in zip(rows, np.isfinite(e[:, 0])) if ok])["omega_sd_median_rad_s"]
    below = below_rig_floor(row_targets, floor, spread)
    per = []
    for r, (ew, et), aim, low in zip(rows, e, row_aims, below):
        per.append({"profile_id": r["profile_id"], "target_omega_rad_s": r["target_omega_rad_s"],
                    "target_t_launch_s": r["target_t_launch_s"], "recorded_omega_rad_s": r["omega_mean_rad_s"],
                    "recorded_t_launch_s": r["t_mean_s"], "omega_sd_rad_s": r["omega_sd_rad_s"], "t_sd_s": r["t_sd_s"],
                    "n_launched": r["n_launched"], "model_error_omega_rad_s": _num(ew), "model_error_t_s": _num(et),
                    "previous_aim_omega_rad_s": r["aim_omega_rad_s"], "previous_aim_t_launch_s": r["aim_t_launch_s"],
                    "aim_omega_rad_s": _num(aim[0]), "aim_t_launch_s": _num(aim[1]),
                    "below_rig_floor": bool(low), "recorded_in": r.get("folder")})
    ok = np.isfinite(e[:, 0])
    ew = np.abs(e[ok, 0])
    et = np.abs(e[ok, 1][np.isfinite(e[ok, 1])])
    report = {"rule": "aim = model prediction of the recorded knots + learning gain x (target - recorded mean), "
                      "i.e. target - (recorded - model) at gain 1; targets without a recording of their own take "
                      "the nearest recorded target's error",
              "learning_gain": {"omega": gain[0], "t": gain[1]},
              "n_recorded": len(rows), "n_with_error": int(ok.sum()), "ignored_too_far": ignored,
              "aim_bounds": {"omega_rad_s": [bounds[0], bounds[1]], "t_s": [bounds[2], bounds[3]],
                             "rig_floor_rad_s": floor},
              "below_rig_floor": {"n_targets": int(below.sum()), "rig_floor_rad_s": floor, "spread_rad_s": spread,
                                  "rule": "target omega more than the rig's repeatability (median sd of a recorded "
                                          "profile's trials) below its slowest reliable launch: aimed at the floor, "
                                          "its miss is the rig's reach"},
              "moved_omega_median_rad_s": _num(np.median(ew)) if ew.size else None,
              "moved_omega_max_rad_s": _num(ew.max()) if ew.size else None,
              "moved_t_median_s": _num(np.median(et)) if et.size else None,
              "moved_t_max_s": _num(et.max()) if et.size else None, "targets": per}
    wide = (tol[0] + (float(ew.max()) if ew.size else 0.0), tol[1] + (float(et.max()) if et.size else 0.0))
    return (W, T), aims_of, recorded_knots, in_plan, wide, report


def _stage_model(ctx: StageContext, hybrid: bool):
    """The model a table is solved on: the rotordynamics physics, with the residual network when ``hybrid``
    (its checkpoint: :func:`learned.residual.checkpoint.load_checkpoint`). Returns ``(model, checkpoint or None)``."""
    from sysid.model.rotor import RotorModel

    if not hybrid:
        return RotorModel(), None
    from learned.inversion.network import hybrid_model
    from learned.residual.checkpoint import load_checkpoint

    res = json.loads((ctx.dep("residual") / "result.json").read_text())
    checkpoint = ctx.dep("residual") / res["checkpoint"]
    system, _ = load_checkpoint(checkpoint)
    return hybrid_model(system.net), checkpoint


def stage_export(source: str, hybrid: bool, config: Path, *, corrected: bool = False, plan: bool = False):
    """The table of the hybrid model (``hybrid``) or of the physics alone, from ``source``: ``"shooting"``
    (the shooting solver on that model, cold from its seed library: :func:`learned.deploy.sources.shooting_source`)
    or the name of an inverse-model stage (``"inverse"``, ``"inverse_physics"``: its checkpoint, refined by
    shooting with ``--refine``). The hardware limits (``actuator.f_max``, ``driver.*``) are those of the
    run's ``config``, never a checkpoint's (:func:`learned.deploy.export.check_checkpoint_limits`).

    ``corrected``: the targets are the recorded plan's and every one is re-aimed from its recorded
    outcome (:func:`_correction`; ``correction.json``), its knots solved from its own recorded knots
    (:func:`learned.orchestration.correction.warm_source`). ``plan``: write the table's recording plan
    (``record/``, :func:`learned.deploy.record_plan.record_plan`)."""
    def run(ctx: StageContext) -> dict:
        from sysid._threads import torch_threads
        from sysid.control.targets import TargetGrid
        from sysid.model.params import load_params
        from sysid.model.profiles import DEFAULT_KNOT_DT

        from learned.deploy.export import check_checkpoint_limits, export_table
        from learned.deploy.sources import fragile, inverse_source, robust_source, shooting_source
        from learned.inversion.network import load_inverse

        from learned.deploy.calibration import calibrate
        from learned.deploy.record_plan import RECORD_DIR, record_plan
        from learned.orchestration.correction import corrected_source, recorded_only, warm_source

        opts = export_options(ctx.settings["extra_args"])
        grid = TargetGrid.from_dict(json.loads((ctx.dep("reachable") / "grid.json").read_text())).rounded(6)
        with torch_threads(1):
            hardware = load_params(config)
            params = load_params(ctx.dep("fit") / "params.yaml")
            if source == "shooting":
                model, checkpoint = _stage_model(ctx, hybrid)
                from sysid.control.shooting import DEFAULT_HORIZON

                knot_dt, kind = DEFAULT_KNOT_DT, "shooting"
                n_knots = int(round(DEFAULT_HORIZON / knot_dt)) + 1
                src = shooting_source(model, params, knot_dt=knot_dt, n_knots=n_knots, progress=False)
            else:
                res = json.loads((ctx.dep(source) / "result.json").read_text())
                checkpoint = ctx.dep(source) / res["checkpoint"]
                policy = load_inverse(checkpoint)
                check_checkpoint_limits(policy, hardware, checkpoint, str(config))
                model, knot_dt, n_knots = policy.model, float(policy.knot_dt), int(policy.n_knots)
                kind = "inverse+shooting" if opts["refine"] else "inverse"
                src = inverse_source(policy, refine=opts["refine"], model=model, params=params, progress=False)
            scale = float(ctx.settings["robust_friction_scale"])
            c_scale = float(ctx.settings.get("corrected_robust_friction_scale") or 0.0) if corrected else 0.0
            if scale > 0 and c_scale > 0:
                # a corrected round's fresh solves are for targets whose own recording fizzled or is missing:
                # they are held to the corrections' stricter test
                scale = max(scale, c_scale)
            if scale > 0:
                src = robust_source(src, model, params, knot_dt=knot_dt, n_knots=n_knots, friction_scale=scale)
            axes, tol, extra, correction = (grid.omega, grid.t), opts["tolerances"], None, None
            if corrected:
                cal = calibrate(params, pwm_hz=opts["pwm_hz"], supply_v=opts["supply_v"], hardware=hardware)
                axes, aims_of, recorded_knots, in_plan, tol, correction = _correction(ctx, model, params,
                                                                                      opts["tolerances"])
                warm = warm_source(model, params, knot_dt=knot_dt, n_knots=n_knots)
                is_fragile = ((lambda k, sc: fragile(model, params, k, knot_dt, sc)) if c_scale > 0 else None)
                src = corrected_source(src, model, params, aims_of, calibration=cal, knot_dt=knot_dt,
                                       tolerances=opts["tolerances"], iterations=int(ctx.settings["iterations"]),
                                       recorded_knots=recorded_knots, warm=warm,
                                       max_knot_move=float(ctx.settings["max_knot_move_N"]), fragile=is_fragile,
                                       robust_scale=c_scale)
                src = recorded_only(src, in_plan)
                extra = {"correction": correction["targets"]}
            table = export_table(kind, src, model, params, axes[0], axes[1], pwm_hz=opts["pwm_hz"],
                                 supply_v=opts["supply_v"], tolerances=tol, progress=False,
                                 knot_dt=knot_dt, n_knots=n_knots, checkpoint=checkpoint,
                                 hardware=hardware, hardware_source=str(config), extra_description=extra)
        table.write(ctx.out)
        doc = table.doc
        aims = None
        if correction is not None:
            aims = {int(p["index"]): tuple(aims_of(np.array([[p["target_omega_rad_s"], p["target_t_launch_s"]]]))[0])
                    for p in doc["profiles"]}
            correction["table"] = [{"index": i, "target_omega_rad_s": p["target_omega_rad_s"],
                                    "target_t_launch_s": p["target_t_launch_s"], "aim_omega_rad_s": aims[i][0],
                                    "aim_t_launch_s": aims[i][1], "moved_omega_rad_s": aims[i][0] - p["target_omega_rad_s"],
                                    "moved_t_s": aims[i][1] - p["target_t_launch_s"],
                                    "predicted_omega_rad_s": p["predicted"]["omega_launch_rad_s"],
                                    "predicted_t_launch_s": p["predicted"]["t_launch_s"]}
                                   for i, p in ((int(p["index"]), p) for p in doc["profiles"])]
            (ctx.out / "correction.json").write_text(json.dumps(json_ready(correction), indent=1, allow_nan=False) + "\n")
        if plan:
            record_plan(doc, ctx.out / RECORD_DIR, trials=int(ctx.settings["trials"]), aims=aims)
        ctx.log(f"{table.n_profiles}/{doc['n_targets']} targets exported ({table.n_left_out} left out), source "
                f"{kind}, model_hash {doc['model_hash']}")
        out = {"n_profiles": table.n_profiles, "n_left_out": table.n_left_out, "model_hash": doc["model_hash"],
               "knot_dt_s": doc["knot_dt_s"], "newtons_per_count": doc["newtons_per_count"]}
        if correction is not None:
            out["correction"] = {k: v for k, v in correction.items() if k not in ("targets", "table")}
        return out
    return run
