"""The pipeline's settings: every setting with its default, presets, and the typed merge of a file.

A settings file (``configs/pipeline.yaml``) holds, at its top level, any part of
:data:`DEFAULT_SETTINGS` (one mapping per stage) and ``presets``: named partial settings applied
on top (``--preset tiny`` for the tests). :func:`load_settings` merges defaults, file and preset
and checks every key against the defaults' schema: an unknown key, a value of the wrong type
(bool, int, float, list of scalars, or a scalar/null where the default is null) or an out-of-range
count is a one-line :class:`~sysid.InputError` naming the file and the field.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Optional

import yaml

from sysid._errors import InputError

__all__ = ["DEFAULT_SETTINGS", "DEFAULT_SETTINGS_FILE", "REPO_ROOT", "load_settings"]

#: The project folder (configs/, firmware/).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The settings file of a plain run.
DEFAULT_SETTINGS_FILE = REPO_ROOT / "configs" / "pipeline.yaml"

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
