"""Rotor friction laws (docs/physics.md, "Rotor friction") as objects the parameter set owns.

A law gives the magnitude of the velocity-dependent dry friction ``F(v)`` [N] while the
rotor slides and the breakaway level ``static`` [N] while it sticks. The viscous part
``damping * v`` lives with the actuator (``actuator.damping``) and is added by the models.
A law reads the fitted levels from the parameter set (``friction.coulomb``, ``static``,
``stribeck_velocity``, which may be tensors of shape ``(B,)``); constants of its own (the
virtual rig's film) live in the law object, a frozen dataclass checked on construction.

* :class:`CoulombFriction` (``coulomb``): ``F(v) = coulomb`` while sliding; sticking up to ``static``.
* :class:`StribeckFriction` (``stribeck``): ``F(v) = coulomb + (static - coulomb) exp(-(v / v_s)^2)``;
  sticking up to ``static``.
* :class:`LowSpeedFriction` (``rig_low_speed``): the Stribeck curve plus a shear-thinning film
  drag strongest at low sliding speed (the virtual rig's truth, :mod:`sysid.synth.rig`). It is
  never read from a parameter file: it is passed as an object.

``kinetic`` is an even, smooth function of ``v``, so that it may be evaluated at the
smooth extension of a sliding mode past ``v = 0`` (the stop is an event).

Parameter files name a law (``friction.law: coulomb|stribeck``); :func:`law_from_name` turns
the name into its object at that boundary. ``str(law)`` is the law's name.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from sysid._errors import InputError

__all__ = ["AbstractFriction", "CoulombFriction", "StribeckFriction", "LowSpeedFriction", "LAW_NAMES",
           "law_from_name", "stribeck_curve", "stribeck_max_slope"]


def _xp(v: Any):
    """The array module of ``v`` (torch for tensors, NumPy otherwise)."""
    return torch if isinstance(v, torch.Tensor) else np


def stribeck_curve(v: Any, coulomb: Any, static: Any, v_s: Any) -> Any:
    """Stribeck curve ``F_c + (F_s - F_c) exp(-(v / v_s)^2)`` [N] at sliding velocity ``v`` [m/s].

    ``v`` is a float, array or tensor; the levels ``F_c, F_s`` [N] and ``v_s`` [m/s] broadcast with it.
    """
    return coulomb + (static - coulomb) * _xp(v).exp(-((v / v_s) ** 2))


def stribeck_max_slope(coulomb: Any, static: Any, v_s: Any) -> Any:
    """Largest ``|dF/dv|`` [N s/m] of :func:`stribeck_curve`: ``sqrt(2/e) (F_s - F_c) / v_s``.

    The maximum of ``|d/dv exp(-(v/v_s)^2)|`` is ``sqrt(2/e) / v_s``, reached at ``v = v_s / sqrt(2)``.
    """
    return (static - coulomb) * math.sqrt(2.0 / math.e) / v_s


class AbstractFriction(ABC):
    """Interface of a rotor friction law (a frozen dataclass in every concrete law).

    Methods take the parameter set ``p`` (:class:`sysid.model.params.CatapultParams`) for the
    fitted levels of its ``friction`` group and, where a law needs it, ``actuator.damping``.
    """

    name: ClassVar[str]

    @abstractmethod
    def kinetic(self, v: Any, p) -> Any:
        """Dry friction magnitude ``F(v)`` [N] while sliding at velocity ``v`` [m/s] (even in ``v``)."""

    def max_slope(self, p) -> Any:
        """Largest ``|dF/dv|`` [N s/m] (bounds the sliding rotor's stiffness)."""
        return 0.0

    def static(self, p) -> Any:
        """Breakaway force [N]: the rotor sticks while the applied force stays within it."""
        return p.friction.static

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class CoulombFriction(AbstractFriction):
    """Coulomb friction with a static (breakaway) level above the kinetic one."""

    name: ClassVar[str] = "coulomb"

    def kinetic(self, v: Any, p) -> Any:
        return p.friction.coulomb + v * 0.0


@dataclass(frozen=True)
class StribeckFriction(AbstractFriction):
    """Stribeck curve: static level at rest decaying to Coulomb over ``stribeck_velocity``."""

    name: ClassVar[str] = "stribeck"

    def kinetic(self, v: Any, p) -> Any:
        fr = p.friction
        return stribeck_curve(v, fr.coulomb, fr.static, fr.stribeck_velocity)

    def max_slope(self, p) -> Any:
        fr = p.friction
        return stribeck_max_slope(fr.coulomb, fr.static, fr.stribeck_velocity)


@dataclass(frozen=True)
class LowSpeedFriction(AbstractFriction):
    """Stribeck friction plus a shear-thinning film that drags hard at low sliding speed.

    ``F(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2) + c_f (sqrt(v^2 + eps^2) - eps) exp(-(v/v_f)^2)`` [N]
    with ``F_c, F_s, v_s`` = ``friction.coulomb, static, stribeck_velocity``,
    ``c_f = kappa * actuator.damping`` [N s/m], ``v_f = lam * v_s`` [m/s] and ``eps = v_s / 10``
    (a smooth, even stand-in for ``|v|``). ``F(0) = F_s``: the breakaway force is the config's.
    At low sliding speed the film drags like a stiff damper (``c_f`` several times the lumped
    damping); above ``~v_f`` its apparent viscosity collapses and the extra drag fades.

    Parameters
    ----------
    kappa : float
        Low-speed drag of the film, in units of ``actuator.damping`` (dimensionless, >= 0).
    lam : float
        Speed at which the film thins out, in units of ``friction.stribeck_velocity`` (> 0).

    Raises
    ------
    InputError
        ``kappa < 0``, ``lam <= 0`` or a non-finite value (one line).
    """

    name: ClassVar[str] = "rig_low_speed"
    kappa: float = 5.0
    lam: float = 3.0

    def __post_init__(self):
        kappa, lam = self.kappa, self.lam
        if not (math.isfinite(kappa) and kappa >= 0 and math.isfinite(lam) and lam > 0):
            raise InputError(f"LowSpeedFriction: kappa must be >= 0 and lam > 0, got {kappa!r}, {lam!r}")
        object.__setattr__(self, "kappa", float(kappa))
        object.__setattr__(self, "lam", float(lam))

    def kinetic(self, v: Any, p) -> Any:
        fr = p.friction
        xp = _xp(v)
        vs = fr.stribeck_velocity
        eps = 0.1 * vs
        c_f = self.kappa * p.actuator.damping
        u = v / (self.lam * vs)
        film = c_f * (xp.sqrt(v * v + eps * eps) - eps) * xp.exp(-(u * u))       # shear-thinning film drag
        return stribeck_curve(v, fr.coulomb, fr.static, vs) + film

    def max_slope(self, p) -> Any:
        # film: |d/dv| <= c_f max_u e^{-u^2} (1 + 2 u^2) = 2 e^{-1/2} c_f < 1.22 c_f
        # (using sqrt(v^2+eps^2) - eps <= |v| and |v| / sqrt(v^2+eps^2) <= 1)
        fr = p.friction
        return (stribeck_max_slope(fr.coulomb, fr.static, fr.stribeck_velocity)
                + 1.22 * self.kappa * p.actuator.damping)

    def film_peak(self, p) -> float:
        """Largest film drag [N] (about ``0.43 c_f v_f``, at ``v ~ v_f / sqrt 2``)."""
        v = np.linspace(0.0, 4.0, 4001) * self.lam * float(p.friction.stribeck_velocity)
        vs = float(p.friction.stribeck_velocity)
        eps = 0.1 * vs
        c_f = self.kappa * float(p.actuator.damping)
        return float(np.max(c_f * (np.sqrt(v * v + eps * eps) - eps) * np.exp(-(v / (self.lam * vs)) ** 2)))

    def constants(self) -> dict[str, float]:
        """The law's own constants ``{kappa, lam}`` (as written to a rig's ``truth.json``)."""
        return {"kappa": self.kappa, "lam": self.lam}


_BY_NAME: dict[str, type[AbstractFriction]] = {"coulomb": CoulombFriction, "stribeck": StribeckFriction}
#: Law names a parameter file may give as ``friction.law``.
LAW_NAMES: tuple[str, ...] = tuple(_BY_NAME)


def law_from_name(name: str) -> AbstractFriction:
    """The law object of a parameter file's ``friction.law`` name (``coulomb`` or ``stribeck``).

    Raises
    ------
    KeyError
        ``name`` is not one of :data:`LAW_NAMES` (callers turn it into a one-line ConfigError).
    """
    return _BY_NAME[name]()
