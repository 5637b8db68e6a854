"""The pipeline's settings: every setting with its default, presets, and the typed merge of a file.

A settings file (``configs/pipeline.yaml``) holds, at its top level, any part of
:data:`DEFAULT_SETTINGS` (one mapping per stage) and ``presets``: named partial settings applied
on top (``--preset tiny`` for the tests). :func:`load_settings` merges defaults, file and preset
and checks every key against the defaults' schema: an unknown key, a value of the wrong type
(bool, int, float, list of scalars, or a scalar/null where the default is null) or an out-of-range
count is a one-line :class:`~sysid.InputError` naming the file and the field.

Sizes are bounded up front (:data:`LIMITS`: epochs, grid sizes, search sizes, starts, variations;
the export grid at most :data:`learned.deploy.export.MAX_TARGETS` targets), as are the sizes that
``residual.extra_args`` / ``inverse.extra_args`` pass to LightningCLI (:data:`ARG_LIMITS`: batch
sizes, samples per epoch, the shooting table's grid); ``fit.extra_args`` must be empty and
``export.extra_args`` may hold only what :func:`learned.orchestration.stages.export_options`
accepts. A run that would fail (or take hours) on its settings therefore fails at once, before
any stage runs. The file is read with :func:`sysid._io.load_yaml` (bounded size, UTF-8, bounded
nesting).
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Optional

from sysid._errors import InputError
from sysid._io import load_yaml

__all__ = ["ARG_LIMITS", "DEFAULT_SETTINGS", "EXPORT_SOURCES", "DEFAULT_SETTINGS_FILE", "LIMITS", "REPO_ROOT", "load_settings"]

#: The project folder (configs/, firmware/).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The settings file of a plain run.
DEFAULT_SETTINGS_FILE = REPO_ROOT / "configs" / "pipeline.yaml"

#: Every setting and its default: the values of configs/pipeline.yaml (its comments say why; a test holds
#: them equal), so that a settings file naming only some settings keeps the project's values for the rest.
DEFAULT_SETTINGS: dict[str, Any] = {
    "seed": 0,
    "fit": {"exclude_below": 88.0, "starts": 2, "fit": None, "friction": None, "extra_args": []},
    "residual": {"max_epochs": 8,
                 "extra_args": ["--model.v_gate", "0.5", "--model.f_scale", "3.0", "--model.lr", "0.0003",
                                "--model.lr_schedule", "constant", "--model.friction_law", "null", "--data.split",
                                "random", "--data.val_fraction", "0.25", "--model.launch_weight", "0.0"]},
    # the inverse models train only with export.source "inverse"
    "inverse": {"max_epochs": 8, "extra_args": ["--data.grid", "[16, 12]"]},
    "reachable": {"n_t": 8, "max_iter": 25, "continuation_rounds": 0},
    "grid": {"n_omega": 8, "n_t": 8, "omega_margin_rad_s": 0.5, "t_margin_s": 0.002},
    # source: "shooting" (the shooting solver on the model, from its seed library) or "inverse" (the
    # inverse models' knots, refined by shooting with --refine); physics_table: also the physics-only
    # table and its closed loop, for comparison; robust_friction_scale: every exported profile must still
    # make a full stroke on the model with this many times the fitted friction, else it is re-solved from
    # its robust neighbours' knots (learned.deploy.sources.robust_source; 0: off)
    "export": {"source": "shooting", "physics_table": False, "extra_args": [], "robust_friction_scale": 1.2},
    "firmware": {"build": True, "make_timeout_s": 300},
    "closed_loop": {"variations": 3, "seed": 0, "split_rad_s": 80.0},
    # the recording loop (learned.orchestration.rounds): trials a profile in the export's recording
    # plan, solves of a corrected target, the virtual rig's seed of --rounds, and whether a round
    # refits and retrains with the recordings (false, the default: it keeps the models that made the
    # recorded table, from the base folders alone, and only corrects the targets, learning on the
    # recorded knots: a minute instead of a first pass; true: the recordings count as trials, each
    # weighing recording_weight base trials in the fit and the residual's loss, since they are the very
    # profiles the table plays, and the round takes longer than the first pass); a recorded outcome further
    # than max_move_* from the model (a fizzle, a misread launch) moves no target; a target whose corrected
    # knots move further than max_knot_move_N [N] from its own recorded knots keeps those; a target is
    # moved by learning_gain_* of its recorded miss (iterative learning control's gain: < 1 converges
    # on a rig that moves further than the model for the same knot change); robust_friction_scale: a
    # corrected profile that fails a full stroke with this many times the fitted friction, where its
    # recorded knots pass, moves only part of its step (correction.corrected_source; 0: off; 2, not the
    # export's 1.2: on v2 the corrected profiles that fizzle on the rig fail at 2 and pass at 1.2)
    "rounds": {"trials": 3, "iterations": 2, "seed": 0, "retrain": False, "max_move_rad_s": 15.0, "max_move_s": 0.05,
               "max_knot_move_N": 3.0, "recording_weight": 3.0, "learning_gain_omega": 0.7, "learning_gain_t": 0.8,
               "robust_friction_scale": 2.0},
}


#: The knot sources of the tables (``export.source``).
EXPORT_SOURCES = ("shooting", "inverse")

#: ``(group, key): (lowest, highest)`` of the numeric settings.
LIMITS: dict[tuple[str, str], tuple[float, float]] = {
    ("residual", "max_epochs"): (1, 10_000), ("inverse", "max_epochs"): (1, 10_000),
    ("reachable", "n_t"): (2, 1000), ("reachable", "max_iter"): (1, 10_000),
    ("reachable", "continuation_rounds"): (0, 100),
    ("grid", "n_omega"): (1, 1000), ("grid", "n_t"): (1, 1000),
    ("grid", "omega_margin_rad_s"): (0.0, 1e3), ("grid", "t_margin_s"): (0.0, 1.0),
    ("fit", "starts"): (1, 1000), ("closed_loop", "variations"): (0, 1000),
    ("firmware", "make_timeout_s"): (1, 86_400),
    ("rounds", "max_move_rad_s"): (0.0, 100.0), ("rounds", "max_move_s"): (0.0, 1.0), ("rounds", "max_knot_move_N"): (0.0, 100.0), ("rounds", "trials"): (1, 100), ("rounds", "iterations"): (1, 10), ("rounds", "seed"): (0, 2**31),
    ("rounds", "recording_weight"): (0.001, 1000.0), ("rounds", "learning_gain_omega"): (0.1, 1.5),
    ("rounds", "learning_gain_t"): (0.1, 1.5), ("export", "robust_friction_scale"): (0.0, 10.0), ("rounds", "robust_friction_scale"): (0.0, 10.0),
}
#: Largest values of the size arguments a stage's ``extra_args`` may pass to LightningCLI
#: (a list value such as ``--data.grid "[16, 12]"``: each entry).
ARG_LIMITS: dict[str, int] = {"--trainer.max_epochs": 10_000, "--data.batch_size": 100_000,
                              "--data.samples_per_epoch": 1_000_000, "--data.val_targets": 100_000,
                              "--data.grid": 1000, "--model.warm_steps": 1_000_000, "--model.reach_steps": 1_000_000,
                              "--model.max_events": 10_000}


def _check_arg_sizes(group: str, args: list) -> None:
    """Bound the size arguments (:data:`ARG_LIMITS`) of ``group.extra_args`` (one-line InputError)."""
    items = [str(a) for a in args]
    for i, tok in enumerate(items):
        flag, _, inline = tok.partition("=")
        if flag not in ARG_LIMITS:
            continue
        if not inline and i + 1 >= len(items):
            raise InputError(f"setting {group}.extra_args: {flag} needs a value")
        text = inline or items[i + 1]
        try:
            parsed = json.loads(text)
        except ValueError:
            raise InputError(f"setting {group}.extra_args: {flag} must be a whole number, got {text!r}") from None
        values = parsed if isinstance(parsed, list) else [parsed]
        for v in values:
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= ARG_LIMITS[flag]:
                raise InputError(f"setting {group}.extra_args: {flag} {text}: each value must be a whole number "
                                 f"from 0 to {ARG_LIMITS[flag]}")


def _check_sizes(out: dict) -> None:
    """Every bound of the module notes; InputError naming the field."""
    from learned.deploy.export import MAX_TARGETS
    from learned.orchestration.stages import export_options

    for (grp, key), (lo, hi) in LIMITS.items():
        v = out[grp][key]
        if not lo <= v <= hi:
            raise InputError(f"{grp}.{key} must be between {lo} and {hi}, got {v}")
    n = out["grid"]["n_omega"] * out["grid"]["n_t"]
    if n > MAX_TARGETS:
        raise InputError(f"grid.n_omega * grid.n_t must be at most {MAX_TARGETS} targets, got {n}")
    if out["fit"]["extra_args"]:
        raise InputError(f"fit.extra_args {list(out['fit']['extra_args'])!r}: the fit stage takes its settings "
                         "as fit.fit, fit.friction, fit.exclude_below and fit.starts")
    for grp in ("residual", "inverse"):
        _check_arg_sizes(grp, out[grp]["extra_args"])
    for grp in ("export", "rounds"):
        if 0.0 < out[grp]["robust_friction_scale"] < 1.0:
            raise InputError(f"{grp}.robust_friction_scale must be 0 (off) or at least 1, got "
                             f"{out[grp]['robust_friction_scale']}")
    if out["export"]["source"] not in EXPORT_SOURCES:
        raise InputError(f"export.source must be one of {', '.join(EXPORT_SOURCES)}, got {out['export']['source']!r}")
    opts = export_options(out["export"]["extra_args"])
    if opts["refine"] and out["export"]["source"] != "inverse":
        raise InputError("export.extra_args: --refine refines the inverse model's knots (export.source: inverse)")


#: Settings that may also be null (besides their default's type).
NULLABLE = ("fit.exclude_below",)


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
        if val is None and name in NULLABLE:
            ok = True
        elif isinstance(ref, bool):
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
            data = load_yaml(path, "settings file") or {}
        except InputError as exc:
            raise InputError(f"--settings: {exc}") from None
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
        _check_sizes(out)
    except InputError as exc:
        raise InputError(f"--settings: {src}: {exc}") from None
    return out
