"""Figures of the shooting solver: the target map (``targets.png``, the paper's Fig. 5).

:func:`targets_figure` draws, for a :class:`sysid.control.shooting.ShootingResult` over a grid of
targets, the achieved against the target launch rate and time, the distance of the closest point
found, and the commanded and delivered force, ``theta`` and ``theta_dot`` of representative
targets (:func:`representative_targets`, re-simulated densely).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np
import torch

from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END, simulate

if TYPE_CHECKING:                                   # annotations only: plotting does not import control
    from sysid.control.shooting import ShootingResult

__all__ = ["representative_targets", "result_conv_grid", "targets_figure"]


def representative_targets(result: ShootingResult, count: int = 3) -> list[int]:
    """Indices of ``count`` converged targets spanning the launch rates (lowest, middle, highest
    ``omega*``), each taken near the middle of the target launch times."""
    conv = np.nonzero(result.converged)[0]
    if conv.size == 0:
        return []
    tg = result.targets[conv]
    t_mid = np.median(np.unique(tg[:, 1]))
    oms = np.unique(tg[:, 0])
    picks: list[int] = []
    for q in np.linspace(0.0, 1.0, count):
        w = oms[int(round(q * (oms.size - 1)))]
        same = conv[tg[:, 0] == w]
        i = same[np.argmin(np.abs(result.targets[same, 1] - t_mid))]
        if i not in picks:
            picks.append(int(i))
    return picks


def targets_figure(result: ShootingResult, model: AbstractHybridModel, params: CatapultParams, *,
                   representative: Optional[Sequence[int]] = None, dt: float = DEFAULT_DT,
                   t_end: float = DEFAULT_T_END, title: Optional[str] = None):
    """``targets.png`` (the paper's Fig. 5): achieved against target launch rate (a) and time (b),
    and (c) commanded and delivered force, ``theta`` and ``theta_dot`` of representative targets.

    Parameters
    ----------
    result
        A target map (:class:`ShootingResult`).
    model, params
        What was solved (the representative knots are re-simulated densely).
    representative
        Target indices for panel (c) (default :func:`representative_targets`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from sysid.plotting.launch import command_curve

    fig = Figure(figsize=(13.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 3)
    ax_w, ax_t, ax_e = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[0, 2])
    ax_f, ax_th, ax_om = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1]), fig.add_subplot(gs[1, 2])
    c = result.converged
    tg = result.targets
    # (a) omega achieved vs target, coloured by target time
    for ax, k, scale, unit, name in ((ax_w, 0, 1.0, "rad/s", r"\omega_{launch}"), (ax_t, 1, 1e3, "ms", "t_{launch}")):
        ach = (result.omega if k == 0 else result.t_launch) * scale
        other = tg[:, 1 - k] * (1e3 if k == 0 else 1.0)
        sc = ax.scatter(tg[c, k] * scale, ach[c], c=other[c], s=14, cmap="viridis", label="converged")
        ax.scatter(tg[~c, k] * scale, ach[~c], c="none", edgecolors="C3", s=16, lw=0.8, marker="o",
                   label="not reached (closest point)")
        lim = [np.nanmin(tg[:, k]) * scale, np.nanmax(tg[:, k]) * scale]
        ax.plot(lim, lim, "k--", lw=0.8)
        cb = fig.colorbar(sc, ax=ax)
        cb.set_label("target launch time [ms]" if k == 0 else r"target $\omega$ [rad/s]")
        ax.set_xlabel(f"target ${name}$ [{unit}]")
        ax.set_ylabel(f"achieved ${name}$ [{unit}]")
        ax.legend(fontsize=7.5, loc="upper left")
        ax.grid(alpha=0.3)
    ax_w.set_title("(a) launch rate", fontsize=9)
    ax_t.set_title("(b) launch time", fontsize=9)
    # distance map over the target grid
    W, T = np.unique(tg[:, 0]), np.unique(tg[:, 1])
    if W.size * T.size == tg.shape[0] and W.size > 1 and T.size > 1:
        grid = np.full((W.size, T.size), np.nan)
        iw, it = np.searchsorted(W, tg[:, 0]), np.searchsorted(T, tg[:, 1])
        grid[iw, it] = result.distance
        from sysid.plotting.sweep import edges

        mesh = ax_e.pcolormesh(edges(T * 1e3), edges(W), np.log10(np.maximum(grid, 1e-4)), cmap="magma_r",
                               shading="flat")
        cb = fig.colorbar(mesh, ax=ax_e)
        cb.set_label(r"log$_{10}$ distance to target (1 rad/s $\equiv$ 1 ms)")
        ax_e.contour(T * 1e3, W, result_conv_grid(result, W, T), levels=[0.5], colors="C0", linewidths=1.0)
        ax_e.set_xlabel("target launch time [ms]")
        ax_e.set_ylabel(r"target $\omega$ [rad/s]")
        ax_e.set_title("distance of the closest point found (blue: converged region)", fontsize=9)
    else:
        ax_e.hist(np.log10(np.maximum(result.distance, 1e-4)), bins=30, color="C0")
        ax_e.set_xlabel(r"log$_{10}$ distance to target")
        ax_e.set_ylabel("targets")
    # (c) representative profiles
    reps = list(representative) if representative is not None else representative_targets(result)
    if reps:
        knots = torch.as_tensor(result.knots[reps])
        prof = Knots(knots, result.knot_dt)
        with torch.no_grad():
            sim = simulate(model, params, prof, dt=dt, t_end=t_end, dense=True, throw=False)
        t_hi = float(np.nanmax(result.t_launch[reps])) * 1.1
        td = np.linspace(0.0, t_hi, 1500)
        for q, i in enumerate(reps):
            col = f"C{q}"
            tr = sim.trajectory.row(q)
            lab = (f"target ({tg[i, 0]:.1f} rad/s, {tg[i, 1] * 1e3:.0f} ms)")
            _, cmd = command_curve(model, params, prof, td, q)
            ax_f.plot(td * 1e3, cmd, color=col, lw=1.3, label=f"commanded, {lab}")
            moving = (tr["state"] != "pre") & (tr["state"] != "post")
            ax_f.plot(tr["t"][moving] * 1e3, tr["delivered"][moving], color=col, lw=1.0, ls="--")
            keep = tr["t"] <= t_hi
            ax_th.plot(tr["t"][keep] * 1e3, tr["theta"][keep], color=col, lw=1.3, label=lab)
            ax_om.plot(tr["t"][keep] * 1e3, tr["theta_dot"][keep], color=col, lw=1.3, label=lab)
            ax_om.plot([result.t_launch[i] * 1e3], [result.omega[i]], "o", color=col, ms=4)
        ax_f.plot([], [], "k--", lw=1.0, label="delivered (line tension), dashed")
        ax_f.axhline(0.0, color="0.4", lw=0.6)
        ax_f.set_ylabel("flexor force [N]")
        ax_f.legend(fontsize=6.5, loc="lower left")
        ax_th.axhline(float(params.extensor.theta_k), color="0.4", ls=":", lw=0.8)
        ax_th.set_ylabel(r"$\theta$ [rad]")
        ax_om.set_ylabel(r"$\dot\theta$ [rad/s]")
        ax_om.legend(fontsize=6.5, loc="upper left")
        for ax in (ax_f, ax_th, ax_om):
            ax.set_xlabel("t [ms] (command start at 0)")
            ax.grid(alpha=0.3)
        ax_f.set_title("(c) forces of three representative targets", fontsize=9)
        ax_th.set_title(r"(c) leg angle (dotted: $\theta_k$)", fontsize=9)
        ax_om.set_title("(c) leg rate (dots: launch)", fontsize=9)
    n_c = int(c.sum())
    fig.suptitle(title or (f"{model.name} model, direct single shooting: {n_c}/{c.size} targets within "
                           f"{result.tolerances[0]:g} rad/s and {result.tolerances[1] * 1e3:g} ms, "
                           f"{result.wall_time_s:.1f} s"), fontsize=10)
    return fig


def result_conv_grid(result: ShootingResult, W: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Converged flags of a full target grid as a ``(len(W), len(T))`` float array."""
    g = np.zeros((W.size, T.size))
    g[np.searchsorted(W, result.targets[:, 0]), np.searchsorted(T, result.targets[:, 1])] = result.converged
    return g
