"""Fixed-step explicit Runge-Kutta steps and cubic Hermite dense output.

Integrators know nothing of the catapult: they advance ``dx/dt = vf(t, x)`` for a batch of
states ``x`` of shape ``(batch, n)`` with a per-row step ``h`` of shape ``(batch,)`` (rows
with ``h = 0`` stay put). Each declares its ``order``; ``tests/test_integrators.py`` fits
the empirical order.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, Optional

import torch

__all__ = ["AbstractStepper", "Euler", "Midpoint", "RK4", "hermite", "STEPPERS"]

VectorField = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


class AbstractStepper(ABC):
    """One explicit step ``x(t) -> x(t + h)``."""

    order: int
    name: str
    #: which call of ``vf`` inside :meth:`step` evaluates the midpoint ``t + h/2`` (None: no such
    #: stage); the simulator reads the guards there to catch crossings that do not show at the ends
    mid_stage: Optional[int] = None
    #: which call of ``vf`` inside :meth:`step` evaluates the end time ``t + h`` (None: none); the
    #: simulator reuses that stage's command for the flow at the step's end
    end_stage: Optional[int] = None

    @abstractmethod
    def step(self, vf: VectorField, t: torch.Tensor, x: torch.Tensor, h: torch.Tensor,
             k1: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Advance ``x`` (``(batch, n)``) from ``t`` by ``h`` (both ``(batch,)``).

        ``k1`` is ``vf(t, x)`` when the caller already has it (first-same-as-last reuse).
        """


class Euler(AbstractStepper):
    """Forward Euler, order 1."""

    order, name = 1, "euler"

    def step(self, vf, t, x, h, k1=None):
        k1 = vf(t, x) if k1 is None else k1
        return x + h[:, None] * k1


class Midpoint(AbstractStepper):
    """Explicit midpoint rule, order 2."""

    order, name, mid_stage = 2, "midpoint", 0

    def step(self, vf, t, x, h, k1=None):
        k1 = vf(t, x) if k1 is None else k1
        hh = h[:, None]
        return x + hh * vf(t + 0.5 * h, x + 0.5 * hh * k1)


class RK4(AbstractStepper):
    """The classical fourth-order Runge-Kutta method (Kutta 1901)."""

    order, name, mid_stage, end_stage = 4, "rk4", 1, 2   # k3: the second midpoint stage; k4 at t + h

    def step(self, vf, t, x, h, k1=None):
        k1 = vf(t, x) if k1 is None else k1
        hh = h[:, None]
        hh2 = 0.5 * hh
        tm = t + 0.5 * h          # one tensor for both midpoint stages (a caller may cache by it)
        k2 = vf(tm, x + hh2 * k1)
        k3 = vf(tm, x + hh2 * k2)
        k4 = vf(t + h, x + hh * k3)
        return x + hh * (k1 + 2.0 * (k2 + k3) + k4) / 6.0


STEPPERS = {"euler": Euler, "midpoint": Midpoint, "rk4": RK4}


def hermite(x0: torch.Tensor, f0: torch.Tensor, x1: torch.Tensor, f1: torch.Tensor,
            h: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Cubic Hermite interpolant of a step at fraction ``s`` in [0, 1].

    Parameters
    ----------
    x0, x1
        States at the step's start and end, ``(rows, n)``.
    f0, f1
        Their time derivatives, ``(rows, n)``.
    h
        Step lengths [s], ``(rows,)``.
    s
        Fractions of the step, ``(rows,)``.

    Notes
    -----
    ``x(s) = h00 x0 + h10 h f0 + h01 x1 + h11 h f1`` with the cubic Hermite basis; its error
    is ``O(h^4)``, matching RK4's local accuracy.
    """
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    hh = h[:, None]
    return h00 * x0 + h10 * hh * f0 + h01 * x1 + h11 * hh * f1
