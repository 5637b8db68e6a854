"""The trial fit's report: everything ``python -m sysid.fit`` writes to ``report.json``, as a dict.

Keys: ``converged``, ``message`` (the optimiser's, plus the parameters at a bound), ``cost``,
``nfev``, ``fit_time_s``, ``loss``, ``friction_law``, ``n_trials_fitted``, ``n_trials_scored``,
``exclude_below_rad_s``, ``estimates`` (per parameter: ``value``, ``std``, ``ci95``, ``start``,
``bounds``), ``correlation`` (``names``, ``matrix``), ``offsets_s`` and ``offsets_std_s`` (per
trial [s]), ``profiles`` and ``regime`` (:mod:`sysid.identify.regimes`), ``skipped_trials``
(``trial_id``, ``why``: loaded trials that :func:`sysid.data.trials.prepare_trials` left out),
``rejected_trials`` (``trial_id``, ``file``, ``why``: manifest rows that
:func:`sysid.data.dataset.load_dataset` refused to load, so never prepared), ``notes`` and
``uncertainty`` (how to read the intervals).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["fit_report"]

UNCERTAINTY_NOTE = ("Gauss-Newton covariance s^2 (J^T J)^-1 of the robustly weighted residuals; residuals "
                    "are correlated in time, so the intervals are optimistic")


def fit_report(fitter, *, message: str, elapsed_s: float, n_fitted: int, skipped: Sequence[dict],
               notes: Sequence[str], rejected: Sequence[dict] = ()) -> dict:
    """The report dict of a fitted :class:`~sysid.identify.trial_fit.TrialFitter` (module notes).

    ``skipped`` are the preparation's skips (``trial_id``, ``why``), ``rejected`` the loader's
    rejections (``trial_id``, ``file``, ``why``); they are reported under separate keys.
    """
    return {
        "converged": fitter.converged_,
        "message": message,
        "cost": fitter.cost_,
        "nfev": fitter.nfev_,
        "fit_time_s": float(elapsed_s),
        "loss": fitter.loss,
        "friction_law": str(fitter.params.friction.law),
        "n_trials_fitted": int(n_fitted),
        "n_trials_scored": len(fitter.offsets_),
        "exclude_below_rad_s": fitter.exclude_below,
        "estimates": {n: {"value": fitter.estimates_[n], "std": fitter.std_[n], "ci95": list(fitter.ci95_[n]),
                          "start": float(p0), "bounds": list(fitter.bounds[n])}
                      for n, p0 in zip(fitter.fit_names, fitter.start_values)},
        "correlation": {"names": list(fitter.fit_names), "matrix": np.nan_to_num(fitter.corr_).round(6).tolist()},
        "offsets_s": fitter.offsets_,
        "offsets_std_s": fitter.offsets_std_,
        "profiles": fitter.profiles_,
        "regime": fitter.regime_,
        "skipped_trials": list(skipped),
        "rejected_trials": list(rejected),
        "notes": list(notes),
        "uncertainty": UNCERTAINTY_NOTE,
    }
