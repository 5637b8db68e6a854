"""Uncertainty of a least-squares fit: the Gauss-Newton covariance and what follows from it.

At the solution of :func:`scipy.optimize.least_squares` with ``m`` residuals and ``n`` unknowns,
``cov = s^2 (J^T J)^+`` with ``s^2 = 2 cost / (m - n)`` and ``J`` the robustly weighted Jacobian
(the one ``least_squares`` returns). The fitted physical parameters are scaled logs
``z = log(p / p_start)``, so a standard error ``std_z`` becomes ``std = p std_z`` [SI] and the 95 %
interval the log-normal ``p exp(+-1.96 std_z)``. Residuals of one trial are correlated in time
(model error), so these intervals are optimistic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Covariance", "gauss_newton"]


@dataclass(frozen=True, eq=False)
class Covariance:
    """Gauss-Newton covariance of a fit whose first ``n_p`` unknowns are log-scaled parameters.

    Attributes
    ----------
    cov : ndarray, shape (n, n)
        Covariance of every unknown (log parameters, then the others in their own units).
    std_z : ndarray, shape (n_p,)
        Standard errors of the log parameters.
    corr : ndarray, shape (n_p, n_p)
        Correlation of the log parameters (NaN where a variance is 0).
    """

    cov: np.ndarray
    std_z: np.ndarray
    corr: np.ndarray

    def std(self, values: np.ndarray) -> np.ndarray:
        """Standard errors ``(n_p,)`` of the parameters ``values`` [SI]."""
        return np.asarray(values, float) * self.std_z

    def ci95(self, values: np.ndarray) -> list[tuple[float, float]]:
        """Log-normal 95 % intervals ``(lo, hi)`` of the parameters ``values``."""
        return [(float(v * math.exp(-1.96 * s)), float(v * math.exp(1.96 * s))) for v, s in zip(values, self.std_z)]

    def std_rest(self, n_p: int) -> np.ndarray:
        """Standard errors of the unknowns after the first ``n_p``, in their own units."""
        return np.sqrt(np.clip(np.diag(self.cov)[n_p:], 0.0, None))


def gauss_newton(result, n_p: int) -> Covariance:
    """:class:`Covariance` of a :func:`scipy.optimize.least_squares` ``result`` (module notes)."""
    J = result.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = 2.0 * result.cost / dof
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((J.shape[1], J.shape[1]), np.nan)
    cz = cov[:n_p, :n_p]
    sz = np.sqrt(np.clip(np.diag(cz), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cz / np.outer(sz, sz)
    return Covariance(cov=cov, std_z=sz, corr=corr)
