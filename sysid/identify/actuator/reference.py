"""The EMPS benchmark's published reference values, and the relative error they are stated in.

:data:`EMPS_REFERENCE` holds the estimates and errors of Janot, Gautier & Brunot (2019) in this
package's parameter names (``datasets/emps/README.md``); :func:`relative_error` is the
benchmark's error measure, ``|measured - predicted| / |measured|``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EMPS_REFERENCE", "relative_error"]

#: Published reference values of the EMPS benchmark (datasets/emps/README.md; Janot, Gautier &
#: Brunot 2019, EMPS_Description.pdf sections 3.4 and 4.2), in this package's parameter names.
#: Relative errors are fractions: |u - W theta| / |u| after the benchmark's filtering.
EMPS_REFERENCE = {
    "source": "Janot, Gautier, Brunot (2019), Data Set and Reference Models of EMPS, "
              "EMPS_Description.pdf sections 3.4 and 4.2 (datasets/emps/README.md)",
    "symmetric": {
        "estimates": {"mass": {"value": 95.1089, "std": 0.1085}, "viscous": {"value": 203.5034, "std": 1.1460},
                      "coulomb": {"value": 20.3935, "std": 0.1012}, "offset": {"value": -3.1648, "std": 0.0444}},
        "condition_number": 25.99,
        "fit_force_relative_error": 0.0408,
        "cross_test_force_relative_error": 0.0598,
        "simulation_force_relative_error": {"estimation": 0.0585, "cross_test": 0.0894},
    },
    "asymmetric": {
        "estimates": {"mass": {"value": 95.1540}, "viscous_pos": {"value": 166.7061},
                      "coulomb_pos": {"value": 20.1440}, "viscous_neg": {"value": 240.4236},
                      "coulomb_neg": {"value": 20.6277}},
        "fit_force_relative_error": 0.0311,
    },
}


def relative_error(measured: np.ndarray, predicted: np.ndarray) -> float:
    """Relative RMS error ``|measured - predicted|_2 / |measured|_2`` (a fraction, not percent).

    Parameters
    ----------
    measured, predicted : ndarray, shape (n,)
        Any unit, the same for both.
    """
    measured, predicted = np.asarray(measured, float), np.asarray(predicted, float)
    den = float(np.linalg.norm(measured))
    return float(np.linalg.norm(measured - predicted) / den) if den > 0 else float("nan")
