"""The reachable set of launches ``(t_launch, omega_launch)`` under the knot parameterisation.

For each launch time ``t_j`` of a grid, :func:`reachable_set` finds the lowest and the highest
launch rate any admissible knot profile (``K`` knots every ``knot_dt`` within the actuator's box)
gives with a full stroke (launch at the spring's end ``theta_k``), and optionally the band of the
"fizzle" branch (a leg braked mid-stroke launches early, at ``theta < theta_k``, slowly).

Method (batched; see :mod:`sysid.control.shooting` for the Levenberg-Marquardt iteration):

1. seeds: the step-profile library (:func:`sysid.control.seeds.build_library`, one batched
   simulation) gives, near every ``t_j``, the outcomes of lowest and highest ``omega``; each is
   shifted in time so that its launch moves to ``t_j`` (:func:`sysid.control.seeds.time_shift`);
2. boundary solves: shooting toward a target 5 rad/s beyond the seed (``omega* = omega_seed -+
   5``) with the launch time pinned (cost unit 0.02 ms instead of 1 ms) and no smoothness
   term, so that the closest reachable point is the extreme ``omega`` at ``t_j``;
3. continuation along ``t``: every boundary solve is restarted from its neighbours' solutions
   (shifted by the launch-time difference), twice; the best point per ``t_j`` and side wins;
4. certificate: at each boundary point the linear program ``max +-grad(omega) . delta`` subject
   to ``grad(t) . delta = 0`` and the box (intersected with ``|delta| <= 0.1 N``) gives the
   first-order gain still available (exact gradients); ~0 means first-order optimality (the
   knots that matter sit on their bounds with multipliers of the right sign).

The fastest and latest launches are found the same way (shooting toward ``t_fast - 5 ms`` and
``t_late + 5 ms`` with ``omega`` left free).

Public API: :func:`reachable_set` -> :class:`ReachableSet` (``contains``, ``summary``,
``csv_text``), :func:`family_area`; its figure is :func:`sysid.plotting.reachable.reachable_figure`.

The landing form
----------------
A full-stroke launch leaves at ``theta_k``, so its landing depends on ``omega`` alone apart from
the launch time: ``(t_launch, omega) -> (t_arrival, R) = (t_launch + T(omega), R(omega))``
(:mod:`sysid.control.landing`). The map is one to one (``R`` grows with ``omega``) and continuous,
so the image of the set is bounded by the image of its boundary. :meth:`ReachableSet.landing_form`
(:func:`sysid.control.landing_map.landing_set`) flies the boundary polygon (fastest launch,
``omega_max(t)``, latest launch, ``omega_min(t)`` back, each segment subdivided) and returns a
:class:`~sysid.control.landing_map.LandingSet` (range x arrival time) whose ``contains`` maps a
landing target back to its launch target and asks this set: exact for the set as found, with no
polygon test in the landing plane. It holds for either model (simple or rotordynamics); the
figure is :func:`sysid.plotting.landing.landing_set_figure`.
"""

from __future__ import annotations

import io
import csv
import math
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from sysid._errors import InputError
from sysid.model.hybrid import FULL_STROKE_EPS, AbstractHybridModel, full_stroke
from sysid.model.params import CatapultParams
from sysid.model.profiles import DEFAULT_KNOT_DT
from sysid.control.seeds import Library, build_library, time_shift
from sysid.control.shooting import DEFAULT_HORIZON, ShootingProblem
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END

__all__ = ["ReachableSet", "reachable_set", "family_area", "BOUNDARY_T_SCALE"]

BOUNDARY_T_SCALE = 2e-5   # s: launch-time cost unit of the boundary solves (pins t to ~1e-6 s)
FIZZLE_T_SCALE = 2e-4    # s: the same for the fizzle band (fragile profiles: matched within half a knot)
_T_MATCH_FIZZLE = 2.5e-3  # s: (half a knot interval)
_BEYOND = 5.0             # rad/s: how far beyond the seed the boundary solves aim
_T_MATCH = 2e-4           # s: a point counts for t_j if |t - t_j| <= this
_CERT_BOX = 0.1           # N: knot change allowed in the certificate's linear program
_CONT_MARGIN = 0.02       # rad/s: continuation restarts a point from a neighbour more extreme by this


@dataclass
class ReachableSet:
    """Boundary of the reachable ``(t_launch, omega_launch)`` set (arrays ``(M,)`` over ``t``).

    Attributes
    ----------
    t : numpy.ndarray
        Launch-time grid [s].
    omega_min, omega_max : numpy.ndarray
        Lowest / highest full-stroke launch rate found at ``t`` [rad/s] (NaN: none found).
    t_at_min, t_at_max : numpy.ndarray
        Launch times actually achieved by those boundary points [s].
    knots_min, knots_max : numpy.ndarray, shape ``(M, K)``
        Their knot profiles [N].
    gain_min, gain_max : numpy.ndarray
        First-order improvement still available at the boundary point [rad/s] (linear program,
        launch time held, knots moved by at most 0.1 N within the box); ~0 certifies a KKT point.
    active_min, active_max : numpy.ndarray
        Fraction of the knots that influence ``omega`` which sit on a bound.
    tension_min_at_max : numpy.ndarray
        Lowest line tension over the stroke of the ``omega_max`` profiles [N] (> 0: never slack).
    t_fastest, omega_fastest : float
        Earliest full-stroke launch [s] and its rate [rad/s]; ``t_latest``, ``omega_latest`` the latest.
    fizzle_min, fizzle_max : numpy.ndarray
        Band of the fizzle branch (``theta_launch < theta_k``) at ``t`` [rad/s] (NaN if not searched).
    library : dict
        ``omega``, ``t``, ``full`` arrays of the seed library's outcomes (for plots).
    """

    t: np.ndarray
    omega_min: np.ndarray
    omega_max: np.ndarray
    t_at_min: np.ndarray
    t_at_max: np.ndarray
    knots_min: np.ndarray
    knots_max: np.ndarray
    gain_min: np.ndarray
    gain_max: np.ndarray
    active_min: np.ndarray
    active_max: np.ndarray
    tension_min_at_max: np.ndarray
    t_fastest: float
    omega_fastest: float
    t_latest: float
    omega_latest: float
    fizzle_min: np.ndarray
    fizzle_max: np.ndarray
    knot_dt: float
    library: dict[str, np.ndarray]
    wall_time_s: float
    n_simulations: int
    info: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ queries
    def _nodes(self):
        ok = np.isfinite(self.omega_min) & np.isfinite(self.omega_max) & (self.t >= self.t_fastest)
        t = np.concatenate([[self.t_fastest], self.t[ok], [self.t_latest]])
        lo = np.concatenate([[self.omega_fastest], self.omega_min[ok], [self.omega_latest]])
        hi = np.concatenate([[self.omega_fastest], self.omega_max[ok], [self.omega_latest]])
        order = np.argsort(t, kind="stable")
        return t[order], lo[order], hi[order]

    def bounds_at(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """Full-stroke ``(omega_min, omega_max)`` [rad/s] at launch times ``t`` [s] (linear
        interpolation between the grid, the fastest and the latest launch; NaN outside)."""
        t = np.asarray(t, dtype=float)
        tn, lo, hi = self._nodes()
        out_lo, out_hi = np.interp(t, tn, lo), np.interp(t, tn, hi)
        outside = (t < tn[0]) | (t > tn[-1])
        return np.where(outside, np.nan, out_lo), np.where(outside, np.nan, out_hi)

    def contains(self, omega: Any, t: Any, *, fizzle: bool = False) -> np.ndarray:
        """Whether ``(omega [rad/s], t [s])`` lies in the set found (full stroke; with ``fizzle``
        also the fizzle band, interpolated over the grid)."""
        omega, t = np.broadcast_arrays(np.asarray(omega, dtype=float), np.asarray(t, dtype=float))
        lo, hi = self.bounds_at(t)
        inside = (omega >= np.nan_to_num(lo, nan=np.inf)) & (omega <= np.nan_to_num(hi, nan=-np.inf))
        if fizzle and np.isfinite(self.fizzle_min).any():
            ok = np.isfinite(self.fizzle_min) & np.isfinite(self.fizzle_max)
            flo = np.interp(t, self.t[ok], self.fizzle_min[ok], left=np.inf, right=np.inf)
            fhi = np.interp(t, self.t[ok], self.fizzle_max[ok], left=-np.inf, right=-np.inf)
            inside = inside | ((omega >= flo) & (omega <= fhi))
        return inside

    def landing_form(self, params: CatapultParams, *, drag: bool = True):
        """The set in landing form, range x arrival time (module notes; a
        :class:`sysid.control.landing_map.LandingSet`)."""
        from sysid.control.landing_map import landing_set

        return landing_set(self, params, drag=drag)

    def area(self, t_max: Optional[float] = None) -> float:
        """Area of the full-stroke set [rad/s * s], optionally only up to ``t_max`` [s]."""
        tn, lo, hi = self._nodes()
        if t_max is not None:
            keep = tn <= t_max
            if not keep.any():
                return 0.0
            lo_e, hi_e = np.interp(t_max, tn, lo), np.interp(t_max, tn, hi)
            if t_max < tn[-1]:
                tn, lo, hi = np.append(tn[keep], t_max), np.append(lo[keep], lo_e), np.append(hi[keep], hi_e)
        return float(np.trapezoid(hi - lo, tn))

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: overall ``omega`` range, per-``t`` boundary, fastest/latest launch, fizzle band."""
        def f(v):
            v = float(v)
            return v if math.isfinite(v) else None
        ok = np.isfinite(self.omega_min) & np.isfinite(self.omega_max)
        fz = np.isfinite(self.fizzle_min)
        return {
            "omega_min_rad_s": f(np.nanmin(self.omega_min)) if ok.any() else None,
            "omega_max_rad_s": f(np.nanmax(self.omega_max)) if ok.any() else None,
            "t_fastest_s": f(self.t_fastest), "omega_at_fastest_rad_s": f(self.omega_fastest),
            "t_latest_s": f(self.t_latest), "omega_at_latest_rad_s": f(self.omega_latest),
            "max_first_order_gain_rad_s": f(np.nanmax(np.concatenate([self.gain_min[ok], self.gain_max[ok]])))
            if ok.any() else None,
            "min_tension_at_omega_max_N": f(np.nanmin(self.tension_min_at_max)) if ok.any() else None,
            "fizzle_omega_min_rad_s": f(np.nanmin(self.fizzle_min)) if fz.any() else None,
            "fizzle_omega_max_rad_s": f(np.nanmax(self.fizzle_max)) if fz.any() else None,
            "area_rad": self.area(),
            "boundary": [{"t_s": f(t), "omega_min_rad_s": f(a), "omega_max_rad_s": f(b),
                          "t_at_min_s": f(ta), "t_at_max_s": f(tb), "gain_min_rad_s": f(ga),
                          "gain_max_rad_s": f(gb), "fizzle_min_rad_s": f(fa), "fizzle_max_rad_s": f(fb)}
                         for t, a, b, ta, tb, ga, gb, fa, fb in zip(
                             self.t, self.omega_min, self.omega_max, self.t_at_min, self.t_at_max, self.gain_min,
                             self.gain_max, self.fizzle_min, self.fizzle_max)],
            "wall_time_s": self.wall_time_s,
            "n_simulations": self.n_simulations,
            **self.info,
        }

    def csv_text(self) -> str:
        """``reachable.csv``: one row per grid time, boundary values and certificates."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        cols = ["t_s", "omega_min_rad_s", "omega_max_rad_s", "t_at_min_s", "t_at_max_s", "gain_min_rad_s",
                "gain_max_rad_s", "active_min", "active_max", "min_tension_at_max_N", "fizzle_min_rad_s",
                "fizzle_max_rad_s"]
        w.writerow(cols)
        data = [self.t, self.omega_min, self.omega_max, self.t_at_min, self.t_at_max, self.gain_min, self.gain_max,
                self.active_min, self.active_max, self.tension_min_at_max, self.fizzle_min, self.fizzle_max]
        for i in range(self.t.size):
            w.writerow(["" if not np.isfinite(c[i]) else repr(float(c[i])) for c in data])
        return buf.getvalue()


# ----------------------------------------------------------------------------- the search
def _pick(lib, mask, t_j, side, count=2):
    """Indices of the ``count`` library points of extreme ``omega`` (``side`` -1 min, +1 max) near ``t_j``."""
    cand = np.nonzero(mask)[0]
    if cand.size == 0:
        return []
    dt = np.abs(lib.t[cand] - t_j)
    near = cand[dt <= max(1.5e-3, float(np.min(dt)) + 1e-4)]
    order = near[np.argsort(side * -lib.omega[near])]
    picks: list[int] = []
    for j in order:
        if all(abs(lib.omega[j] - lib.omega[k]) > 0.2 or abs(lib.t[j] - lib.t[k]) > 1e-3 for k in picks):
            picks.append(int(j))
        if len(picks) >= count:
            break
    return picks


def _extension(t_req: np.ndarray, t_min: float, t_max: float) -> np.ndarray:
    """Extra launch times [s] covering ``[t_min, t_max]`` outside the requested ones (see ``extend``)."""
    lo = float(t_req.min()) if t_req.size else t_max
    hi = float(t_req.max()) if t_req.size else t_min
    extra = [t_min + d for d in (5e-4, 1e-3, 2e-3, 3e-3)]
    extra += list(np.arange(t_min + 5e-3, lo, 5e-3))
    extra += list(np.arange(hi + 1e-2, t_max, 1e-2))
    return np.array([t for t in extra if t_min < t < t_max and not np.any(np.abs(t_req - t) < 1e-9)])


def _pick_phase(lib, mask, t_j, side, knot_dt, hi, count=2):
    """Fizzle seeds for ``t_j``: ``[(index, delay)]`` of library points of extreme ``omega`` whose launch
    moves to within half a knot interval of ``t_j`` by a whole-knot delay (fizzles are shift-invariant)."""
    cand = np.nonzero(mask)[0]
    out: list[tuple[int, float]] = []
    if cand.size == 0:
        return out
    n = np.round((t_j - lib.t[cand]) / knot_dt).astype(int)
    phase = np.abs(t_j - lib.t[cand] - n * knot_dt)
    # an earlier start must not cut into the profile (the dropped knots must all be at the upper bound)
    fits = np.array([m >= 0 or np.all(lib.knots[c, :(-m)] >= hi - 1e-12) for c, m in zip(cand, n)])
    good = fits & (phase <= 0.5 * knot_dt + 1e-12)
    if not good.any():
        return out
    cand, n, phase = cand[good], n[good], phase[good]
    close = phase <= phase.min() + 0.5e-3
    order = np.argsort(side * -lib.omega[cand[close]])
    for q in order:
        c = cand[close][q]
        if all(abs(lib.omega[c] - lib.omega[k]) > 0.2 for k, _ in out):
            out.append((int(c), float(n[close][q] * knot_dt)))
        if len(out) >= count:
            break
    return out


def _shift(knots: np.ndarray, delay: float, knot_dt: float, whole: bool, hi: Optional[float]) -> np.ndarray:
    """``knots`` ``(K,)`` delayed by ``delay`` [s]; ``whole``: by the nearest whole number of knot
    intervals (an exact shift: the fizzle profiles' short dips do not survive resampling)."""
    if whole:
        delay = round(delay / knot_dt) * knot_dt
    return time_shift(knots[None], np.array([delay]), knot_dt, fill=hi)[0]


def _certificate(prob: ShootingProblem, knots: np.ndarray, sides: np.ndarray):
    """First-order gain [rad/s] at each row (linear program) and the fraction of relevant knots on a bound."""
    from scipy.optimize import linprog

    ev = prob.evaluate(knots, jacobian=True)
    Jw, Jt = ev.J_omega.numpy(), ev.J_t.numpy()
    gains, active = np.full(len(knots), np.nan), np.full(len(knots), np.nan)
    for i, (x, s) in enumerate(zip(knots, sides)):
        if not bool(ev.launched[i]):
            continue
        lo = np.maximum(prob.lo - x, -_CERT_BOX)
        hi = np.minimum(prob.hi - x, _CERT_BOX)
        res = linprog(-s * Jw[i], A_eq=Jt[i][None, :], b_eq=[0.0], bounds=list(zip(lo, hi)), method="highs")
        gains[i] = max(0.0, -res.fun) if res.status == 0 else np.nan
        rel = np.abs(Jw[i]) > 1e-6 * max(np.abs(Jw[i]).max(), 1e-300)
        on = (x <= prob.lo + 1e-9) | (x >= prob.hi - 1e-9)
        active[i] = float((on & rel).sum()) / max(int(rel.sum()), 1)
    return gains, active, ev


def reachable_set(model: AbstractHybridModel, params: CatapultParams, t_values: Sequence[float], *,
                  knot_dt: float = DEFAULT_KNOT_DT, horizon: float = DEFAULT_HORIZON, fizzle: bool = True,
                  max_iter: int = 25, continuation_rounds: int = 2, extend: bool = True,
                  extra_knots: Optional[np.ndarray] = None, dt: float = DEFAULT_DT,
                  t_end: float = DEFAULT_T_END, progress: bool = False) -> ReachableSet:
    """Search the boundary of the reachable set at the launch times ``t_values`` (see the module notes).

    Parameters
    ----------
    model, params
        Hybrid model and parameter set.
    t_values : sequence of float, shape ``(M,)``
        Launch times [s] at which to find the lowest and highest ``omega``.
    knot_dt, horizon
        Knot grid [s] (default 41 knots at 5 ms).
    fizzle
        Also search the band of the fizzle branch (``theta_launch < theta_k``).
    max_iter
        Levenberg-Marquardt iterations per pass.
    continuation_rounds
        Restarts from the neighbours' solutions along ``t``.
    extend
        Also search launch times outside ``t_values`` that the library reaches: down to its fastest
        launch (at +0.5, 1, 2, 3 ms and every 5 ms) and up to its latest (every 10 ms), so that
        the whole set is drawn and :meth:`ReachableSet.contains` needs no extrapolation.
    extra_knots : numpy.ndarray, shape ``(S, K)``, optional
        Further starting points (e.g. the solutions of a target map), simulated once and picked
        from together with the library.
    dt, t_end
        Simulator step and horizon [s].
    progress
        tqdm progress bars.

    Returns
    -------
    ReachableSet
    """
    t0_wall = time.perf_counter()
    t_req = np.unique(np.asarray(t_values, dtype=float).reshape(-1))
    theta_k = float(params.extensor.theta_k)
    base = ShootingProblem(model, params, [[1.0, 1.0]], knot_dt=knot_dt, horizon=horizon, dt=dt, t_end=t_end)
    lib = build_library(model, params, knot_dt, base.n_knots, dt=dt, t_end=t_end)
    if extra_knots is not None and len(extra_knots):
        # extra starting points (e.g. a target map's solutions) join the library for the picks
        xk = np.clip(np.asarray(extra_knots, dtype=float).reshape(-1, base.n_knots), base.lo, base.hi)
        ev = base.evaluate(xk)
        lib = Library(knots=np.concatenate([lib.knots, xk]), omega=np.concatenate([lib.omega, ev.omega.numpy()]),
                      t=np.concatenate([lib.t, ev.t.numpy()]), theta=np.concatenate([lib.theta, ev.theta.numpy()]),
                      launched=np.concatenate([lib.launched, ev.launched.numpy()]),
                      spec=np.concatenate([lib.spec, np.full((xk.shape[0], lib.spec.shape[1]), np.nan)]),
                      wall_time_s=lib.wall_time_s)
    full = full_stroke(lib.launched, lib.theta, theta_k)
    t_grid = t_req
    if extend and full.any():
        t_grid = np.unique(np.concatenate([t_req, _extension(t_req, float(np.nanmin(lib.t[full])),
                                                             float(np.nanmax(lib.t[full])))]))
    M = t_grid.size
    fz_mask = lib.launched & ~full
    n_sim = 0
    timing: list[tuple] = []   # (pass, rows, simulations, seconds)

    # ---- rows: (kind, j, side) with kind 0 = full-stroke boundary, 1 = fizzle band, 2 = fastest/latest;
    # every row is one start toward its own target, all in ONE problem (per-row cost units and angle ranges)
    rows: list[tuple[int, int, int]] = []
    seeds: list[np.ndarray] = []
    targets: list[tuple[float, float]] = []
    scales: list[tuple[float, float]] = []
    theta_rng: list[tuple[float, float]] = []
    full_rng = (theta_k - FULL_STROKE_EPS, math.inf)
    fz_rng = (-math.inf, theta_k - 1e-6)

    def add(kind, j, side, x, aim, scale, rng):
        rows.append((kind, j, side))
        seeds.append(x)
        targets.append(aim)
        scales.append(scale)
        theta_rng.append(rng)

    # aims: beyond the library's extremes (a reachable aim would stop the solve short of the boundary)
    om_full = lib.omega[full] if full.any() else np.array([1.0])
    om_fz = lib.omega[fz_mask] if fz_mask.any() else np.array([1.0])
    aim_full = {-1: max(float(om_full.min()) - _BEYOND, 0.5), 1: float(om_full.max()) + _BEYOND}
    aim_fz = {-1: 0.5, 1: float(om_fz.max()) + _BEYOND}
    for j, tj in enumerate(t_grid):
        for side in (-1, 1):
            # the steep end near the fastest launch gets more starts (its optima are less alike)
            steep = tj < float(np.nanmin(np.where(full, lib.t, np.nan))) + 0.02
            for k in _pick(lib, full, tj, side, count=4 if steep else 2):
                # delayed with the leg held (fill = upper bound) and, near the fastest launch, also
                # with the first knot's value (released at once: a slower, longer stroke)
                for fill in ([base.hi, None] if steep else [base.hi]):
                    add(0, j, side, _shift(lib.knots[k], tj - lib.t[k], knot_dt, False, fill),
                        (aim_full[side], tj), (1.0, BOUNDARY_T_SCALE), full_rng)
            if fizzle:
                for k, delay in _pick_phase(lib, fz_mask, tj, side, knot_dt, base.hi):
                    aim = aim_fz[side]
                    add(1, j, side, _shift(lib.knots[k], delay, knot_dt, True, base.hi), (aim, tj),
                        (1.0, FIZZLE_T_SCALE), fz_rng)
    # fastest / latest full-stroke launches: omega left free (cost unit 100 rad/s)
    t_lib = np.where(full, lib.t, np.nan)
    if full.any():
        for side, aim_t in ((-1, np.nanmin(t_lib) - 5e-3), (1, np.nanmax(t_lib) + 5e-3)):
            order = np.argsort(side * -np.nan_to_num(t_lib, nan=-side * np.inf))[:3]
            for k in order:
                add(2, -1, side, lib.knots[k], (float(lib.omega[k]), max(aim_t, 1e-4)), (100.0, 1e-3), full_rng)
    if not rows:
        raise InputError("reachable_set: no profile of the seed library launches (check the parameters)")

    rng = np.array(theta_rng)
    sc = np.array(scales)
    prob = ShootingProblem(model, params, np.array(targets), knot_dt=knot_dt, horizon=horizon, full_stroke=False,
                           min_theta=rng[:, 0], max_theta=rng[:, 1], omega_scale=sc[:, 0], t_scale=sc[:, 1],
                           smooth_weight=0.0, max_iter=max_iter, stall_tol=1e-3, dt=dt, t_end=t_end)
    R = len(rows)
    rows_arr = np.array(rows)
    tic = time.perf_counter()
    out = prob.iterate(np.array(seeds), np.arange(R), progress, desc="reachable set")
    timing.append(("starts", R, out["n_sim"], time.perf_counter() - tic))
    n_sim += out["n_sim"]
    res_x, res_om, res_t = out["x"].copy(), out["omega"].copy(), out["t"].copy()
    res_ok = prob.admissible(out["launched"], out["theta"])

    def match(kind):
        return _T_MATCH if kind != 1 else _T_MATCH_FIZZLE

    def best_per_t(kind):
        """``{(j, side): (omega, t, x)}``: the extreme points per grid time and side among rows of ``kind``."""
        best = {}
        for r, (k, j, side) in enumerate(rows):
            if k != kind or not res_ok[r] or abs(res_t[r] - t_grid[j]) > match(kind):
                continue
            key = (j, side)
            if key not in best or side * res_om[r] > side * best[key][0]:
                best[key] = (res_om[r], res_t[r], res_x[r])
        return best

    # ---- continuation along t: restart each (j, side) from a neighbour that is more extreme, shifted in time
    for _ in range(int(continuation_rounds)):
        new_x, new_rows = [], []
        for kind in (0, 1):
            best = best_per_t(kind)
            # the fizzle branch is shift-invariant: its most extreme point anywhere is a candidate too
            glob = {}
            for (jj, sd), v in best.items():
                if kind == 1 and (sd not in glob or sd * v[0] > sd * best[glob[sd]][0]):
                    glob[sd] = (jj, sd)
            for r in np.nonzero(rows_arr[:, 0] == kind)[0]:
                _, j, side = rows[r]
                mine = best.get((j, side))
                sources = [(jn, side) for jn in (j - 1, j + 1)]
                if side in glob and glob[side][0] not in (j - 1, j, j + 1):
                    sources.append(glob[side])
                for key in sources:
                    if key not in best:
                        continue
                    om_n, t_n, x_n = best[key]
                    if mine is not None and side * om_n <= side * mine[0] + _CONT_MARGIN:
                        continue
                    new_x.append(_shift(x_n, t_grid[j] - t_n, knot_dt, kind == 1, base.hi))
                    new_rows.append(r)
        if not new_rows:
            break
        new_rows = np.array(new_rows)
        tic = time.perf_counter()
        out = prob.iterate(np.array(new_x), new_rows, progress, desc="reachable continuation")
        timing.append(("continuation", len(new_rows), out["n_sim"], time.perf_counter() - tic))
        n_sim += out["n_sim"]
        ok = prob.admissible(out["launched"], out["theta"], new_rows)
        for q, r in enumerate(new_rows):
            kind, j, side = rows[r]
            if not ok[q] or abs(out["t"][q] - t_grid[j]) > match(kind):
                continue
            if (not res_ok[r] or abs(res_t[r] - t_grid[j]) > match(kind)
                    or side * out["omega"][q] > side * res_om[r]):
                res_x[r], res_om[r], res_t[r], res_ok[r] = out["x"][q], out["omega"][q], out["t"][q], True

    K = base.n_knots
    nan_m = np.full(M, np.nan)
    om_min, om_max, ta_min, ta_max = nan_m.copy(), nan_m.copy(), nan_m.copy(), nan_m.copy()
    kn_min, kn_max = np.full((M, K), np.nan), np.full((M, K), np.nan)
    best = best_per_t(0)
    # library points that happen to lie at t_j count too
    for j, tj in enumerate(t_grid):
        near = full & (np.abs(np.nan_to_num(lib.t, nan=np.inf) - tj) <= _T_MATCH)
        for side, store in ((-1, (om_min, ta_min, kn_min)), (1, (om_max, ta_max, kn_max))):
            cands = []
            if (j, side) in best:
                cands.append(best[(j, side)])
            if near.any():
                k = np.nonzero(near)[0][np.argmax(side * lib.omega[near])]
                cands.append((lib.omega[k], lib.t[k], lib.knots[k]))
            if cands:
                om, tt, xx = max(cands, key=lambda c: side * c[0])
                store[0][j], store[1][j], store[2][j] = om, tt, xx
    fz_min, fz_max = nan_m.copy(), nan_m.copy()
    if fizzle:
        bf = best_per_t(1)
        for (j, side), (om, _, _) in bf.items():
            (fz_min if side < 0 else fz_max)[j] = om
    # fastest / latest (library included)
    t_fast, om_fast, t_late, om_late = np.inf, np.nan, -np.inf, np.nan
    for r, (k, _, side) in enumerate(rows):
        if k == 2 and res_ok[r]:
            if side < 0 and res_t[r] < t_fast:
                t_fast, om_fast = res_t[r], res_om[r]
            if side > 0 and res_t[r] > t_late:
                t_late, om_late = res_t[r], res_om[r]
    if full.any():
        k = np.nanargmin(t_lib)
        if lib.t[k] < t_fast:
            t_fast, om_fast = lib.t[k], lib.omega[k]
        k = np.nanargmax(t_lib)
        if lib.t[k] > t_late:
            t_late, om_late = lib.t[k], lib.omega[k]

    # ---- certificates at the boundary points
    gain_min, gain_max, act_min, act_max, ten = nan_m.copy(), nan_m.copy(), nan_m.copy(), nan_m.copy(), nan_m.copy()
    have_min, have_max = np.isfinite(om_min), np.isfinite(om_max)
    if have_min.any() or have_max.any():
        X = np.concatenate([kn_min[have_min], kn_max[have_max]])
        sides = np.concatenate([-np.ones(int(have_min.sum())), np.ones(int(have_max.sum()))])
        g, a, ev = _certificate(base, X, sides)
        n_sim += X.shape[0]
        nm = int(have_min.sum())
        gain_min[have_min], act_min[have_min] = g[:nm], a[:nm]
        gain_max[have_max], act_max[have_max] = g[nm:], a[nm:]
        ten[have_max] = ev.min_tension.numpy()[nm:]
    return ReachableSet(
        t=t_grid, omega_min=om_min, omega_max=om_max, t_at_min=ta_min, t_at_max=ta_max, knots_min=kn_min,
        knots_max=kn_max, gain_min=gain_min, gain_max=gain_max, active_min=act_min, active_max=act_max,
        tension_min_at_max=ten, t_fastest=float(t_fast), omega_fastest=float(om_fast), t_latest=float(t_late),
        omega_latest=float(om_late), fizzle_min=fz_min, fizzle_max=fz_max, knot_dt=knot_dt,
        library={"omega": lib.omega, "t": lib.t, "full": full, "fizzle": fz_mask},
        wall_time_s=time.perf_counter() - t0_wall, n_simulations=int(n_sim + lib.knots.shape[0]),
        info={"model": model.name, "n_knots": K, "knot_dt_s": knot_dt, "bounds_N": [base.lo, base.hi],
              "library_size": int(lib.knots.shape[0]), "passes": timing},
    )


# ----------------------------------------------------------------------------- family areas, figure
def family_area(t_launch: np.ndarray, omega: np.ndarray, pixels: int = 600) -> float:
    """Area [rad/s * s] of the image of a 2-parameter grid family in the ``(t, omega)`` plane.

    ``t_launch``, ``omega``: shape ``(NT, NN)`` (a sweep's grid, NaN where not launched). Each grid
    cell's image quadrilateral is rasterised on a ``pixels x pixels`` raster of the family's
    bounding box, and the union is counted (folds of the map are not double-counted).
    """
    from matplotlib.path import Path as MplPath

    t, w = np.asarray(t_launch, dtype=float), np.asarray(omega, dtype=float)
    ok = np.isfinite(t) & np.isfinite(w)
    if ok.sum() < 4 or t.ndim != 2 or min(t.shape) < 2:
        return 0.0
    t0, t1, w0, w1 = np.nanmin(t[ok]), np.nanmax(t[ok]), np.nanmin(w[ok]), np.nanmax(w[ok])
    if t1 <= t0 or w1 <= w0:
        return 0.0
    gx = np.linspace(t0, t1, pixels)
    gy = np.linspace(w0, w1, pixels)
    hit = np.zeros((pixels, pixels), dtype=bool)
    for i in range(t.shape[0] - 1):
        for j in range(t.shape[1] - 1):
            qt = [t[i, j], t[i + 1, j], t[i + 1, j + 1], t[i, j + 1]]
            qw = [w[i, j], w[i + 1, j], w[i + 1, j + 1], w[i, j + 1]]
            if not (np.all(np.isfinite(qt)) and np.all(np.isfinite(qw))):
                continue
            ia, ib = np.searchsorted(gx, [min(qt), max(qt)])
            ja, jb = np.searchsorted(gy, [min(qw), max(qw)])
            ib, jb = min(ib + 1, pixels), min(jb + 1, pixels)
            if ib <= ia or jb <= ja:
                continue
            X, Y = np.meshgrid(gx[ia:ib], gy[ja:jb], indexing="ij")
            inside = MplPath(np.c_[qt, qw]).contains_points(np.c_[X.ravel(), Y.ravel()], radius=1e-12)
            hit[ia:ib, ja:jb] |= inside.reshape(X.shape)
    cell = (t1 - t0) / (pixels - 1) * (w1 - w0) / (pixels - 1)
    return float(hit.sum() * cell)
