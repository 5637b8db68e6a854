"""Figures of the reproduction report (``scripts/make_reproduction.py``, ``docs/reproduction.md``).

Each figure takes plain arrays (so that it can be drawn from JSON outputs and tested on tiny
inputs); the ``*_from_*`` helpers turn simulator and flight results into those arrays.

* :func:`profiles_figure`: the paper's Fig. 4(c)/(f), representative command profiles overlaid
  with the leg angle ``theta`` [rad] and rate ``theta_dot`` [rad/s] they give, one column per model;
* :func:`families_figure`: launches ``(t_launch, omega)`` of ``(t_d, n)`` families (e.g. the simple
  model with and without the 3 N limit, the rotordynamics model) and their launch-time histograms;
* :func:`target_box_figure`: the paper's target box (70-110 rad/s x 0-0.2 s) over the reachable set,
  the full-stroke band and the fizzle branch, with the parts of the box no profile reaches;
  :func:`box_coverage` is the fraction of the box the band covers;
* :func:`flights_figure`: the paper's Fig. 7, the ball's flights (height against distance, and
  height against time from the command start) with the landing plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sysid._errors import InputError

__all__ = ["Run", "FlightPath", "runs_from_result", "paths_from_flight", "profiles_figure", "families_figure",
           "box_coverage", "target_box_figure", "flights_figure", "PAPER_BOX"]

#: The paper's target box: launch rate 70-110 rad/s, launch time 0-0.2 s (``w_lo, w_hi, t_lo, t_hi``).
PAPER_BOX = (70.0, 110.0, 0.0, 0.2)


@dataclass(frozen=True)
class Run:
    """One simulated launch for :func:`profiles_figure` (arrays ``(N,)`` over the valid points).

    ``t`` [s] from the command start, ``command`` the clipped commanded force [N], ``theta`` [rad],
    ``theta_dot`` [rad/s]; ``t_launch`` [s], ``omega_launch`` [rad/s] and ``theta_launch`` [rad]
    are NaN when the leg did not launch.
    """

    label: str
    t: np.ndarray
    command: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    t_launch: float
    omega_launch: float
    theta_launch: float


@dataclass(frozen=True)
class FlightPath:
    """One ball's flight for :func:`flights_figure`.

    ``xy`` ``(N, 2)`` [m] the path from release to landing, ``t`` ``(N,)`` [s] from the launch,
    ``t_launch`` [s] from the command start; ``range_m`` and ``t_arrival_s`` the landing.
    ``style`` is a matplotlib line style (``"-"`` for the profiles, ``"--"``/``":"`` for references).
    """

    label: str
    xy: np.ndarray
    t: np.ndarray
    t_launch: float
    range_m: float
    t_arrival_s: float
    style: str = "-"


def runs_from_result(result, labels: Sequence[str]) -> list[Run]:
    """The rows of a dense :class:`~sysid.solver.simulator.SimResult` as :class:`Run` s (one per label).

    The points after the launch (the ``post`` state) are dropped: the projectile is gone.
    """
    if result.trajectory is None:
        raise InputError("runs_from_result: the result has no trajectory (simulate with dense=True)")
    if len(labels) != int(result.launched.shape[0]):
        raise InputError(f"runs_from_result: {len(labels)} labels for {int(result.launched.shape[0])} rows")
    runs = []
    for i, label in enumerate(labels):
        tr = result.trajectory.row(i)
        keep = tr["state"] != "post"
        launched = bool(result.launched[i])

        def val(v):
            return float(v[i]) if launched else math.nan

        runs.append(Run(label=label, t=tr["t"][keep], command=tr["command"][keep], theta=tr["theta"][keep],
                        theta_dot=tr["theta_dot"][keep], t_launch=val(result.t_launch),
                        omega_launch=val(result.omega_launch), theta_launch=val(result.theta_launch)))
    return runs


def paths_from_flight(flight, t_launch: Sequence[float], labels: Sequence[str], style: str = "-") -> list[FlightPath]:
    """The landed rows of a :class:`~sysid.solver.flight.Flight` flown with ``trajectory=True``.

    ``t_launch`` ``(B,)`` [s] are the rows' launch times (from the command start); rows that did
    not land are left out.
    """
    if flight.xy is None or flight.t is None:
        raise InputError("paths_from_flight: the flight has no trajectory (fly with trajectory=True)")
    out = []
    for i, label in enumerate(labels):
        if not bool(flight.landed[i]):
            continue
        T = float(flight.flight_time_s[i])
        t = flight.t[i].detach().cpu().numpy()
        keep = t <= T + 1e-12   # points after the landing repeat it
        out.append(FlightPath(label=label, xy=flight.xy[i].detach().cpu().numpy()[keep], t=t[keep],
                              t_launch=float(t_launch[i]), range_m=float(flight.range_m[i]),
                              t_arrival_s=float(flight.t_arrival_s[i]), style=style))
    return out


def _canvas(figsize) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def profiles_figure(panels: dict[str, Sequence[Run]], theta_k: float, *, title: Optional[str] = None) -> Figure:
    """Fig. 4(c)/(f): command, ``theta`` and ``theta_dot`` of a few runs overlaid, one column per model.

    Parameters
    ----------
    panels
        ``{column title: runs}``; run ``k`` of every column gets colour ``Ck`` (the same profile
        parameters across columns read as the same colour).
    theta_k
        Spring-end angle [rad], drawn as a reference line (a launch there is a full stroke).

    Returns
    -------
    matplotlib.figure.Figure
        A 3 x ``len(panels)`` grid: force [N], ``theta`` [rad], ``theta_dot`` [rad/s] against ``t``
        [s]; each launch is a dot, labelled with its time [ms] and rate [rad/s] in the legend.
    """
    if not panels:
        raise InputError("profiles_figure: no panels")
    fig = _canvas((5.0 * len(panels), 7.2))
    axes = fig.subplots(3, len(panels), sharex="col", squeeze=False)
    for c, (name, runs) in enumerate(panels.items()):
        ax_f, ax_th, ax_om = axes[:, c]
        t_max = 0.0
        for k, r in enumerate(runs):
            col = f"C{k}"
            ax_f.plot(r.t, r.command, color=col, lw=1.5, label=r.label)
            ax_th.plot(r.t, r.theta, color=col, lw=1.5)
            lab = (f"launch {r.t_launch * 1e3:.1f} ms, {r.omega_launch:.1f} rad/s" if math.isfinite(r.t_launch)
                   else "no launch")
            ax_om.plot(r.t, r.theta_dot, color=col, lw=1.5, label=lab)
            if math.isfinite(r.t_launch):
                ax_th.plot([r.t_launch], [r.theta_launch], "o", color=col, ms=4)
                ax_om.plot([r.t_launch], [r.omega_launch], "o", color=col, ms=4)
            if r.t.size:
                t_max = max(t_max, float(r.t[-1]))
        ax_th.axhline(theta_k, color="0.4", lw=0.8, ls="--")
        ax_th.text(0.0, theta_k, r" $\theta_k$", va="bottom", fontsize=8, color="0.3")
        ax_f.axhline(0.0, color="0.3", lw=0.6)
        ax_f.set_title(name, fontsize=10)
        ax_f.legend(loc="best", fontsize=7.5)
        ax_om.legend(loc="best", fontsize=7.5)
        ax_om.set_xlabel("t [s] (command start at 0)")
        ax_om.set_xlim(0.0, 1.05 * t_max or 0.01)
        for ax in (ax_f, ax_th, ax_om):
            ax.grid(alpha=0.3)
        if c == 0:
            ax_f.set_ylabel("commanded force [N]")
            ax_th.set_ylabel(r"$\theta$ [rad]")
            ax_om.set_ylabel(r"$\dot\theta$ [rad/s]")
    fig.suptitle(title or "Representative polynomial-decay profiles and the launches they give", fontsize=10)
    return fig


def families_figure(families: dict[str, tuple[np.ndarray, np.ndarray]], *, title: Optional[str] = None) -> Figure:
    """Launches of ``(t_d, n)`` families: ``omega`` against ``t_launch``, and launch-time histograms.

    Parameters
    ----------
    families
        ``{label: (t_launch [s], omega [rad/s])}``, arrays of any shape (NaN: no launch, ignored).

    Returns
    -------
    matplotlib.figure.Figure
        Left: the launches in the ``(t_launch, omega)`` plane; right: the launch times [ms] per
        family on shared bins (a clustered family is one tall bar).
    """
    if not families:
        raise InputError("families_figure: no families")
    fig = _canvas((11.0, 4.2))
    ax, axh = fig.subplots(1, 2, width_ratios=(1.4, 1.0))
    clean = {}
    for label, (t, om) in families.items():
        t, om = np.asarray(t, dtype=float).reshape(-1), np.asarray(om, dtype=float).reshape(-1)
        ok = np.isfinite(t) & np.isfinite(om)
        clean[label] = (t[ok], om[ok])
    t_all = np.concatenate([t for t, _ in clean.values()]) if clean else np.array([])
    hi = float(t_all.max()) * 1e3 if t_all.size else 1.0
    bins = np.linspace(0.0, max(hi, 1.0) * 1.02, 41)
    for k, (label, (t, om)) in enumerate(clean.items()):
        col = f"C{k}"
        spread = (f"t {t.min() * 1e3:.1f}-{t.max() * 1e3:.1f} ms, omega {om.min():.1f}-{om.max():.1f} rad/s"
                  if t.size else "no launch")
        ax.plot(t, om, "o", ms=2.5, alpha=0.7, color=col, label=f"{label}: {spread}")
        axh.hist(t * 1e3, bins=bins, color=col, alpha=0.55, label=label)
    ax.set_xlabel(r"launch time $t_{launch}$ [s]")
    ax.set_ylabel(r"launch rate $\omega_{launch}$ [rad/s]")
    ax.legend(loc="best", fontsize=7.5)
    ax.grid(alpha=0.3)
    axh.set_xlabel("launch time [ms]")
    axh.set_ylabel("grid points")
    axh.legend(loc="upper right", fontsize=7.5)
    axh.grid(alpha=0.3)
    fig.suptitle(title or "Polynomial-decay families: launch rate against launch time", fontsize=10)
    return fig


def _band(t_nodes, lo, hi):
    t, lo, hi = (np.asarray(v, dtype=float).reshape(-1) for v in (t_nodes, lo, hi))
    if not (t.size == lo.size == hi.size) or t.size < 2:
        raise InputError("reachable band: t, omega_min and omega_max need the same length, at least 2")
    if np.any(np.diff(t) < 0):
        raise InputError("reachable band: launch times must be in increasing order")
    return t, lo, hi


def box_coverage(t_nodes, lo, hi, box: tuple[float, float, float, float] = PAPER_BOX, *, n: int = 4001) -> float:
    """Fraction of the box ``(w_lo, w_hi, t_lo, t_hi)`` covered by the band ``lo(t) <= omega <= hi(t)``.

    The band is piecewise linear between its nodes ``t_nodes`` ``(M,)`` [s] (``lo``, ``hi`` [rad/s]),
    absent outside ``[t_nodes[0], t_nodes[-1]]``; the integral over ``t`` is the trapezoidal rule on
    ``n`` points (exact up to the kinks of the clipping).
    """
    t, lo, hi = _band(t_nodes, lo, hi)
    w_lo, w_hi, t_lo, t_hi = box
    if not (w_hi > w_lo and t_hi > t_lo):
        raise InputError(f"box_coverage: empty box {box}")
    tt = np.linspace(t_lo, t_hi, n)
    inside = (tt >= t[0]) & (tt <= t[-1])
    a = np.clip(np.interp(tt, t, lo), w_lo, w_hi)
    b = np.clip(np.interp(tt, t, hi), w_lo, w_hi)
    height = np.where(inside, np.maximum(b - a, 0.0), 0.0)
    return float(np.trapezoid(height, tt) / ((w_hi - w_lo) * (t_hi - t_lo)))


def target_box_figure(band: tuple, fizzle: Optional[tuple] = None, *, box: tuple = PAPER_BOX,
                      families: Optional[dict[str, tuple[np.ndarray, np.ndarray]]] = None,
                      title: Optional[str] = None) -> Figure:
    """The paper's target box over the reachable set of launches.

    Parameters
    ----------
    band
        ``(t_nodes, omega_min, omega_max)``: the full-stroke set's boundary, arrays ``(M,)`` [s,
        rad/s, rad/s], from the fastest to the latest launch.
    fizzle
        Optional ``(t, omega_min, omega_max)`` of the fizzle branch (launch at ``theta < theta_k``);
        NaN entries are skipped.
    box
        ``(w_lo, w_hi, t_lo, t_hi)`` [rad/s, rad/s, s, s].
    families
        Optional ``{label: (t_launch, omega)}`` of sweep families to overlay as dots.

    Returns
    -------
    matplotlib.figure.Figure
        One axis, ``omega`` [rad/s] against ``t_launch`` [s]: the box (reachable part filled, the
        rest hatched), the band, the fizzle band, the fastest launch, and the coverage in the title.
    """
    t, lo, hi = _band(*band)
    w_lo, w_hi, t_lo, t_hi = box
    fig = _canvas((8.5, 5.6))
    ax = fig.subplots()
    # the box: hatched where no full stroke reaches, the band clipped to it filled
    ax.add_patch(_rect(t_lo, w_lo, t_hi - t_lo, w_hi - w_lo, fill=False, hatch="////", ec="C3", lw=0.0, alpha=0.5))
    ax.plot([t_lo, t_hi, t_hi, t_lo, t_lo], [w_lo, w_lo, w_hi, w_hi, w_lo], color="C3", lw=1.5,
            label=f"paper's target box {w_lo:g}-{w_hi:g} rad/s x {t_lo:g}-{t_hi:g} s (hatched: not reachable)")
    tt = np.linspace(max(t_lo, t[0]), min(t_hi, t[-1]), 800)
    if tt.size and tt[-1] > tt[0]:
        a = np.clip(np.interp(tt, t, lo), w_lo, w_hi)
        b = np.clip(np.interp(tt, t, hi), w_lo, w_hi)
        ax.fill_between(tt, a, np.maximum(a, b), color="white", lw=0, zorder=2)
        ax.fill_between(tt, a, np.maximum(a, b), color="C2", alpha=0.45, lw=0, zorder=3,
                        label=f"reachable part of the box ({100 * box_coverage(t, lo, hi, box):.1f} %)")
    ax.fill_between(t, lo, hi, color="C0", alpha=0.18, lw=0, zorder=1, label="reachable, full stroke")
    ax.plot(t, lo, color="C0", lw=1.2, zorder=4)
    ax.plot(t, hi, color="C0", lw=1.2, zorder=4)
    ax.axvline(t[0], color="0.3", ls=":", lw=1.0)
    ax.text(t[0], w_lo - 4, f" fastest full stroke\n {t[0] * 1e3:.1f} ms", fontsize=7.5, va="top", color="0.2")
    if fizzle is not None:
        ft, flo, fhi = (np.asarray(v, dtype=float).reshape(-1) for v in fizzle)
        ok = np.isfinite(ft) & np.isfinite(flo) & np.isfinite(fhi)
        if ok.any():
            ax.fill_between(ft[ok], flo[ok], fhi[ok], color="C4", alpha=0.4, lw=0, zorder=3,
                            label=rf"fizzle branch ($\theta < \theta_k$): {np.min(flo[ok]):.1f}-"
                                  rf"{np.max(fhi[ok]):.1f} rad/s")
    fam_colors = ("C1", "C6", "k", "C8", "C9")
    for k, (label, (ft, fo)) in enumerate((families or {}).items()):
        ft, fo = np.asarray(ft, dtype=float).reshape(-1), np.asarray(fo, dtype=float).reshape(-1)
        ok = np.isfinite(ft) & np.isfinite(fo)
        ax.plot(ft[ok], fo[ok], ".", ms=3, alpha=0.7, color=fam_colors[k % len(fam_colors)], zorder=5, label=label)
    ax.set_xlabel(r"launch time $t_{launch}$ [s] (command start at 0)")
    ax.set_ylabel(r"launch rate $\omega_{launch}$ [rad/s]")
    ax.set_xlim(min(t_lo, t[0]) - 0.005, max(t_hi, t[-1]) + 0.01)
    ax.set_ylim(0.0, max(w_hi, float(np.nanmax(hi))) * 1.25)
    ax.legend(loc="upper right", fontsize=7.5)
    ax.grid(alpha=0.3)
    ax.set_title(title or "The paper's target box against the reachable set (rotordynamics, knots within the limit)",
                 fontsize=10)
    return fig


def _rect(x, y, w, h, **kw):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, **kw)


def flights_figure(paths: Sequence[FlightPath], *, landing_height: float = 0.0, pivot_height: Optional[float] = None,
                   title: Optional[str] = None) -> Figure:
    """Fig. 7: the ball's flights from release to the landing plane.

    Parameters
    ----------
    paths
        The flights; those with the default style ``"-"`` are the profiles (coloured in order), reference paths
        (other styles) are grey.
    landing_height
        Height of the landing plane [m] (a horizontal line on both panels).
    pivot_height
        Height of the knee [m] (a marker at ``x = 0``), or None.

    Returns
    -------
    matplotlib.figure.Figure
        Left: height [m] against distance from the knee [m] (axes not to scale), landings marked;
        the profiles' paths coloured along viridis in their order, references grey; right:
        height against time from the command start [s], where the launch-time differences show.
    """
    if not paths:
        raise InputError("flights_figure: no flights")
    from matplotlib import colormaps

    fig = _canvas((12.0, 4.8))
    ax, axt = fig.subplots(1, 2, width_ratios=(1.6, 1.0))
    n_main = sum(p.style == "-" for p in paths)
    cmap = colormaps["viridis"]
    k = 0
    y_top = landing_height
    for p in paths:
        y_top = max(y_top, float(np.max(p.xy[:, 1])) if p.xy.size else landing_height)
        if p.style == "-":
            col, k = cmap(0.9 * k / max(n_main - 1, 1)), k + 1
        else:
            col = "0.45"
        lab = f"{p.label}: {p.range_m:.2f} m at {p.t_arrival_s:.3f} s"
        ax.plot(p.xy[:, 0], p.xy[:, 1], p.style, color=col, lw=1.3, label=lab)
        ax.plot([p.range_m], [landing_height], "v", color=col, ms=5)
        axt.plot(p.t_launch + p.t, p.xy[:, 1], p.style, color=col, lw=1.3)
        axt.plot([p.t_arrival_s], [landing_height], "v", color=col, ms=5)
    for a in (ax, axt):
        a.axhline(landing_height, color="0.2", lw=1.2)
        a.grid(alpha=0.3)
    ax.text(0.75, landing_height, "landing plane", transform=ax.get_yaxis_transform(), ha="center", va="bottom",
            fontsize=7.5, color="0.2")
    if pivot_height is not None:
        ax.plot([0.0], [pivot_height], "ks", ms=4, label=f"knee ({pivot_height:g} m)")
        y_top = max(y_top, pivot_height)
    span = y_top - landing_height or 1.0
    for a in (ax, axt):
        a.set_ylim(landing_height - 0.05 * span, y_top + 0.45 * span)   # room for the legend above the paths
    ax.set_xlabel("distance from the knee [m]")
    ax.set_ylabel("height [m]")
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    axt.set_xlabel("t [s] from the command start")
    axt.set_ylabel("height [m]")
    fig.suptitle(title or "The ball's flights (gravity and air drag) to the landing plane", fontsize=10)
    return fig
