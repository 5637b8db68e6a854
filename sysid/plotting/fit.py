"""Figures of the trial fit (matplotlib, Agg backend): the paper's Fig. 6.

* :func:`plot_tracking` (Fig. 6 a/b): the largest angle and rate error per profile against its
  recorded launch speed, failing profiles in red, the thresholds dashed.
* :func:`plot_trials` (Fig. 6 c): for three profiles (slowest, middle, fastest) the envelope of
  the trials' recorded angle and rate (command time, rest-corrected) against the fitted model.

Both take a fitted :class:`sysid.identify.trial_fit.TrialFitter` and write one PNG to ``path``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_tracking", "plot_trials"]


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_tracking(fitter, path) -> None:
    """Fig. 6 a/b: max angle and rate error per profile against launch speed (``fitter.profiles_``)."""
    plt = _pyplot()
    P = fitter.profiles_
    w = [p["launch_omega_rad_s"] for p in P]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for a, key, tol, lab in ((ax[0], "max_angle_error_rad", fitter.regime_angle_tol, "max angle error [rad]"),
                             (ax[1], "max_omega_error_rad_s", fitter.regime_omega_tol, "max rate error [rad/s]")):
        c = ["tab:red" if p["fails"] else "tab:blue" for p in P]
        a.scatter(w, [p[key] for p in P], c=c)
        for p in P:
            a.annotate(p["profile_id"], (p["launch_omega_rad_s"], p[key]), fontsize=7)
        a.axhline(tol, ls="--", c="gray")
        a.set_xlabel("recorded launch speed [rad/s]")
        a.set_ylabel(lab)
    w_f = fitter.regime_.get("model_fails_below_launch_omega_rad_s")
    fig.suptitle("model error per profile" + (f" (fails below ~{w_f:.1f} rad/s)" if w_f else ""))
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)


def plot_trials(fitter, path) -> None:
    """Fig. 6 c: fitted model against the envelope of the trials for three profiles (slow, mid, fast)."""
    plt = _pyplot()
    P = fitter.profiles_
    pick = [P[0], P[len(P) // 2], P[-1]] if len(P) >= 3 else P
    theta0 = fitter.theta0
    fig, ax = plt.subplots(2, len(pick), figsize=(4 * len(pick), 6), squeeze=False)
    for c, p in enumerate(pick):
        grid = None
        ths, oms, sims, simo = [], [], [], []
        for k, td in enumerate(fitter.scored_):
            if td.kin.profile_id != p["profile_id"]:
                continue
            tt = td.kin.t_s - td.offset
            if grid is None:
                grid = np.linspace(-0.005, float(td.kin.t_launch_s - td.offset) + 0.005, 400)
            th = td.kin.theta_rad - td.kin.theta_rest_rad + theta0
            ths.append(np.interp(grid, tt, th))
            oms.append(np.interp(grid, tt, td.kin.theta_dot_rad_s))
            a, b, _ = fitter.dense_.eval(k, grid)
            sims.append(a)
            simo.append(b)
        for r, (d, s, lab) in enumerate(((ths, sims, "theta [rad]"), (oms, simo, "theta_dot [rad/s]"))):
            d = np.array(d)
            ax[r, c].fill_between(grid * 1e3, d.min(0), d.max(0), color="tab:blue", alpha=0.35, label="trials")
            ax[r, c].plot(grid * 1e3, np.mean(s, 0), "k-", lw=1.2, label="fitted model")
            ax[r, c].set_ylabel(lab)
            ax[r, c].set_xlabel("time from command start [ms]")
        ax[0, c].set_title(f"{p['profile_id']}: {p['launch_omega_rad_s']:.1f} rad/s")
        ax[0, c].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)
