"""Figures of the polynomial sweeps: launch rate and time over ``(t_d, n)`` (the paper's Fig. 4 a/b, d/e)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    from sysid.control.sweep import SweepResult

__all__ = ["edges", "sweep_figure"]


def edges(v: np.ndarray) -> np.ndarray:
    """Cell edges for ``pcolormesh`` around the centres ``v`` (shape ``(M,)`` -> ``(M + 1,)``)."""
    if v.size == 1:
        w = 0.05 * abs(v[0]) or 0.5
        return np.array([v[0] - w, v[0] + w])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def sweep_figure(result: SweepResult, title: Optional[str] = None):
    """Heat maps of launch time [ms] and launch rate [rad/s] over ``t_d`` [s] and ``n`` (Fig. 4 a/b, d/e).

    Grid points without a launch are hatched grey; launches before the spring's end (``theta <
    theta_k``) are marked with a dot. Returns a :class:`matplotlib.figure.Figure` (Agg canvas).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    xe, ye = edges(result.t_d), edges(result.n)
    not_full = result.launched & ~result.full_stroke
    for ax, data, label, cmap in ((axes[0], result.t_launch * 1e3, "launch time $t_{launch}$ [ms]", "viridis"),
                                  (axes[1], result.omega_launch, r"launch rate $\omega_{launch}$ [rad/s]", "magma")):
        ax.set_facecolor("0.85")
        m = np.ma.masked_invalid(np.where(result.launched, data, np.nan))
        mesh = ax.pcolormesh(xe, ye, m.T, cmap=cmap, shading="flat")
        cb = fig.colorbar(mesh, ax=ax)
        cb.set_label(label)
        if not_full.any():
            ii, jj = np.nonzero(not_full)
            ax.plot(result.t_d[ii], result.n[jj], "w.", ms=3, label=r"launch before $\theta_k$")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel("decay time $t_d$ [s]")
        ax.set_ylabel("exponent $n$ [-]")
        rng = result._range(data if "ms" not in label else result.t_launch)
        if rng["min"] is not None:
            unit, scale = ("ms", 1e3) if "ms" in label else ("rad/s", 1.0)
            ax.set_title(f"{rng['min'] * scale:.3f} to {rng['max'] * scale:.3f} {unit}", fontsize=9)
    if title is None:
        title = (f"{result.model} model, $f_0$ = {result.f0:.3f} N: polynomial decay $f_0(1-(t/t_d)^n)$, "
                 f"{result.t_d.size} x {result.n.size} grid")
    fig.suptitle(title, fontsize=10)
    return fig
