"""Landing targets: where and when the ball lands, as the launch that gets it there.

A full-stroke launch leaves at ``theta = theta_k``, so its flight (:func:`sysid.solver.flight.fly`)
depends on the launch rate alone: the range ``R(omega)`` grows monotonically with ``omega`` (a
fixed release point and direction, a faster ball), and the arrival time is ``t_launch + T(omega)``.
A landing target ``(R*, t_arrival*)`` is therefore the launch target

    omega* = R^-1(R*),   t_launch* = t_arrival* - T(omega*),

found by Newton's method on ``R`` with its exact derivative (autograd through the flight), batched.
The shooting solver then meets ``(omega*, t_launch*)`` with its usual exact gradients, limits and
full-stroke rule, and what it achieves is flown again to report the landing actually reached.

A landing target is unreachable as a launch when no rate reaches the range (``R*`` at or below the
release point's own drop, or beyond ``omega_max``) or when the flight alone takes longer than the
arrival time allows (``t_launch* <= 0``); :func:`launch_for_landing` reports those rows with NaN
and a reason.

Solving landings (:func:`solve_landings`, batched; ``python -m sysid.shoot --land`` and
``--land-grid``): the launch targets of the reachable rows go to one
:class:`~sysid.control.shooting.ShootingProblem` (full stroke required) whose launch tolerances
are derived from the landing tolerances (default 1 cm and 1 ms) through the flight's exact
sensitivities at the launch targets, ``R' = dR/domega`` and ``T' = dT/domega``:

    omega_tol = min(range_tol / (2 R'), t_tol / (2 |T'|)),   t_tol_launch = t_tol / 2,

so that, to first order, a converged launch misses the range by at most half its tolerance and the
arrival time by at most its tolerance. The verdict does not rest on that estimate: the achieved
launch (re-simulated) is flown again, and a landing is *converged* only when the shooting
converged at full stroke and the flown landing is within ``range_tol`` and ``t_tol``. A launch
target beyond the model's reachable set (e.g. a range past the fastest full stroke, ~3.7 m for
the rotordynamics model at the defaults) does not converge and is reported with its closest
landing and a reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from sysid._errors import InputError
from sysid.solver.flight import fly

__all__ = ["LaunchTargets", "launch_for_landing", "OMEGA_MAX", "LandingResult", "solve_landings", "landing_of",
           "launch_tolerances", "RANGE_TOL", "ARRIVAL_TOL"]

OMEGA_MAX = 400.0   # rad/s: no launch of this mechanism is faster (the spring alone gives 130 rad/s)
_NEWTON_ITERS = 30
_RANGE_TOL = 1e-9   # m
RANGE_TOL = 0.01    # m: a landing is converged within this of the target range ...
ARRIVAL_TOL = 1e-3  # s: ... and within this of the target arrival time


@dataclass(frozen=True)
class LaunchTargets:
    """Launch targets of landing targets (arrays ``(N,)``; NaN where ``reason`` is not empty)."""

    omega_rad_s: np.ndarray
    t_launch_s: np.ndarray
    flight_time_s: np.ndarray
    reasons: tuple[str, ...]

    @property
    def ok(self) -> np.ndarray:
        return np.array([r == "" for r in self.reasons])


def launch_for_landing(range_m, t_arrival_s, params, *, drag: bool = True) -> LaunchTargets:
    """The full-stroke launches ``(omega*, t_launch*)`` whose balls land at ``range_m`` at ``t_arrival_s``.

    Parameters
    ----------
    range_m, t_arrival_s : array-like, shape (N,)
        Landing point [m] (``x`` of the landing plane, the knee at ``x = 0``) and arrival time [s]
        from the command start.
    params : CatapultParams
        With the ``launcher`` group; the launch angle is ``extensor.theta_k``.
    drag : bool
        Quadratic air drag in the flight (as :func:`sysid.solver.flight.fly`).
    """
    R = torch.as_tensor(np.asarray(range_m, dtype=float), dtype=torch.float64).reshape(-1)
    Ta = torch.as_tensor(np.asarray(t_arrival_s, dtype=float), dtype=torch.float64).reshape(-1)
    if R.shape != Ta.shape:
        raise InputError(f"launch_for_landing: {R.numel()} ranges but {Ta.numel()} arrival times")
    if not (torch.isfinite(R).all() and torch.isfinite(Ta).all()):
        raise InputError("launch_for_landing: ranges and arrival times must be finite")
    n = R.numel()
    th = torch.full((n,), float(params.extensor.theta_k), dtype=torch.float64)
    zero = torch.zeros(n, dtype=torch.float64)

    def flight(om: torch.Tensor, rows: torch.Tensor):
        return fly(om, th[rows], zero[rows], params, drag=drag)

    every = torch.arange(n)
    lo = flight(torch.full((n,), 1e-3, dtype=torch.float64), every)      # the ball all but dropped
    hi = flight(torch.full((n,), OMEGA_MAX, dtype=torch.float64), every)
    inside = (R > lo.range_m) & (R <= hi.range_m)
    # Newton from the drag-free estimate of v^2/g, safeguarded by the bracket [1e-3, OMEGA_MAX]; only
    # the rows inside the bracket iterate, each until its range is met
    r_p = float(params.leg.projectile_radius)
    om = torch.clamp(torch.sqrt(torch.clamp(R, min=1e-6) * 9.80665) / r_p, 1.0, OMEGA_MAX)
    a = torch.full((n,), 1e-3, dtype=torch.float64)
    b = torch.full((n,), OMEGA_MAX, dtype=torch.float64)
    active = inside.clone()
    for _ in range(_NEWTON_ITERS):
        rows = active.nonzero().squeeze(1)
        if rows.numel() == 0:
            break
        x = om[rows].clone().requires_grad_(True)
        with torch.enable_grad():
            g = flight(x, rows).range_m - R[rows]
            (dg,) = torch.autograd.grad(g.sum(), x)
        g, dg = g.detach(), dg.detach()
        done = g.abs() < _RANGE_TOL
        ar, br, omr = a[rows], b[rows], om[rows]
        ar = torch.where(g < 0, omr, ar)
        br = torch.where(g >= 0, omr, br)
        step = omr - g / torch.where(dg > 0, dg, torch.ones_like(dg))
        newton = (dg > 0) & (step >= ar) & (step <= br)
        om[rows] = torch.where(done, omr, torch.where(newton, step, 0.5 * (ar + br)))
        a[rows], b[rows] = ar, br
        active[rows] = ~done
    f = flight(torch.where(inside, om, torch.full_like(om, 1e-3)), every)
    reasons = []
    t_launch = (Ta - f.flight_time_s).numpy()
    for i in range(n):
        r = float(R[i])
        if not (r > float(lo.range_m[i])):
            reasons.append(f"range {r:g} m is within the drop of the release point ({float(lo.range_m[i]):.3f} m)")
        elif r > float(hi.range_m[i]):
            reasons.append(f"range {r:g} m needs more than {OMEGA_MAX:g} rad/s ({float(hi.range_m[i]):.2f} m)")
        elif not abs(float(f.range_m[i]) - r) < 1e-6:
            reasons.append("no launch rate found for this range")
        elif not t_launch[i] > 0:
            reasons.append(f"the flight alone takes {float(f.flight_time_s[i]):.3f} s: the ball cannot arrive by "
                           f"{float(Ta[i]):g} s")
        else:
            reasons.append("")
    ok = np.array([r == "" for r in reasons])
    nan = np.full(n, math.nan)
    return LaunchTargets(omega_rad_s=np.where(ok, om.numpy(), nan), t_launch_s=np.where(ok, t_launch, nan),
                         flight_time_s=np.where(ok, f.flight_time_s.numpy(), nan), reasons=tuple(reasons))


# ----------------------------------------------------------------------------- flights of launches
def landing_of(omega, theta, t_launch, params, *, drag: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Where and when the balls of launches land: ``(range_m, t_arrival_s)``, numpy ``(N,)`` each.

    ``omega`` [rad/s], ``theta`` [rad] and ``t_launch`` [s] are array-like of one shape (any,
    flattened); NaN inputs (no launch) and balls that do not land give NaN.
    """
    om = np.asarray(omega, dtype=float).reshape(-1)
    th = np.array(np.broadcast_to(np.asarray(theta, dtype=float), np.shape(omega))).reshape(-1)
    tl = np.asarray(t_launch, dtype=float).reshape(-1)
    if not (om.shape == th.shape == tl.shape):
        raise InputError(f"landing_of: omega {om.shape}, theta {th.shape} and t_launch {tl.shape} differ")
    if om.size == 0:
        return np.zeros(0), np.zeros(0)
    f = fly(torch.as_tensor(om), torch.as_tensor(th), torch.as_tensor(tl), params, drag=drag)
    return f.range_m.numpy().copy(), f.t_arrival_s.numpy().copy()


def launch_tolerances(omega, params, *, range_tol: float = RANGE_TOL, t_tol: float = ARRIVAL_TOL,
                      drag: bool = True) -> tuple[float, float]:
    """Launch tolerances ``(omega_tol [rad/s], t_tol [s])`` that keep full-stroke landings within
    ``range_tol`` [m] and ``t_tol`` [s] to first order at the launch rates ``omega`` ``(N,)`` (module
    notes; the tightest row sets both)."""
    om = torch.as_tensor(np.asarray(omega, dtype=float).reshape(-1)).clone().requires_grad_(True)
    if om.numel() == 0:
        return 0.5, 0.5 * t_tol
    th = torch.full_like(om, float(params.extensor.theta_k))
    with torch.enable_grad():
        f = fly(om, th, torch.zeros_like(om), params, drag=drag)
        dR, = torch.autograd.grad(f.range_m.sum(), om, retain_graph=True)
        dT, = torch.autograd.grad(f.flight_time_s.sum(), om)
    dR, dT = float(dR.abs().max()), float(dT.abs().max())
    w_tol = min(0.5 * range_tol / max(dR, 1e-12), 0.5 * t_tol / max(dT, 1e-12))
    return float(min(w_tol, 0.5)), 0.5 * float(t_tol)


# ----------------------------------------------------------------------------- solving landings
@dataclass(frozen=True)
class LandingResult:
    """Landing targets solved (:func:`solve_landings`); arrays ``(N,)`` unless noted, NaN where none.

    Attributes
    ----------
    landing_targets : numpy.ndarray, shape ``(N, 2)``
        ``(range [m], t_arrival [s])``.
    launch : LaunchTargets
        Their launch targets (NaN and a reason where no launch gives the landing).
    shooting : ShootingResult or None
        The batched solve of the rows with a launch target (``rows`` says which); None if none had one.
    rows : numpy.ndarray of int
        Row of each shooting target in the landing targets.
    knots : numpy.ndarray, shape ``(N, K)``
        Knots [N] (NaN rows: no launch target).
    range_m, t_arrival_s
        The achieved launch flown again.
    converged : numpy.ndarray of bool
        Shooting converged at full stroke and the landing is within the tolerances.
    reasons : tuple of str
        Empty where converged; else why not.
    tolerances : dict
        ``range_m``, ``t_arrival_s`` (the landing's) and ``omega_rad_s``, ``t_launch_s`` (the shooting's).
    wall_time_s : float
    """

    landing_targets: np.ndarray
    launch: LaunchTargets
    shooting: Optional[Any]
    rows: np.ndarray
    knots: np.ndarray
    range_m: np.ndarray
    t_arrival_s: np.ndarray
    converged: np.ndarray
    reasons: tuple[str, ...]
    tolerances: dict
    wall_time_s: float

    @property
    def n_targets(self) -> int:
        return int(self.landing_targets.shape[0])

    def achieved_launch(self) -> dict[str, np.ndarray]:
        """``omega``, ``t_launch``, ``theta``, ``full_stroke`` ``(N,)`` of the solved knots (NaN/False where none)."""
        n = self.n_targets
        out = {k: np.full(n, math.nan) for k in ("omega", "t_launch", "theta")}
        out["full_stroke"] = np.zeros(n, dtype=bool)
        if self.shooting is not None:
            s = self.shooting
            out["omega"][self.rows], out["t_launch"][self.rows] = s.omega, s.t_launch
            out["theta"][self.rows], out["full_stroke"][self.rows] = s.theta_launch, s.full_stroke
        return out

    def row(self, i: int) -> dict[str, Any]:
        """JSON-ready dict of landing target ``i`` (as ``python -m sysid.shoot --land --json``'s landing part)."""
        def f(v):
            v = float(v)
            return v if math.isfinite(v) else None
        er = self.range_m[i] - self.landing_targets[i, 0]
        et = self.t_arrival_s[i] - self.landing_targets[i, 1]
        return {"landing_target": {"range_m": f(self.landing_targets[i, 0]), "t_arrival_s": f(self.landing_targets[i, 1])},
                "launch_target": {"omega_launch_rad_s": f(self.launch.omega_rad_s[i]),
                                  "t_launch_s": f(self.launch.t_launch_s[i])},
                "landing": {"range_m": f(self.range_m[i]), "t_arrival_s": f(self.t_arrival_s[i])},
                "landing_error": None if not math.isfinite(er) else {"range_m": float(er), "t_arrival_s": float(et)},
                "converged": bool(self.converged[i]), "reason": self.reasons[i]}


def solve_landings(model, params, landing_targets, *, range_tol: float = RANGE_TOL, t_tol: float = ARRIVAL_TOL,
                   drag: bool = True, progress: bool = False, **problem_kw) -> LandingResult:
    """Knots whose balls land at ``landing_targets`` ``(N, 2)`` = ``(range [m], t_arrival [s])`` (module notes).

    ``problem_kw`` go to :class:`~sysid.control.shooting.ShootingProblem` (``knot_dt``, ``horizon``,
    ``max_iter``, ``restarts``, ...); the full stroke is always required and the launch tolerances
    are derived from ``range_tol`` [m] and ``t_tol`` [s] (:func:`launch_tolerances`).
    """
    import time

    from sysid.control.shooting import ShootingProblem

    t0 = time.perf_counter()
    tg = np.asarray(landing_targets, dtype=float)
    if tg.ndim == 1:
        tg = tg.reshape(1, -1)
    if tg.ndim != 2 or tg.shape[1] != 2 or tg.shape[0] < 1:
        raise InputError(f"landing: targets must have shape (N, 2) = (range [m], t_arrival [s]), got {tg.shape}")
    if not (np.all(np.isfinite(tg)) and np.all(tg > 0)):
        raise InputError("landing: target ranges and arrival times must be finite and > 0")
    for name, v in (("range_tol", range_tol), ("t_tol", t_tol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"landing: {name} must be > 0, got {v!r}")
    for bad in ("full_stroke", "min_theta", "max_theta", "omega_tol", "t_tol", "targets"):
        if bad in problem_kw:
            raise InputError(f"landing: {bad} is set by the landing solve (full stroke, derived tolerances)")
    n = tg.shape[0]
    lt = launch_for_landing(tg[:, 0], tg[:, 1], params, drag=drag)
    rows = np.nonzero(lt.ok)[0]
    w_tol, tl_tol = launch_tolerances(lt.omega_rad_s[rows], params, range_tol=range_tol, t_tol=t_tol, drag=drag)
    reasons = list(lt.reasons)
    rng, tar = np.full(n, math.nan), np.full(n, math.nan)
    conv = np.zeros(n, dtype=bool)
    res, knots = None, None
    if rows.size:
        prob = ShootingProblem(model, params, np.stack([lt.omega_rad_s[rows], lt.t_launch_s[rows]], 1),
                               full_stroke=True, omega_tol=w_tol, t_tol=tl_tol, **problem_kw)
        res = prob.solve(progress=progress)
        knots = np.full((n, res.knots.shape[1]), math.nan)
        knots[rows] = res.knots
        full = res.full_stroke
        r, ta = landing_of(np.where(full, res.omega, np.nan), res.theta_launch, res.t_launch, params, drag=drag)
        rng[rows], tar[rows] = r, ta
        for q, i in enumerate(rows):
            er, et = r[q] - tg[i, 0], ta[q] - tg[i, 1]
            if not res.launched[q]:
                reasons[i] = "no launch found"
            elif not full[q]:
                reasons[i] = "no full-stroke launch found"
            elif res.converged[q] and abs(er) <= range_tol and abs(et) <= t_tol:
                conv[i] = True
            else:
                reasons[i] = (f"not reached: closest landing {r[q]:.4f} m at {ta[q]:.5f} s (error {er * 100:+.2f} cm, "
                              f"{et * 1e3:+.3f} ms; launch {res.omega[q]:.3f} rad/s at {res.t_launch[q]:.5f} s for "
                              f"the target {lt.omega_rad_s[i]:.3f} rad/s at {lt.t_launch_s[i]:.5f} s)")
    if knots is None:
        from sysid.control.evaluation import n_knots_for
        from sysid.control.shooting import DEFAULT_HORIZON
        from sysid.model.profiles import DEFAULT_KNOT_DT

        k = n_knots_for(problem_kw.get("horizon", DEFAULT_HORIZON), problem_kw.get("knot_dt", DEFAULT_KNOT_DT))
        knots = np.full((n, k), math.nan)
    return LandingResult(landing_targets=tg, launch=lt, shooting=res, rows=rows, knots=knots, range_m=rng,
                         t_arrival_s=tar, converged=conv, reasons=tuple("" if c else r for c, r in zip(conv, reasons)),
                         tolerances={"range_m": float(range_tol), "t_arrival_s": float(t_tol),
                                     "omega_rad_s": float(w_tol), "t_launch_s": float(tl_tol)},
                         wall_time_s=time.perf_counter() - t0)
