"""Regular grids of launch targets ``(omega* [rad/s], t_launch* [s])``.

A target grid is ``n_omega`` launch rates evenly spaced over ``[omega_lo, omega_hi]`` times
``n_t`` launch times evenly spaced over ``[t_lo, t_hi]`` (a count of 1 takes the low end). It is
what ``python -m sysid.shoot --grid``, ``python -m learned.export --grid``, the inverse model's
shooting table and the pipeline's export grid all mean by a grid; :class:`TargetGrid` is its one
definition and :func:`grid_targets` its one flattening into rows of targets.

Two row orders are in use, both from the same axes:

* ``fastest="t"`` (launch rate major): row ``i * NT + j`` is ``(omega[i], t[j])``; the order of
  the exported table and of the shooting map;
* ``fastest="omega"``: row ``j * NW + i`` is ``(omega[i], t[j])``, i.e. the targets reshape to
  ``(NT, NW, 2)``; the order of the inverse model's shooting table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

__all__ = ["TargetGrid", "grid_targets", "linear_axis"]


def grid_targets(omega: Sequence[float], t: Sequence[float], *, fastest: str = "t") -> np.ndarray:
    """Every ``(omega, t)`` pair of two axes as rows of targets.

    Parameters
    ----------
    omega : sequence of float, shape ``(NW,)``
        Launch rates [rad/s].
    t : sequence of float, shape ``(NT,)``
        Launch times [s].
    fastest : {"t", "omega"}
        The axis that varies fastest along the rows (module notes).

    Returns
    -------
    numpy.ndarray, shape ``(NW * NT, 2)``
        Columns ``(omega [rad/s], t_launch [s])``.
    """
    W, T = np.asarray(omega, dtype=float).reshape(-1), np.asarray(t, dtype=float).reshape(-1)
    if fastest == "t":
        WW, TT = np.meshgrid(W, T, indexing="ij")
    elif fastest == "omega":
        WW, TT = np.meshgrid(W, T, indexing="xy")
    else:
        raise ValueError(f"grid_targets: fastest must be 't' or 'omega', got {fastest!r}")
    return np.stack([WW.ravel(), TT.ravel()], axis=1)


@dataclass(frozen=True)
class TargetGrid:
    """A regular grid of launch targets (module notes).

    Attributes
    ----------
    omega_lo, omega_hi : float
        Range of the launch rates [rad/s].
    n_omega : int
        Number of launch rates (>= 1).
    t_lo, t_hi : float
        Range of the launch times [s].
    n_t : int
        Number of launch times (>= 1).
    """

    omega_lo: float
    omega_hi: float
    n_omega: int
    t_lo: float
    t_hi: float
    n_t: int

    def __post_init__(self) -> None:
        if int(self.n_omega) < 1 or int(self.n_t) < 1:
            raise ValueError(f"TargetGrid: counts must be >= 1, got {self.n_omega} x {self.n_t}")

    @classmethod
    def from_box(cls, box: Sequence[float], n_omega: int, n_t: int) -> "TargetGrid":
        """The grid over ``box = (omega_lo, omega_hi, t_lo, t_hi)`` [rad/s, s]."""
        w_lo, w_hi, t_lo, t_hi = (float(v) for v in box)
        return cls(w_lo, w_hi, int(n_omega), t_lo, t_hi, int(n_t))

    @property
    def omega(self) -> np.ndarray:
        """Launch-rate axis ``(NW,)`` [rad/s]."""
        return linear_axis(self.omega_lo, self.omega_hi, self.n_omega)

    @property
    def t(self) -> np.ndarray:
        """Launch-time axis ``(NT,)`` [s]."""
        return linear_axis(self.t_lo, self.t_hi, self.n_t)

    @property
    def size(self) -> int:
        """Number of targets ``NW * NT``."""
        return int(self.n_omega) * int(self.n_t)

    def targets(self, fastest: str = "t") -> np.ndarray:
        """The targets ``(NW * NT, 2)`` in the row order ``fastest`` (:func:`grid_targets`)."""
        return grid_targets(self.omega, self.t, fastest=fastest)

    def rounded(self, digits: int = 6) -> "TargetGrid":
        """The grid with its four bounds rounded to ``digits`` significant digits.

        At 6 digits these are the numbers :meth:`args` writes, so the rounded grid is the one a
        command line built from :meth:`args` gives.
        """
        r = lambda v: float(f"{float(v):.{int(digits)}g}")  # noqa: E731
        return TargetGrid(r(self.omega_lo), r(self.omega_hi), int(self.n_omega), r(self.t_lo), r(self.t_hi),
                          int(self.n_t))

    def args(self) -> list[str]:
        """``W_LO W_HI NW T_LO T_HI NT`` as strings (bounds to 6 significant digits), for ``--grid``."""
        return [f"{self.omega_lo:.6g}", f"{self.omega_hi:.6g}", str(int(self.n_omega)), f"{self.t_lo:.6g}",
                f"{self.t_hi:.6g}", str(int(self.n_t))]

    def to_dict(self) -> dict:
        """JSON-ready description (the keys of the pipeline's ``grid.json``)."""
        return {"omega_lo_rad_s": float(self.omega_lo), "omega_hi_rad_s": float(self.omega_hi),
                "n_omega": int(self.n_omega), "t_lo_s": float(self.t_lo), "t_hi_s": float(self.t_hi),
                "n_t": int(self.n_t)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "TargetGrid":
        """Inverse of :meth:`to_dict`."""
        return cls(float(d["omega_lo_rad_s"]), float(d["omega_hi_rad_s"]), int(d["n_omega"]), float(d["t_lo_s"]),
                   float(d["t_hi_s"]), int(d["n_t"]))


def linear_axis(lo: float, hi: float, count: int) -> np.ndarray:
    """``count`` values evenly spaced over ``[lo, hi]``, shape ``(count,)`` (``[lo]`` for a count of 1)."""
    return np.linspace(float(lo), float(hi), int(count)) if int(count) > 1 else np.array([float(lo)])
