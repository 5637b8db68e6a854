"""Rotor friction laws (shared/PHYSICS.md, "Rotor friction"), pluggable by ``friction.law``.

A law gives the magnitude of the velocity-dependent dry friction ``F(|v|)`` [N] while the
rotor slides and the breakaway level ``static`` [N] while it sticks. The viscous part
``damping * v`` lives with the actuator (``actuator.damping``) and is added by the models.

* ``coulomb``: ``F(v) = coulomb`` while sliding; sticking up to ``static``.
* ``stribeck``: ``F(v) = coulomb + (static - coulomb) exp(-(v / stribeck_velocity)^2)``;
  sticking up to ``static``.

``kinetic`` is an even, smooth function of ``v``, so that it may be evaluated at the
smooth extension of a sliding mode past ``v = 0`` (the stop is an event).
"""

from __future__ import annotations

import contextlib
import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch

__all__ = ["AbstractFriction", "CoulombFriction", "StribeckFriction", "friction_law", "friction_law_names",
           "register_friction_law", "temporary_friction_law"]


class AbstractFriction(ABC):
    """Interface of a rotor friction law."""

    name: str

    @abstractmethod
    def kinetic(self, v: Any, p) -> Any:
        """Dry friction magnitude ``F(v)`` [N] while sliding at velocity ``v`` [m/s] (even in ``v``)."""

    def max_slope(self, p) -> Any:
        """Largest ``|dF/dv|`` [N s/m] (bounds the sliding rotor's stiffness)."""
        return 0.0

    def static(self, p) -> Any:
        """Breakaway force [N]: the rotor sticks while the applied force stays within it."""
        return p.friction.static


class CoulombFriction(AbstractFriction):
    """Coulomb friction with a static (breakaway) level above the kinetic one."""

    name = "coulomb"

    def kinetic(self, v: Any, p) -> Any:
        return p.friction.coulomb + v * 0.0


class StribeckFriction(AbstractFriction):
    """Stribeck curve: static level at rest decaying to Coulomb over ``stribeck_velocity``."""

    name = "stribeck"

    def kinetic(self, v: Any, p) -> Any:
        fr = p.friction
        xp = torch if isinstance(v, torch.Tensor) else np
        return fr.coulomb + (fr.static - fr.coulomb) * xp.exp(-((v / fr.stribeck_velocity) ** 2))

    def max_slope(self, p) -> Any:
        # max of |d/dv exp(-(v/vs)^2)| = sqrt(2/e) / vs, at v = vs / sqrt(2)
        fr = p.friction
        return (fr.static - fr.coulomb) * math.sqrt(2.0 / math.e) / fr.stribeck_velocity


_LAWS: dict[str, AbstractFriction] = {"coulomb": CoulombFriction(), "stribeck": StribeckFriction()}


def friction_law(p) -> AbstractFriction:
    """The friction law named by ``p.friction.law``."""
    return _LAWS[p.friction.law]


def friction_law_names() -> tuple[str, ...]:
    """Names accepted for ``friction.law`` (the built-in laws plus registered ones)."""
    return tuple(_LAWS)


@contextlib.contextmanager
def temporary_friction_law(law: AbstractFriction):
    """Register ``law`` for the duration of a ``with`` block, then restore what was there."""
    old = _LAWS.get(law.name)
    register_friction_law(law)
    try:
        yield law
    finally:
        if old is None:
            _LAWS.pop(law.name, None)
        else:
            _LAWS[law.name] = old


def register_friction_law(law: AbstractFriction) -> None:
    """Make ``law`` selectable as ``friction.law: <law.name>`` (e.g. a rig's own low-speed law).

    A law uses only the ``friction`` group's keys (``coulomb``, ``static``,
    ``stribeck_velocity``); registering an existing name replaces it.
    """
    if not isinstance(law, AbstractFriction):
        raise TypeError(f"register_friction_law: expected an AbstractFriction, got {type(law).__name__}")
    _LAWS[law.name] = law
