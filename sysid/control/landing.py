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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from sysid._errors import InputError
from sysid.solver.flight import fly

__all__ = ["LaunchTargets", "launch_for_landing", "OMEGA_MAX"]

OMEGA_MAX = 400.0   # rad/s: no launch of this mechanism is faster (the spring alone gives 130 rad/s)
_NEWTON_ITERS = 30
_RANGE_TOL = 1e-9   # m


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
