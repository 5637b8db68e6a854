"""Identification: the trial fit of the rotor parameters and the actuator bench identification.

The trial fit, in the order of its data flow:

* :mod:`sysid.identify.trial_fit`: :class:`TrialFitter`, the estimator (sklearn contract:
  ``fit(dataset) -> self``, learned attributes end in ``_``);
* :mod:`sysid.identify.simulation`: the batched simulation of many parameter sets x trials;
* :mod:`sysid.identify.uncertainty`: the Gauss-Newton covariance at the solution;
* :mod:`sysid.identify.regimes`: per-profile errors and the regime where the model fails;
* :mod:`sysid.identify.report`: the ``report.json`` dict;
* :mod:`sysid.identify.runner`: :func:`fit_dataset` (folder in, :class:`FitOutcome` out, ``write``).

The actuator bench identification is :mod:`sysid.identify.actuator`.
"""

from sysid.identify.runner import FitOptions, FitOutcome, fit_dataset
from sysid.identify.trial_fit import DEFAULT_FIT, FitError, TrialFitter

__all__ = ["DEFAULT_FIT", "FitError", "FitOptions", "FitOutcome", "TrialFitter", "fit_dataset"]
