"""Figures of the recorded trials: theta and theta_dot of every trial of a profile with their envelope.

:func:`trials_figure` draws one column of two panels per profile: theta [rad] and theta_dot
[rad/s] of each trial against the aligned time (0 = the trials' mean motion onset,
:func:`sysid.data.alignment.align_trials`), the envelope of the trials shaded (the paper's
Fig. 6 c "Exp"), the onsets marked by a vertical line and the launches by crosses. A trial whose
leg never launches within the recording (a stuck release) is drawn dashed against its recording
time (shifted by the profile's mean onset when other trials launched) and labelled.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sysid.data.alignment import AlignedProfile, align_trials
from sysid.data.preprocess import Kinematics

__all__ = ["trials_figure"]


def _draw_profile(ax_th, ax_om, pid: str, kin: Sequence[Kinematics], aligned: AlignedProfile, label: str) -> None:
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
    env = aligned.envelope()
    if aligned.n_trials:
        ax_th.fill_between(env["t_s"] * 1e3, env["theta_min"], env["theta_max"], color="0.8", label="envelope")
        ax_om.fill_between(env["t_s"] * 1e3, env["theta_dot_min"], env["theta_dot_max"], color="0.8", label="envelope")
    shift = {tid: s for tid, s in zip(aligned.trial_ids, aligned.shift_s)}
    onset_mean = np.mean([k.t_onset_s for k in kin if k.launched]) if aligned.n_trials else math.nan
    for n, k in enumerate(kin):
        c = colors[n % len(colors)]
        if k.trial_id in shift:
            tt = (k.t_s - shift[k.trial_id]) * 1e3
            ax_th.plot(tt, k.theta_rad, color=c, lw=0.8, label=k.trial_id)
            ax_om.plot(tt, k.theta_dot_rad_s, color=c, lw=0.8)
            tl = (k.t_launch_s - shift[k.trial_id]) * 1e3
            ax_th.plot([tl], [k.theta_launch_rad], "x", color=c, ms=7, mew=1.5)
            ax_om.plot([tl], [k.omega_launch_rad_s], "x", color=c, ms=7, mew=1.5)
            to = (k.t_onset_s - shift[k.trial_id]) * 1e3
            for ax in (ax_th, ax_om):
                ax.axvline(to, color=c, lw=0.6, ls=":")
        else:
            ref = k.t_onset_s if math.isfinite(k.t_onset_s) else (onset_mean if math.isfinite(onset_mean) else k.t_s[0])
            tt = (k.t_s - ref) * 1e3
            what = "stuck: no launch" if k.status == "stuck" else "no launch within recording"
            ax_th.plot(tt, k.theta_rad, color=c, lw=0.8, ls="--", label=f"{k.trial_id} ({what})")
            ax_om.plot(tt, k.theta_dot_rad_s, color=c, lw=0.8, ls="--")
    sp = aligned.spread()
    title = f"{pid}: {label}"
    if aligned.n_trials >= 2:
        title += f"\nspread {sp.theta_rad:.3f} rad, {sp.theta_dot_rad_s:.1f} rad/s; launch {np.mean(aligned.omega_launch_rad_s):.1f} rad/s"
    ax_th.set_title(title, fontsize=8)
    ax_th.set_ylabel("theta [rad]")
    ax_om.set_ylabel("theta_dot [rad/s]")
    ax_om.set_xlabel("time since mean motion onset [ms]" if aligned.n_trials else "time since recording start [ms]")
    ax_th.legend(fontsize=6, loc="upper left")
    for ax in (ax_th, ax_om):
        ax.grid(alpha=0.3)


def trials_figure(profiles: Sequence[tuple[str, str, Sequence[Kinematics]]]) -> Figure:
    """Figure of ``(profile_id, description, kinematics)`` groups: two panels (theta, theta_dot) per profile."""
    n = len(profiles)
    ncols = min(4, n)
    nrows = int(math.ceil(n / ncols))
    fig = Figure(figsize=(4.2 * ncols, 5.0 * nrows))
    FigureCanvasAgg(fig)
    outer = fig.add_gridspec(nrows, ncols, hspace=0.45, wspace=0.3, top=1.0 - 0.5 / (5.0 * nrows), bottom=0.6 / (5.0 * nrows))
    for i, (pid, label, kin) in enumerate(profiles):
        inner = outer[i // ncols, i % ncols].subgridspec(2, 1, hspace=0.08)
        ax_th = fig.add_subplot(inner[0])
        ax_om = fig.add_subplot(inner[1], sharex=ax_th)
        ax_th.tick_params(labelbottom=False)
        _draw_profile(ax_th, ax_om, pid, kin, align_trials(kin), label)
    return fig
