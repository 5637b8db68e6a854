"""Exception types of the physics layer.

Every user-facing error is a subclass of a built-in exception, carries a one-line
message that names the offending key, file or field, and is turned into exit status 2
by the command-line tools (see :func:`sysid._cli.run_cli`).
"""

from __future__ import annotations

__all__ = ["ConfigError", "InputError", "SimulationError"]


class ConfigError(ValueError):
    """A parameter file or override is invalid (unknown/missing key, bad value, bad geometry)."""


class InputError(ValueError):
    """A command-line argument or force profile is invalid (non-finite number, t_d <= 0, ...)."""


class SimulationError(RuntimeError):
    """The simulator could not finish (event limit reached, non-finite state)."""
