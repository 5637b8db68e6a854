"""Exception types of the physics layer.

Every user-facing error is a subclass of a built-in exception, carries a one-line
message that names the offending key, file or field, and is turned into exit status 2
by the command-line tools (see :func:`sysid._cli.run_cli`).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["ConfigError", "InputError", "NotFittedError", "SimulationError", "finite_float"]


class ConfigError(ValueError):
    """A parameter file or override is invalid (unknown/missing key, bad value, bad geometry)."""


class InputError(ValueError):
    """A command-line argument or force profile is invalid (non-finite number, t_d <= 0, ...)."""


class NotFittedError(ValueError, AttributeError):
    """An estimator's learned attribute was read before ``fit`` (as in scikit-learn)."""


class SimulationError(RuntimeError):
    """The simulator could not finish (event limit reached, non-finite state)."""


def finite_float(value: Any, what: str, error: type[ValueError] = None) -> float:
    """``value`` as a finite float, else ``error`` (default :class:`InputError`) naming ``what``."""
    error = error or InputError
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise error(f"{what} must be finite, got {value!r}")
    return v
