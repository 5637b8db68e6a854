"""Landing targets over a grid, and the reachable set in landing form (range x arrival time).

* :func:`landing_set` (:meth:`sysid.control.reachable.ReachableSet.landing_form`): the image of a
  full-stroke reachable set under the flight, a :class:`LandingSet` (module notes of
  :mod:`sysid.control.reachable`, "The landing form"); for either model;
* :func:`solve_landing_map` (``python -m sysid.shoot --land-grid``): solve every landing target of
  a grid (:func:`sysid.control.landing.solve_landings`: the rules of ``--land``), search the
  reachable set as :func:`sysid.control.target_map.solve_target_map` does, say which landing
  targets lie in its landing form, and map the polynomial-decay families of the simple and the
  rotordynamics models (:func:`sysid.control.sweep.sweep_poly`) into the landing plane. The
  result, a :class:`LandingMap`, writes ``targets.csv``, ``targets.png``, ``reachable.csv``,
  ``reachable.png`` (the landing form) and ``summary.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from sysid._errors import InputError
from sysid.control.landing import LandingResult, landing_of, solve_landings
from sysid.control.reachable import ReachableSet, reachable_set
from sysid.control.target_map import csv_float
from sysid.control.targets import linear_axis
from sysid.model.params import CatapultParams

__all__ = ["LandingSet", "landing_set", "LandingMap", "solve_landing_map", "landings_csv", "family_landings",
           "LANDING_REACHABLE_MODES"]

#: Where :func:`solve_landing_map` searches the reachable set (as ``python -m sysid.shoot --reachable``).
LANDING_REACHABLE_MODES = ("extend", "grid", "off")
_GRID_SEARCH_TIMES = 12   # launch times of the "grid" search (over the launch targets' times)
_TABLE_POINTS = 513       # rates of a LandingSet's inversion table (0.04 rad/s apart for the rotor model)
@dataclass(frozen=True)
class LandingSet:
    """The full-stroke reachable set in landing form: range x arrival time (:func:`landing_set`).

    Attributes
    ----------
    reachable : ReachableSet
        The launch set it was made from.
    params : CatapultParams
        The parameter set of the flight (its ``launcher`` group).
    t_launch, omega : numpy.ndarray, shape ``(P,)``
        The boundary polygon in the launch plane [s], [rad/s] (closed: first point repeated).
    t_arrival, range_m : numpy.ndarray, shape ``(P,)``
        Its image [s], [m].
    side : numpy.ndarray of int, shape ``(P,)``
        ``+1`` on the ``omega_max`` side (the far landings), ``-1`` on the ``omega_min`` side.
    model : str
        The model of the reachable set.
    drag : bool
        Quadratic air drag in the flight.
    omega_table, range_table, flight_table : numpy.ndarray, shape ``(M,)``
        ``R(omega)`` [m] and ``T(omega)`` [s] of full-stroke launches on a fine grid of rates
        [rad/s] a little beyond the set's (one batched flight): how :meth:`contains` maps a
        landing target back to its launch target (linear interpolation of the monotone ``R``:
        within ~1e-7 m and ~1e-8 s of :func:`~sysid.control.landing.launch_for_landing`'s Newton
        solve, at a fraction of its cost).
    """

    reachable: ReachableSet
    params: CatapultParams
    t_launch: np.ndarray
    omega: np.ndarray
    t_arrival: np.ndarray
    range_m: np.ndarray
    side: np.ndarray
    model: str
    drag: bool
    omega_table: np.ndarray
    range_table: np.ndarray
    flight_table: np.ndarray

    def launch_of(self, range_m: Any, t_arrival: Any) -> tuple[np.ndarray, np.ndarray]:
        """Launch targets ``(omega [rad/s], t_launch [s])`` of landing targets, from the tables
        (NaN outside the tables' ranges)."""
        r = np.asarray(range_m, dtype=float)
        ta = np.asarray(t_arrival, dtype=float)
        R, W, T = self.range_table, self.omega_table, self.flight_table
        om = np.interp(r, R, W, left=np.nan, right=np.nan)
        return om, ta - np.interp(om, W, T)

    def contains(self, range_m: Any, t_arrival: Any) -> np.ndarray:
        """Whether landing targets ``(range [m], t_arrival [s])`` lie in the set (module notes)."""
        r, ta = np.broadcast_arrays(np.asarray(range_m, dtype=float), np.asarray(t_arrival, dtype=float))
        om, tl = self.launch_of(r, ta)
        ok = np.isfinite(om) & np.isfinite(tl)
        inside = self.reachable.contains(np.where(ok, om, -1.0), np.where(ok, tl, -1.0))
        return np.asarray(ok & inside).reshape(r.shape)

    def area(self) -> float:
        """Area of the set in the landing plane [m s] (shoelace formula on the polygon)."""
        x, y = self.t_arrival, self.range_m
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) if x.size >= 3 else 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready extent: ranges and arrival times, the fastest and the latest launches' landings."""
        def f(v):
            v = float(v)
            return v if math.isfinite(v) else None
        ok = np.isfinite(self.range_m) & np.isfinite(self.t_arrival)
        if not ok.any():
            return {"model": self.model, "range_min_m": None, "range_max_m": None, "t_arrival_min_s": None,
                    "t_arrival_max_s": None, "area_m_s": 0.0, "n_points": int(self.range_m.size), "drag": self.drag}
        return {"model": self.model, "range_min_m": f(self.range_m[ok].min()), "range_max_m": f(self.range_m[ok].max()),
                "t_arrival_min_s": f(self.t_arrival[ok].min()), "t_arrival_max_s": f(self.t_arrival[ok].max()),
                "area_m_s": self.area(), "n_points": int(self.range_m.size), "drag": self.drag}

    def csv_text(self) -> str:
        """The polygon, one row per point: ``side, t_launch_s, omega_rad_s, t_arrival_s, range_m``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["side", "t_launch_s", "omega_rad_s", "t_arrival_s", "range_m"])
        for row in zip(self.side, self.t_launch, self.omega, self.t_arrival, self.range_m):
            w.writerow([int(row[0])] + ["" if not np.isfinite(v) else repr(float(v)) for v in row[1:]])
        return buf.getvalue()


def landing_set(rs: ReachableSet, params: CatapultParams, *, subdivide: int = 4, drag: bool = True) -> LandingSet:
    """The landing form of the full-stroke reachable set ``rs`` (module notes).

    Parameters
    ----------
    rs : ReachableSet
        A reachable set of either model.
    params : CatapultParams
        With the ``launcher`` group (the flight); the launch angle is ``extensor.theta_k``.
    subdivide : int
        Points per boundary segment (linear in the launch plane, curved in the landing plane).
    drag : bool
        Quadratic air drag in the flight.
    """
    from sysid.control.landing import landing_of

    tn, lo, hi = rs._nodes()
    m = max(int(subdivide), 1)

    def dense(t, w):
        if t.size < 2:
            return t, w
        s = np.linspace(0.0, 1.0, m, endpoint=False)
        tt = (t[:-1, None] + s[None, :] * np.diff(t)[:, None]).ravel()
        ww = (w[:-1, None] + s[None, :] * np.diff(w)[:, None]).ravel()
        return np.append(tt, t[-1]), np.append(ww, w[-1])

    t_up, w_up = dense(tn, hi)
    t_dn, w_dn = dense(tn[::-1], lo[::-1])
    t_poly = np.concatenate([t_up, t_dn[1:], t_up[:1]])
    w_poly = np.concatenate([w_up, w_dn[1:], w_up[:1]])
    side = np.concatenate([np.ones(t_up.size, dtype=int), -np.ones(t_dn.size - 1, dtype=int), [1]])
    ok = np.isfinite(t_poly) & np.isfinite(w_poly)
    t_poly, w_poly, side = t_poly[ok], w_poly[ok], side[ok]
    w_tab = np.linspace(max(float(np.min(w_poly)) - 1.0, 1e-3), float(np.max(w_poly)) + 1.0, _TABLE_POINTS)
    n = w_poly.size
    # the polygon and the inversion table in one batched flight (launched at t = 0 for the table)
    r, ta = landing_of(np.concatenate([w_poly, w_tab]), float(params.extensor.theta_k),
                       np.concatenate([t_poly, np.zeros(_TABLE_POINTS)]), params, drag=drag)
    r_tab, T_tab = r[n:], ta[n:]
    if not (np.all(np.isfinite(r_tab)) and np.all(np.diff(r_tab) > 0)):
        raise InputError("landing set: the range does not grow with the launch rate over the set (check the "
                         "launcher group)")
    return LandingSet(reachable=rs, params=params, t_launch=t_poly, omega=w_poly, t_arrival=ta[:n], range_m=r[:n],
                      side=side, model=str(rs.info.get("model", "")), drag=drag, omega_table=w_tab,
                      range_table=r_tab, flight_table=T_tab)


# ============================================================================ the landing map
def landings_csv(result: LandingResult, reachable: Optional[np.ndarray] = None) -> str:
    """``targets.csv`` of a landing map: one row per landing target (``repr`` floats, empty where none).

    Columns: ``target_range_m, target_t_arrival_s, launch_omega_rad_s, launch_t_launch_s,
    omega_launch_rad_s, t_launch_s, theta_launch_rad, range_m, t_arrival_s, error_range_m,
    error_t_arrival_s, converged, reachable, full_stroke, reason, knot_00_N ... knot_{K-1}_N``
    (``launch_*``: the launch target; then the achieved launch and its landing).
    """
    K = result.knots.shape[1]
    width = max(2, len(str(K - 1)))
    cols = ["target_range_m", "target_t_arrival_s", "launch_omega_rad_s", "launch_t_launch_s", "omega_launch_rad_s",
            "t_launch_s", "theta_launch_rad", "range_m", "t_arrival_s", "error_range_m", "error_t_arrival_s",
            "converged", "reachable", "full_stroke", "reason"] + [f"knot_{k:0{width}d}_N" for k in range(K)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)

    f = csv_float
    a = result.achieved_launch()
    tg = result.landing_targets
    for i in range(result.n_targets):
        reach = "" if reachable is None else ("true" if reachable[i] else "false")
        w.writerow([f(tg[i, 0]), f(tg[i, 1]), f(result.launch.omega_rad_s[i]), f(result.launch.t_launch_s[i]),
                    f(a["omega"][i]), f(a["t_launch"][i]), f(a["theta"][i]), f(result.range_m[i]),
                    f(result.t_arrival_s[i]), f(result.range_m[i] - tg[i, 0]), f(result.t_arrival_s[i] - tg[i, 1]),
                    "true" if result.converged[i] else "false", reach, "true" if a["full_stroke"][i] else "false",
                    result.reasons[i]] + [f(v) for v in result.knots[i]])
    return buf.getvalue()


@dataclass(frozen=True)
class LandingMap:
    """A solved landing map (:func:`solve_landing_map`).

    Attributes
    ----------
    model, params
        The hybrid model and the parameter set.
    result : LandingResult
        The batched solve of the landing targets ``(N, 2)``.
    grid : dict
        ``range_m`` and ``t_arrival_s``: ``[lo, hi, count]`` of the grid's axes.
    reachable_set : ReachableSet or None
        The launch set searched (None with ``reachable="off"``).
    landing : LandingSet or None
        Its landing form.
    reachable : numpy.ndarray of bool, shape ``(N,)``, or None
        Which landing targets lie in it.
    families : dict
        ``{label: (t_arrival (M,), range (M,))}``: the full-stroke launches of the simple and rotor
        ``(t_d, n)`` families, flown.
    map_wall_time_s, total_wall_time_s : float
        Wall time of the batched solve, and of everything [s].
    """

    model: Any
    params: CatapultParams
    result: LandingResult
    grid: dict
    reachable_set: Optional[ReachableSet]
    landing: Optional[LandingSet]
    reachable: Optional[np.ndarray]
    families: dict = field(default_factory=dict)
    map_wall_time_s: float = 0.0
    total_wall_time_s: float = 0.0

    def summary(self, head: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
        """``summary.json``'s content (JSON-ready); ``head`` items follow ``model``."""
        res = self.result
        n = res.n_targets
        n_reach = None if self.reachable is None else int(self.reachable.sum())
        n_reach_conv = None if self.reachable is None else int((res.converged & self.reachable).sum())
        outside = None if self.reachable is None else int((res.converged & ~self.reachable).sum())
        err_r = res.range_m[res.converged] - res.landing_targets[res.converged, 0]
        err_t = res.t_arrival_s[res.converged] - res.landing_targets[res.converged, 1]
        return {
            "model": self.model.name, **dict(head or {}),
            "grid": dict(self.grid),
            "n_targets": n,
            "n_converged": int(res.converged.sum()),
            "n_without_launch": int((~res.launch.ok).sum()),
            "n_reachable": n_reach,
            "n_reachable_converged": n_reach_conv,
            "success_rate_reachable": (n_reach_conv / n_reach) if n_reach else None,
            "n_converged_outside_boundary": outside,
            "tolerance": dict(res.tolerances),
            "max_abs_error_converged": {"range_m": float(np.abs(err_r).max()) if err_r.size else None,
                                        "t_arrival_s": float(np.abs(err_t).max()) if err_t.size else None},
            "full_stroke_required": True,
            "map_wall_time_s": self.map_wall_time_s,
            "time_per_target_s": self.map_wall_time_s / max(n, 1),
            "reachable": self.reachable_set.summary() if self.reachable_set is not None else None,
            "landing_set": self.landing.summary() if self.landing is not None else None,
            "families": {k: {"n": int(np.isfinite(v[1]).sum()),
                             "range_min_m": float(np.nanmin(v[1])) if np.isfinite(v[1]).any() else None,
                             "range_max_m": float(np.nanmax(v[1])) if np.isfinite(v[1]).any() else None}
                         for k, v in self.families.items()},
            "total_wall_time_s": self.total_wall_time_s,
        }

    def write(self, out_dir: Path | str, summary: Mapping[str, Any], *, what: str = "output") -> list[str]:
        """Write the map's files into ``out_dir`` all-or-nothing; returns their names."""
        from sysid._cli import AtomicOutputs
        from sysid.plotting.landing import landing_set_figure, landing_targets_figure

        out_dir = Path(out_dir)
        csv_text = landings_csv(self.result, self.reachable)
        fig_t = landing_targets_figure(self.result, title=f"landing targets, {self.model.name} model")
        fig_r = (landing_set_figure({f"{self.model.name} model": self.landing}, self.families, self.result)
                 if self.landing is not None else None)
        json_text = json.dumps(dict(summary), indent=2, allow_nan=False) + "\n"
        names = ["targets.csv", "targets.png"] + (["reachable.csv", "reachable.png"] if fig_r is not None else [])
        with AtomicOutputs() as out:
            out.stage(out_dir / "targets.csv", lambda tmp: tmp.write_text(csv_text), what=what)
            out.stage(out_dir / "targets.png", lambda tmp: fig_t.savefig(tmp, format="png", dpi=110), what=what)
            if fig_r is not None:
                out.stage(out_dir / "reachable.csv", lambda tmp: tmp.write_text(self.landing.csv_text()), what=what)
                out.stage(out_dir / "reachable.png", lambda tmp: fig_r.savefig(tmp, format="png", dpi=110),
                          what=what)
            out.stage(out_dir / "summary.json", lambda tmp: tmp.write_text(json_text), what=what)
        return names + ["summary.json"]


def family_landings(sweep, params, *, drag: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The full-stroke launches of a ``(t_d, n)`` family (:class:`~sysid.control.sweep.SweepResult`)
    flown: ``(t_arrival (M,), range (M,))`` [s], [m]."""
    full = sweep.full_stroke.reshape(-1)
    r, ta = landing_of(sweep.omega_launch.reshape(-1)[full], sweep.theta_launch.reshape(-1)[full],
                       sweep.t_launch.reshape(-1)[full], params, drag=drag)
    return ta, r


def solve_landing_map(model, params: CatapultParams, range_axis, t_arrival_axis, *, reachable: str = "extend",
                      progress: bool = False, families: bool = True, **landing_kw) -> LandingMap:
    """Solve a grid of landing targets and place it against the reachable set's landing form (module notes).

    Parameters
    ----------
    model, params
        Hybrid model and parameter set (with its ``launcher`` group).
    range_axis : array-like, shape ``(NR,)``
        Landing ranges [m].
    t_arrival_axis : array-like, shape ``(NT,)``
        Arrival times [s] from the command start; the targets are every pair, range major (row
        ``i * NT + j`` is ``(range[i], t_arrival[j])``).
    reachable : {"extend", "grid", "off"}
        Search the reachable set at the launch targets' times and beyond (``extend``), at those
        times only (``grid``), or not at all (``off``: no ``reachable.*`` files).
    progress : bool
        Progress bars (stderr).
    families : bool
        Fly the polynomial-decay families of both models for the figure.
    landing_kw
        Of :func:`sysid.control.landing.solve_landings` (``range_tol``, ``t_tol``, ``knot_dt``,
        ``horizon``, ``max_iter``, ``restarts``, ...).
    """
    from sysid import make_model
    from sysid.control.sweep import DEFAULT_GRID, DEFAULT_N_RANGE, DEFAULT_TD_RANGE, sweep_poly
    from sysid.control.target_map import SEARCH_T_RANGE
    from sysid.control.targets import grid_targets

    if reachable not in LANDING_REACHABLE_MODES:
        raise InputError(f"landing map: reachable must be one of {', '.join(LANDING_REACHABLE_MODES)}, "
                         f"got {reachable!r}")
    R = np.asarray(range_axis, dtype=float).reshape(-1)
    T = np.asarray(t_arrival_axis, dtype=float).reshape(-1)
    if R.size < 1 or T.size < 1:
        raise InputError("landing map: empty range or arrival-time axis")
    t0 = time.perf_counter()
    res = solve_landings(model, params, grid_targets(R, T), progress=progress, **landing_kw)
    t_map = time.perf_counter() - t0
    rs = land = reach = None
    if reachable != "off":
        tl = res.launch.t_launch_s[res.launch.ok]
        t_vals = (linear_axis(float(tl.min()), float(tl.max()), min(np.unique(tl).size, _GRID_SEARCH_TIMES))
                  if tl.size else linear_axis(*SEARCH_T_RANGE, 5))
        kw = {k: landing_kw[k] for k in ("knot_dt", "horizon") if k in landing_kw}
        conv_knots = res.knots[res.converged]
        rs = reachable_set(model, params, t_vals, fizzle=False, extend=(reachable == "extend"),
                           extra_knots=conv_knots if conv_knots.size else None, progress=progress, **kw)
        land = landing_set(rs, params)
        reach = land.contains(res.landing_targets[:, 0], res.landing_targets[:, 1])
    fams = {}
    if families:
        td = np.linspace(*DEFAULT_TD_RANGE, DEFAULT_GRID[0])
        nn = np.linspace(*DEFAULT_N_RANGE, DEFAULT_GRID[1])
        for name in ("simple", "rotor"):
            fams[f"{name} model"] = family_landings(sweep_poly(make_model(name), params, td, nn), params)
    grid = {"range_m": [float(R.min()), float(R.max()), int(R.size)],
            "t_arrival_s": [float(T.min()), float(T.max()), int(T.size)]}
    return LandingMap(model=model, params=params, result=res, grid=grid, reachable_set=rs, landing=land,
                      reachable=reach, families=fams, map_wall_time_s=t_map,
                      total_wall_time_s=time.perf_counter() - t0)
