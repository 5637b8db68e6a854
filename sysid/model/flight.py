"""The ball's free flight after launch (docs/physics.md, "Projectile flight"): release state and dynamics.

World frame: ``x`` horizontal and forward, ``y`` up, gravity ``g`` along ``-y``. The knee sits at
``launcher.pivot_height``; the femur axis points at ``launcher.mount_angle`` from ``+x``. At launch
the ball, at ``r_p = leg.projectile_radius`` along the leg, is at the world angle
``a = mount_angle + theta_launch``::

    position  (r_p cos a, pivot_height + r_p sin a)                       [m]
    velocity  omega_launch r_p (-sin a, cos a)                             [m/s]

and flies under gravity and quadratic drag, ``m_p dv/dt = -m_p g e_y - (rho_air C_d A / 2) |v| v``,
with ``A = pi d^2 / 4`` the cross-section of a sphere of the ball's mass and density,
``d = (6 m_p / (pi rho_p))^(1/3)``. Dividing by ``m_p``: ``dv/dt = -g e_y - k |v| v`` with the
drag constant :func:`drag_constant` ``k = rho_air C_d A / (2 m_p)`` [1/m].

Without drag the flight has a closed form (:func:`drag_free_landing`). These are pure functions of
the state and the parameters, batch-first; :mod:`sysid.solver.flight` integrates them.
"""

from __future__ import annotations

import math

import torch

__all__ = ["G", "ball_diameter", "drag_constant", "release_state", "flight_rhs", "drag_free_landing"]

G = 9.80665  # m/s^2, standard gravity


def ball_diameter(p) -> torch.Tensor:
    """Diameter [m] of a sphere of ``leg.projectile_mass`` at ``launcher.projectile_density``."""
    return (6.0 * p.leg.projectile_mass / (math.pi * p.launcher.projectile_density)) ** (1.0 / 3.0)


def drag_constant(p) -> torch.Tensor:
    """``k = rho_air C_d (pi d^2 / 4) / (2 m_p)`` [1/m]: the drag deceleration is ``k |v|^2``."""
    d = ball_diameter(p)
    area = math.pi * d * d / 4.0
    return p.launcher.air_density * p.launcher.drag_coefficient * area / (2.0 * p.leg.projectile_mass)


def release_state(omega: torch.Tensor, theta: torch.Tensor, p) -> torch.Tensor:
    """Ball state ``(x, y, vx, vy)`` [m, m, m/s, m/s] at launch, ``(B, 4)``, from ``omega``, ``theta`` ``(B,)``."""
    a = p.launcher.mount_angle + theta
    r = p.leg.projectile_radius
    ca, sa = torch.cos(a), torch.sin(a)
    return torch.stack([r * ca, p.launcher.pivot_height + r * sa, -omega * r * sa, omega * r * ca], dim=1)


def flight_rhs(t: torch.Tensor, s: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Time derivative of the ball state ``s = (x, y, vx, vy)`` ``(B, 4)`` under gravity and drag ``k`` [1/m]."""
    vx, vy = s[:, 2], s[:, 3]
    speed = torch.sqrt(vx * vx + vy * vy)
    return torch.stack([vx, vy, -k * speed * vx, -G - k * speed * vy], dim=1)


def drag_free_landing(s0: torch.Tensor, landing_height) -> dict[str, torch.Tensor]:
    """Closed-form flight without drag from ``s0`` ``(B, 4)`` to the plane ``y = landing_height``.

    ``T = (vy + sqrt(vy^2 + 2 g (y0 - h))) / g`` (the later root: the descending crossing), range
    ``x0 + vx T``, apex ``y0 + max(vy, 0)^2 / (2 g)``. NaN where the plane is never reached
    (``vy^2 + 2 g (y0 - h) < 0``: released below it and too slowly upwards).
    """
    x0, y0, vx, vy = s0.unbind(1)
    disc = vy * vy + 2.0 * G * (y0 - landing_height)
    ok = disc >= 0
    root = torch.sqrt(torch.where(ok, disc, torch.ones_like(disc)))
    T = (vy + root) / G
    nan = torch.full_like(T, math.nan)
    T = torch.where(ok & (T > 0), T, nan)
    up = torch.clamp(vy, min=0.0)
    return {"flight_time_s": T, "range_m": x0 + vx * T, "apex_m": y0 + up * up / (2.0 * G),
            "x": x0 + vx * T, "vy_land": vy - G * T}
