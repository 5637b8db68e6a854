"""Figure of the reachable set of launches ``(t_launch, omega_launch)``, with sweep families and targets."""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    from sysid.control.reachable import ReachableSet

__all__ = ["reachable_figure"]


def reachable_figure(rs: ReachableSet, sweeps: Optional[dict] = None, targets=None, *, title: Optional[str] = None):
    """``reachable.png``: the reachable ``(t_launch, omega)`` set against the ``(t_d, n)`` families.

    Parameters
    ----------
    rs
        The reachable set (full stroke band, boundary points, fizzle band, library outcomes).
    sweeps
        ``{label: SweepResult}`` of polynomial-decay families to overlay (e.g. simple and rotor).
    targets
        Optional :class:`sysid.control.shooting.ShootingResult` of a target map (converged / not).

    Returns
    -------
    matplotlib.figure.Figure
        Two panels sharing ``t`` [s]: the launch-rate range 70-135 rad/s (full-stroke set and the
        families), and 0-15 rad/s (the fizzle branch).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.5, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax, axf = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    lib = rs.library
    ax.plot(lib["t"][lib["full"]], lib["omega"][lib["full"]], ".", color="0.75", ms=1.5, zorder=1,
            label="seed library (step profiles)")
    tn, lo, hi = rs._nodes()
    ax.fill_between(tn, lo, hi, color="C0", alpha=0.25, lw=0, zorder=2,
                    label=f"reachable, rotor + knots within [{rs.info['bounds_N'][0]:g}, {rs.info['bounds_N'][1]:g}] N"
                          f" (area {rs.area():.2f} rad)")
    ax.plot(tn, lo, "-", color="C0", lw=1.2, zorder=3)
    ax.plot(tn, hi, "-", color="C0", lw=1.2, zorder=3)
    ax.plot(rs.t_at_min, rs.omega_min, "v", color="C0", ms=4, zorder=4, label="boundary solves (min / max omega)")
    ax.plot(rs.t_at_max, rs.omega_max, "^", color="C0", ms=4, zorder=4)
    colors = {"simple": "C3", "rotor": "C2"}
    for k, (label, sw) in enumerate((sweeps or {}).items()):
        ok = sw.launched
        area = sw.area()
        ax.plot(sw.t_launch[ok], sw.omega_launch[ok], "o", ms=2.2, alpha=0.7, color=colors.get(sw.model, f"C{k + 4}"),
                zorder=5, label=f"{label}: (t_d, n) family, f0 = {sw.f0:.2f} N (area {area:.2f} rad)")
    if targets is not None:
        c = targets.converged
        ax.plot(targets.targets[c, 1], targets.targets[c, 0], "+", color="k", ms=4, mew=0.8, zorder=6,
                label="map targets: converged")
        ax.plot(targets.targets[~c, 1], targets.targets[~c, 0], "x", color="C1", ms=3.5, mew=0.8, zorder=6,
                label="map targets: not reached")
    ax.axvline(rs.t_fastest, color="0.4", ls=":", lw=0.8)
    ax.set_ylabel(r"launch rate $\omega_{launch}$ [rad/s]")
    ax.set_ylim(70, 135)
    ax.legend(loc="upper right", fontsize=7.5)
    ax.grid(alpha=0.3)
    fzl = lib["fizzle"]
    axf.plot(lib["t"][fzl], lib["omega"][fzl], ".", color="0.75", ms=1.5, label="seed library")
    if np.isfinite(rs.fizzle_min).any():
        ok = np.isfinite(rs.fizzle_min) & np.isfinite(rs.fizzle_max)
        axf.fill_between(rs.t[ok], rs.fizzle_min[ok], rs.fizzle_max[ok], color="C4", alpha=0.3, lw=0,
                         label=r"fizzle branch (launch at $\theta < \theta_k$)")
    axf.set_ylabel(r"$\omega_{launch}$ [rad/s]")
    axf.set_xlabel(r"launch time $t_{launch}$ [s] (command start at 0)")
    axf.set_ylim(0, 15)
    axf.legend(loc="upper right", fontsize=7.5)
    axf.grid(alpha=0.3)
    fig.suptitle(title or "Reachable launches of the rotordynamics model against polynomial-decay families",
                 fontsize=10)
    return fig
