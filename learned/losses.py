"""Robust losses of the trainings.

``soft_l1(z) = 2 (sqrt(1 + z^2) - 1)``: quadratic for small ``|z|`` (``z^2``), linear for large
(``2 |z|``), so its gradient is bounded by 2: one far-off row (a trial whose simulated launch comes
much too early, a target whose knots do not launch) cannot dictate a step. It is the ``soft_l1``
loss of :func:`scipy.optimize.least_squares` (used by :mod:`sysid.identify.trial_fit`) times 2.
"""

from __future__ import annotations

import torch

__all__ = ["soft_l1"]


def soft_l1(z: torch.Tensor) -> torch.Tensor:
    """``2 (sqrt(1 + z^2) - 1)`` elementwise (dimensionless ``z``, any shape)."""
    return 2.0 * (torch.sqrt(1.0 + z * z) - 1.0)
