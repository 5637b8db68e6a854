"""Paths of the project's defaults: a relative path that does not exist here is taken from the repository root.

The commands' defaults (``configs/residual.yaml``, ``datasets/virtual-rig-v2``) are written relative
to the repository; :func:`resolve_path` lets them work from any working directory.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["resolve_path"]

_ROOT = Path(__file__).resolve().parents[1]


def resolve_path(path: str | Path) -> Path:
    """``path`` as given if it exists, else relative to the repository root (for the defaults).

    A default configuration ``configs/<name>`` that is in neither place (a non-editable install)
    is the installed package's copy (:func:`sysid.model.params.default_config_path`).
    """
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    q = _ROOT / p
    if q.exists():
        return q
    if len(p.parts) == 2 and p.parts[0] == "configs":
        from sysid.model.params import default_config_path

        r = default_config_path(p.parts[1])
        if r.exists():
            return r
    return p
