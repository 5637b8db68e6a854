"""Batched, differentiable flight of the ball from launch to the landing plane.

:func:`fly` takes the launch of ``B`` rows (rate [rad/s], angle [rad], time [s], e.g. from a
:class:`~sysid.solver.simulator.SimResult`) and the parameter set, and returns a :class:`Flight`:
range, flight time, arrival time (from the command start), apex, launch speed and angle, the
release point, and optionally the trajectory.

* ``drag=False``: the closed form of :func:`sysid.model.flight.drag_free_landing` (exact).
* ``drag=True``: fixed-step RK4 on :func:`sysid.model.flight.flight_rhs` (``dt`` [s], default 2 ms;
  the flight takes ~1 s), all rows in one batch, until every row has crossed the landing plane
  going down. The crossing and the apex (``vy = 0``) are located on the step's cubic Hermite
  interpolant: bisection without gradients, then one Newton step carried by autograd, so that
  gradients of the landing time follow the implicit function theorem (as the simulator's events).
  With the default step the range agrees with a tight scipy solution to ~1e-6 m (tested).

Rows without a launch (NaN inputs) give NaN outputs and ``landed = False`` and never enter the
graph of the others. Everything is batch-first torch, float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch

from sysid._errors import InputError
from sysid.model.flight import drag_constant, drag_free_landing, flight_rhs, release_state
from sysid.solver.integrators import RK4, hermite

__all__ = ["Flight", "fly", "DEFAULT_FLIGHT_DT", "MAX_FLIGHT_S"]

DEFAULT_FLIGHT_DT = 2e-3  # s
MAX_FLIGHT_S = 20.0       # s: a flight still in the air after this is reported as not landed
_BISECT = 50


@dataclass(frozen=True)
class Flight:
    """The flights of ``B`` launches (tensors ``(B,)`` unless noted; NaN where ``landed`` is False).

    ``range_m`` is the landing point's ``x`` [m] (the knee at ``x = 0``), ``flight_time_s`` from the
    launch, ``t_arrival_s = t_launch + flight_time`` from the command start, ``apex_m`` the highest
    ``y`` [m], ``launch_speed_m_s`` and ``launch_angle_rad`` (direction of the velocity from ``+x``,
    counter-clockwise), ``release_x_m``/``release_y_m`` the release point. ``t`` ``(B, N)`` and
    ``xy`` ``(B, N, 2)`` hold the trajectory when asked for (points after landing repeat it).
    """

    range_m: torch.Tensor
    flight_time_s: torch.Tensor
    t_arrival_s: torch.Tensor
    apex_m: torch.Tensor
    launch_speed_m_s: torch.Tensor
    launch_angle_rad: torch.Tensor
    release_x_m: torch.Tensor
    release_y_m: torch.Tensor
    landed: torch.Tensor
    drag: bool
    t: Optional[torch.Tensor] = None
    xy: Optional[torch.Tensor] = None

    def summary(self, i: int = 0) -> Optional[dict]:
        """JSON-ready dict of row ``i`` (``python -m sysid.simulate``'s ``flight``), ``None`` without a landing."""
        if not bool(self.landed[i]):
            return None
        keys = ("range_m", "flight_time_s", "t_arrival_s", "apex_m", "launch_speed_m_s", "launch_angle_rad",
                "release_x_m", "release_y_m")
        return {k: float(getattr(self, k)[i]) for k in keys}


def fly(omega: torch.Tensor, theta: torch.Tensor, t_launch: torch.Tensor, params, *, drag: bool = True,
        dt: float = DEFAULT_FLIGHT_DT, trajectory: bool = False, max_time: float = MAX_FLIGHT_S) -> Flight:
    """Fly ``B`` balls from their launches (``omega`` [rad/s], ``theta`` [rad], ``t_launch`` [s], ``(B,)``).

    ``params`` must carry the ``launcher`` group (:class:`sysid.model.params.Launcher`). Raises
    :class:`~sysid.InputError` for a non-positive or non-finite ``dt`` or non-float64 inputs.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise InputError(f"fly: dt must be a positive number, got {dt!r}")
    omega, theta, t_launch = (torch.as_tensor(v, dtype=torch.float64) for v in (omega, theta, t_launch))
    for v, name in ((omega, "omega"), (theta, "theta"), (t_launch, "t_launch")):
        if v.dim() != 1:
            raise InputError(f"fly: {name} must have shape (B,), got {tuple(v.shape)}")
    p = params.as_tensors(dtype=torch.float64, device=omega.device)
    ok = torch.isfinite(omega) & torch.isfinite(theta) & torch.isfinite(t_launch)
    # rows without a launch fly a harmless placeholder, detached, and are reported NaN
    om = torch.where(ok, omega, torch.zeros_like(omega))
    th = torch.where(ok, theta, torch.zeros_like(theta))
    s0 = release_state(om, th, p)
    speed = om.abs() * p.leg.projectile_radius
    vx0, vy0 = s0[:, 2], s0[:, 3]
    angle = torch.atan2(vy0, vx0)
    h_land = p.launcher.landing_height
    if drag:
        out = _integrate(s0, drag_constant(p), h_land, dt, max_time, trajectory, ok)
    else:
        cf = drag_free_landing(s0, h_land)
        out = {"flight_time_s": cf["flight_time_s"], "range_m": cf["range_m"], "apex_m": cf["apex_m"]}
        if trajectory:
            T = torch.nan_to_num(cf["flight_time_s"], nan=0.0)
            n = max(2, int(math.ceil(float(T.max()) / dt)) + 1) if T.numel() else 2
            tt = torch.linspace(0.0, 1.0, n, dtype=torch.float64)[None, :] * T[:, None]
            x = s0[:, :1] + vx0[:, None] * tt
            y = s0[:, 1:2] + vy0[:, None] * tt - 0.5 * 9.80665 * tt * tt
            out["t"], out["xy"] = tt, torch.stack([x, y], dim=-1)
    landed = ok & torch.isfinite(out["flight_time_s"])
    nan = torch.full_like(omega, math.nan)

    def m(v):
        return torch.where(landed, v, nan)

    return Flight(range_m=m(out["range_m"]), flight_time_s=m(out["flight_time_s"]),
                  t_arrival_s=m(t_launch + out["flight_time_s"]), apex_m=m(out["apex_m"]),
                  launch_speed_m_s=torch.where(ok, speed, nan), launch_angle_rad=torch.where(ok, angle, nan),
                  release_x_m=torch.where(ok, s0[:, 0], nan), release_y_m=torch.where(ok, s0[:, 1], nan),
                  landed=landed, drag=drag, t=out.get("t"), xy=out.get("xy"))


def _integrate(s0, k, h_land, dt, max_time, trajectory, ok):
    """RK4 from ``s0`` until each row crosses ``y = h_land`` going down; landing and apex located (module notes)."""
    B = s0.shape[0]
    h_land = torch.as_tensor(h_land, dtype=s0.dtype, device=s0.device).expand(B)
    rk4 = RK4()
    t = torch.zeros(B, dtype=s0.dtype, device=s0.device)
    s = s0
    f = flight_rhs(t, s, k)
    active = ok.clone()
    T_land = torch.full((B,), math.nan, dtype=s0.dtype, device=s0.device)
    x_land = T_land.clone()
    apex = s0[:, 1].clone()
    ts, xys = [t], [s[:, :2]]
    h = torch.full((B,), dt, dtype=s0.dtype, device=s0.device)
    n_max = int(math.ceil(max_time / dt))
    vf = lambda tt, ss: flight_rhs(tt, ss, k)  # noqa: E731
    for _ in range(n_max):
        if not bool(active.any()):
            break
        s1 = rk4.step(vf, t, s, h, f)
        t1 = t + h
        f1 = flight_rhs(t1, s1, k)
        # apex: vy changes sign from + to - within the step
        up_down = active & (s[:, 3] > 0) & (s1[:, 3] <= 0)
        if bool(up_down.any()):
            r = up_down.nonzero().squeeze(1)
            sa = _locate(s[r], f[r], s1[r], f1[r], h[r], lambda x: x[:, 3], descending=True)
            ya = hermite(s[r], f[r], s1[r], f1[r], h[r], sa)[:, 1]
            apex = apex.index_put((r,), ya)
        # landing: y - h_land from > 0 to <= 0 while descending
        land = active & (s[:, 1] > h_land) & (s1[:, 1] <= h_land) & (s1[:, 3] < 0)
        if bool(land.any()):
            r = land.nonzero().squeeze(1)
            hl = h_land[r]
            sl = _locate(s[r], f[r], s1[r], f1[r], h[r], lambda x: x[:, 1] - hl, descending=True)
            xl = hermite(s[r], f[r], s1[r], f1[r], h[r], sl)
            T_land = T_land.index_put((r,), t[r] + sl * h[r])
            x_land = x_land.index_put((r,), xl[:, 0])
            active = active & ~land
        keep = active[:, None]
        s = torch.where(keep, s1, s)
        f = torch.where(keep, f1, f)
        t = torch.where(active, t1, t)
        if trajectory:
            ts.append(t)
            xys.append(torch.where(keep, s1[:, :2], torch.stack([x_land, h_land], 1)))
    # a row released below the plane, or still flying: not landed (T stays NaN)
    out = {"flight_time_s": T_land, "range_m": x_land, "apex_m": apex}
    if trajectory:
        out["t"], out["xy"] = torch.stack(ts, 1), torch.stack(xys, 1)
    return out


def _locate(s0, f0, s1, f1, h, g, descending: bool) -> torch.Tensor:
    """Fraction ``s`` in [0, 1] of the step where ``g(hermite(s))`` crosses 0 (bisection, then one
    autograd-carried Newton step: the implicit-function gradient)."""
    with torch.no_grad():
        a = torch.zeros_like(h)
        b = torch.ones_like(h)
        for _ in range(_BISECT):
            mid = 0.5 * (a + b)
            gm = g(hermite(s0, f0, s1, f1, h, mid))
            past = gm <= 0 if descending else gm >= 0
            b = torch.where(past, mid, b)
            a = torch.where(past, a, mid)
        sb = 0.5 * (a + b)
        eps = 1e-6
        slope = (g(hermite(s0, f0, s1, f1, h, sb + eps)) - g(hermite(s0, f0, s1, f1, h, sb - eps))) / (2 * eps)
    if not torch.is_grad_enabled():
        return sb
    gv = g(hermite(s0, f0, s1, f1, h, sb))
    ok = torch.isfinite(slope) & (slope != 0)
    return sb - torch.where(ok, gv / torch.where(ok, slope, torch.ones_like(slope)), torch.zeros_like(gv))
