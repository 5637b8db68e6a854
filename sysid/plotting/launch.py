"""Figures of simulated launches (matplotlib, Agg backend, no pyplot global state).

:func:`launch_figure` draws the panel of the paper's Fig. 4(c)/(f) for one row of a dense
simulation: commanded and delivered flexor force, leg angle and leg rate against time, on
three stacked axes sharing ``t``, with the hybrid states shaded and the launch marked.

The commanded force is evaluated densely from the profile itself (not only at the
simulator's steps) and clipped the model's way (:meth:`command_limits`: ``[-f_max, f_max]``
for the rotordynamics model, ``>= 0`` for the simple model); where clipping changed it, the
raw command is drawn too.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sysid._errors import InputError
from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import AbstractProfile, Knots, PolyDecay
from sysid.solver.simulator import SimResult

__all__ = ["launch_figure", "command_curve", "STATE_COLORS"]

#: Shading colour of each public hybrid state (docs/physics.md, "Hybrid states").
STATE_COLORS = {
    "pre": "#d9d9d9",
    "spring": "#c6dbef",
    "spring_taut": "#c6dbef",
    "spring_slack": "#fdd0a2",
    "nospring_taut": "#c7e9c0",
    "free": "#dadaeb",
    "post": "#f2f2f2",
}


def _profile_horizon(profile: AbstractProfile, row: int) -> float:
    """Time [s] after which the raw command is constant (0 if unknown)."""
    if isinstance(profile, PolyDecay):
        return float(profile.t_d[row])
    if isinstance(profile, Knots):
        return float(profile.horizon)
    return 0.0


def command_curve(model: AbstractHybridModel, params: CatapultParams, profile: AbstractProfile,
                  t: np.ndarray, row: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Raw and clipped command [N] of profile row ``row`` at times ``t`` [s], shape ``(M,)`` each.

    The clipping is the model's: ``clip(raw, lo, hi)`` with ``(lo, hi) = model.command_limits(params)``.
    """
    ref = profile.index(torch.tensor([row]))
    dtype = torch.float64
    tt = torch.as_tensor(np.asarray(t, dtype=float), dtype=dtype)
    rows = ref.index(torch.zeros(tt.shape[0], dtype=torch.long))  # one row per time point
    with torch.no_grad():
        raw = rows.value(tt).detach().cpu().numpy().astype(float)
    lo, hi = model.command_limits(params)
    lo = float(lo.detach().reshape(-1)[0]) if isinstance(lo, torch.Tensor) else float(lo)
    hi = float(hi.detach().reshape(-1)[0]) if isinstance(hi, torch.Tensor) else float(hi)
    return raw, np.clip(raw, lo, hi)


def _segments(modes: list[tuple[str, float]], t_stop: float) -> list[tuple[str, float, float]]:
    """``(state, t_start, t_end)`` for each state with a duration, in order."""
    out = []
    for k, (name, t0) in enumerate(modes):
        t1 = modes[k + 1][1] if k + 1 < len(modes) else t_stop
        if t1 > t0:
            out.append((name, t0, t1))
    return out


def launch_figure(result: SimResult, model: AbstractHybridModel, params: CatapultParams, profile: AbstractProfile,
                  *, row: int = 0, title: Optional[str] = None, n_dense: int = 2000, flight=None) -> Figure:
    """Fig. 4(c)/(f)-style panel of row ``row`` of a dense simulation.

    Parameters
    ----------
    result
        Output of :func:`sysid.simulate` called with ``dense=True``.
    model, params, profile
        What was simulated (the profile is re-evaluated densely for the commanded force).
    row
        Batch row to draw.
    title
        Figure title (default: model name and launch values).
    n_dense
        Number of points of the dense command curve.
    flight
        Optional :class:`sysid.solver.flight.Flight` of the same rows with its trajectory: adds a
        panel of the ball's flight (height against distance [m], apex and landing marked).

    Returns
    -------
    matplotlib.figure.Figure
        Three axes sharing ``t`` [s]: force [N] (commanded, clipped; delivered to the leg),
        ``theta`` [rad], ``theta_dot`` [rad/s]. States are shaded, the launch is a vertical line.
        Save it with ``fig.savefig(path)`` (Agg canvas).
    """
    if result.trajectory is None:
        raise InputError("launch_figure: the result has no trajectory (simulate with dense=True)")
    tr = result.trajectory.row(row)
    t = tr["t"]
    launched = bool(result.launched[row])
    t_launch = float(result.t_launch[row]) if launched else math.nan
    om_launch = float(result.omega_launch[row]) if launched else math.nan
    th_launch = float(result.theta_launch[row]) if launched else math.nan

    t_stop = float(t[-1]) if t.size else 0.0
    t_max = max(t_stop, _profile_horizon(profile, row)) * 1.05 or 0.01
    t_dense = np.linspace(0.0, t_max, n_dense)
    raw, cmd = command_curve(model, params, profile, t_dense, row)

    fig = Figure(figsize=(7.0 if flight is None else 12.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    if flight is None:
        ax_f, ax_th, ax_om = fig.subplots(3, 1, sharex=True)
    else:
        grid = fig.add_gridspec(3, 2, width_ratios=(1.0, 0.8))
        ax_f = fig.add_subplot(grid[0, 0])
        ax_th = fig.add_subplot(grid[1, 0], sharex=ax_f)
        ax_om = fig.add_subplot(grid[2, 0], sharex=ax_f)
        _flight_axes(fig.add_subplot(grid[:, 1]), flight, row)

    # states: shaded spans (legend once per state)
    modes = result.modes(row)
    seen: set[str] = set()
    for name, a, b in _segments(modes, max(t_stop, t_max)):
        for ax in (ax_f, ax_th, ax_om):
            ax.axvspan(a, b, color=STATE_COLORS.get(name, "#eeeeee"), alpha=0.6, lw=0,
                       label=(name if (ax is ax_th and name not in seen) else None))
        seen.add(name)

    if np.any(np.abs(raw - cmd) > 1e-12):
        ax_f.plot(t_dense, raw, color="0.45", ls=":", lw=1.0, label="raw command (clipped)")
    ax_f.plot(t_dense, cmd, color="C0", lw=1.6, label="commanded $f_{fc}$")
    # before release the leg rests on its stop (the line force is not resolved), after launch the
    # projectile is gone: draw the delivered force over the moving phase only
    moving = (tr["state"] != "pre") & (tr["state"] != "post")
    ax_f.plot(t[moving], tr["delivered"][moving], color="C3", lw=1.4, label="delivered to leg")
    ax_f.axhline(0.0, color="0.3", lw=0.6)
    ax_f.set_ylabel("flexor force [N]")
    ax_f.legend(loc="best", fontsize=8)

    ax_th.plot(t, tr["theta"], color="C2", lw=1.6)
    ax_th.axhline(float(params.extensor.theta_k), color="0.4", lw=0.8, ls="--")
    ax_th.text(t_max, float(params.extensor.theta_k), r"$\theta_k$ ", ha="right", va="bottom", fontsize=8,
               color="0.3")
    ax_th.set_ylabel(r"$\theta$ [rad]")
    ax_th.legend(loc="center left", fontsize=8, title="state", title_fontsize=8)

    ax_om.plot(t, tr["theta_dot"], color="C1", lw=1.6)
    ax_om.set_ylabel(r"$\dot\theta$ [rad/s]")
    ax_om.set_xlabel("t [s] (command start at 0)")
    ax_om.set_xlim(0.0, t_max)

    if launched:
        for ax in (ax_f, ax_th, ax_om):
            ax.axvline(t_launch, color="k", ls="--", lw=1.0)
        ax_om.plot([t_launch], [om_launch], "ko", ms=4)
        ax_om.annotate(f"launch {t_launch * 1e3:.2f} ms, {om_launch:.2f} rad/s", (t_launch, om_launch),
                       xytext=(-6, -4), textcoords="offset points", ha="right", va="top", fontsize=8)
        ax_th.plot([t_launch], [th_launch], "ko", ms=4)
    if title is None:
        title = (f"{result.model} model: launch at t = {t_launch:.5f} s, omega = {om_launch:.3f} rad/s"
                 if launched else f"{result.model} model: no launch before t = {t_stop:.3f} s")
    fig.suptitle(title, fontsize=10)
    return fig


def _flight_axes(ax, flight, row: int) -> None:
    """The ball's path (``flight.xy`` of ``row``), the release point, apex and landing."""
    ax.set_xlabel("distance from the knee [m]")
    ax.set_ylabel("height [m]")
    ax.set_title("flight", fontsize=9)
    ax.axhline(0.0, color="0.3", lw=0.8)
    if flight.xy is None or not bool(flight.landed[row]):
        ax.text(0.5, 0.5, "no launch: no flight", ha="center", va="center", transform=ax.transAxes)
        return
    xy = flight.xy[row].detach().cpu().numpy()
    ax.plot(xy[:, 0], xy[:, 1], color="C4", lw=1.6, label="drag" if flight.drag else "no drag")
    ax.plot([float(flight.release_x_m[row])], [float(flight.release_y_m[row])], "ko", ms=4)
    rng, apex = float(flight.range_m[row]), float(flight.apex_m[row])
    ax.plot([rng], [float(xy[-1, 1])], "kv", ms=6)
    ax.annotate(f"lands at {rng:.3f} m, t = {float(flight.t_arrival_s[row]):.3f} s", (rng, float(xy[-1, 1])),
                xytext=(-4, 8), textcoords="offset points", ha="right", fontsize=8)
    ax.axhline(apex, color="0.6", lw=0.6, ls=":")
    ax.text(0.0, apex, f" apex {apex:.3f} m", va="bottom", fontsize=8, color="0.3")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize=8)
