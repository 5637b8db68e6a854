"""The physical parameter set a learned model is built on: from a file, or from a checkpoint's copy of it.

Both trainings (the residual network, :mod:`learned.residual.system`; the inverse model,
:mod:`learned.inversion.system`) and the residual data module read their physics through
:func:`load_physics`. A checkpoint stores the parameter set's content (``CatapultParams.to_dict()``),
not its path, so the same function also accepts that mapping: a moved or edited ``params.yaml``
never changes what a checkpoint means.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sysid.model.params import CatapultParams, default_config_path, load_params

from learned._paths import resolve_path

__all__ = ["load_physics"]


def load_physics(physics: str | Path | Mapping[str, Any] | None, friction_law: str | None = None, *,
                 source: str = "checkpoint physics") -> CatapultParams:
    """The parameter set of ``physics``, with ``friction.law`` replaced by ``friction_law`` if given.

    Parameters
    ----------
    physics : str, Path, mapping or None
        A parameter file (``configs/catapult.yaml`` or a ``sysid.fit`` ``params.yaml``; a relative
        path that does not exist is taken from the repository root); or the parameter set's
        content, ``{group: {key: value}}`` as :meth:`CatapultParams.to_dict` gives it; None: the
        project's config.
    friction_law : str or None
        A friction law name (``coulomb``, ``stribeck``) replacing the set's ``friction.law`` (its
        ``static`` and ``stribeck_velocity`` stay); None: keep it.
    source : str
        How a mapping is named in errors.

    Raises
    ------
    ConfigError
        One line: unreadable file, invalid content, unknown law.
    """
    if isinstance(physics, Mapping):
        params = CatapultParams.from_dict(physics, source=source)
    else:
        params = load_params(resolve_path(physics) if physics else default_config_path())
    if friction_law is not None:
        params = params.replace(**{"friction.law": str(friction_law)})
        params.validate(f"friction_law={friction_law}")
    return params
