"""Fit time of ``sysid.fit.TrialFitter`` on the bundled dataset (20 profiles x 5 trials), with a baseline.

    .venv/bin/python benchmarks/bench_fit.py [--dataset datasets/virtual-rig-v1] [--starts 1]

The baseline is scipy ``least_squares`` with finite differences over the solve_ivp reference
model (:func:`sysid.reference.simulate_reference`), one trial at a time. The reference returns no
dense trajectory, so a full baseline fit cannot be run as such; what is timed is its cost per
Jacobian: ``n_trials x (n_params + 1)`` reference simulations (the offsets' columns are free),
times the number of Jacobians our fit needed. That is a lower bound on the baseline's fit time.
"""

from __future__ import annotations

import argparse
import time
import warnings

from sysid.dataset import load_dataset
from sysid.fit import TrialFitter
from sysid.params import load_params
from sysid.reference import RefCommand, simulate_reference


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="datasets/virtual-rig-v1")
    ap.add_argument("--starts", type=int, default=1)
    args = ap.parse_args()
    params = load_params().replace(**{"friction.law": "stribeck"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_dataset(args.dataset)
    t0 = time.perf_counter()
    f = TrialFitter(params, n_starts=args.starts).fit(ds)
    t_fit = time.perf_counter() - t0
    n_t, n_p = f.report_["n_trials_fitted"], len(f.fit_names)
    # baseline: reference simulations of a few trials, scaled to one Jacobian
    sample = [tr for tr in ds.trials if tr.profile is not None][:10]
    t0 = time.perf_counter()
    for tr in sample:
        simulate_reference("rotor", params, RefCommand.from_profile(tr.profile.to_profile()), t_end=0.4)
    per_sim = (time.perf_counter() - t0) / len(sample)
    per_jac = per_sim * n_t * (n_p + 1)
    n_jac = max(1, f.nfev_)
    print(f"{'':28s}{'ours (batched torch)':>24s}{'baseline (solve_ivp + FD)':>28s}")
    print(f"{'trials fitted':28s}{n_t:>24d}{n_t:>28d}")
    print(f"{'one Jacobian [s]':28s}{'(in fit)':>24s}{per_jac:>28.1f}")
    print(f"{'fit [s]':28s}{t_fit:>24.1f}{per_jac * n_jac:>27.1f}+")
    print(f"evaluations: {f.nfev_}; converged {f.converged_}; regime: {f.regime_['summary']}")


if __name__ == "__main__":
    main()
