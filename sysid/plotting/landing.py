"""Figures of landing targets: the reachable set in landing form, and a solved landing map.

* :func:`landing_set_figure` (``reachable.png`` of ``python -m sysid.shoot --land-grid``): range
  [m] over arrival time [s] of one or more :class:`sysid.control.landing_map.LandingSet` (e.g. the
  simple and the rotordynamics models), with the flown full-stroke launches of the ``(t_d, n)``
  families and the map's targets;
* :func:`landing_targets_figure` (``targets.png``): the targets and the landings reached, and
  the landing errors against the tolerance box.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["landing_set_figure", "landing_targets_figure"]

_COLORS = {"simple": "C3", "rotor": "C0"}


def _color(label: str, k: int) -> str:
    for key, c in _COLORS.items():
        if label.startswith(key):
            return c
    return f"C{k + 4}"


def landing_set_figure(sets: dict, families: Optional[dict] = None, targets=None, *, title: Optional[str] = None):
    """The reachable landings: range over arrival time.

    Parameters
    ----------
    sets : dict of str to LandingSet
        The landing forms to draw (filled polygons), e.g. ``{"rotor model": ..., "simple model": ...}``.
    families : dict of str to (t_arrival (M,), range (M,)), optional
        Flown full-stroke launches of the ``(t_d, n)`` families (points).
    targets : LandingResult, optional
        A landing map's targets (converged / not).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for k, (label, ls) in enumerate(sets.items()):
        if ls is None:
            continue
        c = _color(label, k)
        s = ls.summary()
        ok = np.isfinite(ls.t_arrival) & np.isfinite(ls.range_m)
        ax.fill(ls.t_arrival[ok], ls.range_m[ok], color=c, alpha=0.25, lw=0, zorder=2,
                label=f"{label}: reachable landings (full stroke), {s['range_min_m']:.2f}-{s['range_max_m']:.2f} m"
                      if s["range_min_m"] is not None else f"{label}: reachable landings")
        ax.plot(ls.t_arrival[ok], ls.range_m[ok], "-", color=c, lw=1.0, zorder=3)
    for k, (label, (ta, r)) in enumerate((families or {}).items()):
        ok = np.isfinite(ta) & np.isfinite(r)
        ax.plot(ta[ok], r[ok], "o", ms=2.0, alpha=0.6, color=_color(label, k), zorder=4,
                label=f"{label}: (t_d, n) family, flown ({int(ok.sum())} full-stroke launches)")
    if targets is not None:
        tg, c = targets.landing_targets, targets.converged
        ax.plot(tg[c, 1], tg[c, 0], "+", color="k", ms=5, mew=0.9, zorder=6, label="landing targets: hit")
        ax.plot(tg[~c, 1], tg[~c, 0], "x", color="C1", ms=4, mew=0.9, zorder=6, label="landing targets: not reached")
    ax.set_xlabel(r"arrival time $t_{arrival}$ [s] (command start at 0)")
    ax.set_ylabel("landing range R [m] (from the knee)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7.5)
    fig.suptitle(title or "Reachable set in landing form: range x arrival time", fontsize=10)
    return fig


def landing_targets_figure(result, *, title: Optional[str] = None):
    """A solved landing map: targets and the landings reached (left), landing errors (right).

    ``result`` is a :class:`sysid.control.landing.LandingResult`; the error panel draws the
    tolerance box (``result.tolerances``: cm and ms).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax, axe = fig.subplots(1, 2, width_ratios=[3, 2])
    tg, c = result.landing_targets, result.converged
    got = np.isfinite(result.range_m)
    ax.plot(tg[c, 1], tg[c, 0], "o", mfc="none", color="C2", ms=6, label="target: hit")
    ax.plot(tg[~c, 1], tg[~c, 0], "x", color="C3", ms=6, label="target: not reached")
    ax.plot(result.t_arrival_s[got], result.range_m[got], ".", color="k", ms=3, label="landing reached (flown)")
    for i in np.nonzero(got & ~c)[0]:
        ax.plot([tg[i, 1], result.t_arrival_s[i]], [tg[i, 0], result.range_m[i]], "-", color="C3", lw=0.6)
    ax.set_xlabel(r"arrival time [s]")
    ax.set_ylabel("range [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="best")
    tol_r, tol_t = result.tolerances["range_m"] * 100, result.tolerances["t_arrival_s"] * 1e3
    er = (result.range_m - tg[:, 0]) * 100
    et = (result.t_arrival_s - tg[:, 1]) * 1e3
    axe.add_patch(Rectangle(
        (-tol_t, -tol_r), 2 * tol_t, 2 * tol_r, fill=False, ls="--", color="0.4", label="tolerance"))
    axe.plot(et[c], er[c], "o", ms=3, color="C2", label="hit")
    axe.set_xlim(-1.5 * tol_t, 1.5 * tol_t)
    axe.set_ylim(-1.5 * tol_r, 1.5 * tol_r)
    axe.set_xlabel("arrival-time error [ms]")
    axe.set_ylabel("range error [cm]")
    axe.grid(alpha=0.3)
    axe.legend(fontsize=7.5, loc="best")
    fig.suptitle(title or "Landing targets", fontsize=10)
    fig.text(0.01, 0.01, f"{int(c.sum())}/{c.size} hit within {tol_r:g} cm and {tol_t:g} ms", fontsize=8)
    return fig
