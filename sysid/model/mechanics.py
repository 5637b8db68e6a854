"""Kinematics and spring mechanics shared by both hybrid models (docs/physics.md, "Geometry").

Frame: femur-fixed, knee O at the origin, femur axis +x, angles counter-clockwise. A point
in polar notation ``(rho, a)`` is ``rho (cos a, sin a)``; leg points turn with theta.

Everything here is a pure function of the leg angle ``theta`` (and the rotor position ``x``
for the line constraint) and the parameter set. Inputs may be torch tensors of any shape
(``(batch,)`` in the simulator) or NumPy arrays / floats (used by the scipy reference path);
the array namespace follows the inputs. Parameters may be floats, 0-d tensors, or tensors of
shape ``(batch,)``.

Equations (paper numbering, typos corrected as in docs/physics.md):

* flexor segment F->L (law of cosines, eq. 4):
  ``d = sqrt(l_f^2 + l_t^2 - 2 l_f l_t cos(beta))``, ``beta = theta + gamma_f - phi_t``;
  moment arm ``r = d' = l_f l_t sin(beta) / d``; ``r' = d'' = (l_f l_t cos(beta) - r^2) / d``.
* extensor spring E->A: length ``s(theta)`` by the same law; extension ``e = s - s(theta_k)``;
  force ``f_e = f_pl + k e`` while ``e > 0`` else 0 (eq. 3 generalised to a near anchor);
  torque ``tau_e = -f_e s'``; potential ``V_e = f_pl e + k e^2 / 2``.
* line constraint (taut): ``Phi(theta, x) = x - (d(theta) - d(theta0)) = 0``;
  Jacobian ``J = dPhi/d(theta, x) = [-r, 1]``; ``dJ/dt = [-r' theta_dot, 0]``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from sysid._errors import ConfigError

__all__ = [
    "CosineLaw",
    "cosine_law",
    "flexor_geometry",
    "moment_arm",
    "spring_geometry",
    "spring_extension",
    "extensor_force",
    "extensor_torque",
    "extensor_potential",
    "balance_force",
    "line_gap",
    "line_jacobian",
    "line_jacobian_dot",
    "check_geometry",
]


def _ns(x: Any):
    """Array namespace of ``x``: torch for tensors, NumPy otherwise."""
    return torch if isinstance(x, torch.Tensor) else np


class CosineLaw(NamedTuple):
    """Length of a triangle side and its first two derivatives with respect to the angle."""

    length: Any
    d1: Any
    d2: Any


def cosine_law(a: Any, b: Any, angle: Any) -> CosineLaw:
    """Side opposite ``angle`` in a triangle with sides ``a``, ``b`` [m], and its derivatives.

    Notes
    -----
    ``L = sqrt(a^2 + b^2 - 2ab cos(angle))``, ``L' = ab sin(angle) / L``,
    ``L'' = (ab cos(angle) - L'^2) / L`` (derivatives with respect to ``angle``).
    """
    xp = _ns(angle)
    ab = a * b
    c, s = xp.cos(angle), xp.sin(angle)
    length = xp.sqrt(a * a + b * b - 2.0 * ab * c)
    d1 = ab * s / length
    d2 = (ab * c - d1 * d1) / length
    return CosineLaw(length, d1, d2)


def flexor_geometry(theta: Any, p) -> CosineLaw:
    """Flexor segment F->L: ``(d, r, r')`` at leg angle ``theta`` [rad] (eq. 4).

    ``d`` [m] is the segment length, ``r = d'`` [m] the moment arm of the line tension about
    the knee, ``r' = d''`` [m/rad].
    """
    f = p.flexor
    return cosine_law(f.l_f, f.l_t, theta + f.gamma_f - f.phi_t)


def moment_arm(theta: Any, p) -> Any:
    """Moment arm ``r(theta) = d'(theta)`` [m] of the flexor line (paper: ``l_f sin(alpha)``)."""
    return flexor_geometry(theta, p).d1


def spring_geometry(theta: Any, p) -> CosineLaw:
    """Extensor spring E->A: ``(s, s', s'')`` at leg angle ``theta`` [rad]."""
    e = p.extensor
    return cosine_law(e.l_e, e.a_e, theta + e.gamma_e - e.phi_a)


def spring_extension(theta: Any, p) -> Any:
    """Spring extension beyond its preload length, ``e = s(theta) - s(theta_k)`` [m]."""
    return spring_geometry(theta, p).length - p.spring_rest_length


def extensor_force(theta: Any, p, engaged: bool | None = None) -> Any:
    """Spring force ``f_e`` [N] (eq. 3).

    Parameters
    ----------
    theta
        Leg angle [rad].
    engaged
        ``None`` (default): the physical law, ``f_pl + k e`` while ``e > 0`` and 0 once the
        spring reaches its preload length. ``True``: the smooth extension ``f_pl + k e`` for
        every theta (the flow of a spring-driven mode, whose end is an event). ``False``: 0.
    """
    ext = spring_extension(theta, p)
    f = p.extensor.f_pl + p.extensor.k * ext
    if engaged is True:
        return f
    xp = _ns(f)
    if engaged is False:
        return f * 0.0
    return xp.where(ext > 0, f, f * 0.0)


def extensor_torque(theta: Any, p, engaged: bool | None = None) -> Any:
    """Extensor torque about the knee ``tau_e = -f_e s'(theta)`` [N m] (eq. 3)."""
    geo = spring_geometry(theta, p)   # one law-of-cosines evaluation gives both e and s'
    ext = geo.length - p.spring_rest_length
    f = p.extensor.f_pl + p.extensor.k * ext
    if engaged is False:
        f = f * 0.0
    elif engaged is None:
        f = _ns(f).where(ext > 0, f, f * 0.0)
    return -f * geo.d1


def extensor_potential(theta: Any, p) -> Any:
    """Spring potential ``V_e = f_pl e + k e^2 / 2`` for ``e > 0``, else 0 [J]."""
    e = spring_extension(theta, p)
    xp = _ns(e)
    v = p.extensor.f_pl * e + 0.5 * p.extensor.k * e * e
    return xp.where(e > 0, v, v * 0.0)


def balance_force(p) -> Any:
    """Line tension that holds the leg at rest at ``theta0``: ``F_bal = tau_e(theta0) / r(theta0)`` [N]."""
    th0 = p.leg.theta0
    return extensor_torque(th0, p) / moment_arm(th0, p)


def line_gap(theta: Any, x: Any, p) -> Any:
    """Line constraint ``Phi = x - (d(theta) - d(theta0))`` [m]: 0 when taut, > 0 when slack.

    ``x`` [m] is the rotor displacement toward the lump (line paid out to the leg).
    """
    return x - (flexor_geometry(theta, p).length - p.flexor_rest_length)


def line_jacobian(theta: Any, p) -> tuple[Any, Any]:
    """Jacobian of :func:`line_gap` with respect to ``(theta, x)``: ``(-r(theta), 1)``."""
    r = moment_arm(theta, p)
    return -r, r * 0.0 + 1.0


def line_jacobian_dot(theta: Any, theta_dot: Any, p) -> tuple[Any, Any]:
    """Time derivative of the Jacobian along a motion: ``(-r'(theta) theta_dot, 0)``."""
    r1 = flexor_geometry(theta, p).d2
    return -r1 * theta_dot, r1 * 0.0


def check_geometry(p, source: str = "config", n: int = 201) -> None:
    """Raise :class:`ConfigError` if the geometry cannot close or cannot work over ``[theta0, theta_max]``.

    Checks (on ``n`` angles): the flexor triangle K-F-L is non-degenerate with a positive
    moment arm (``0 < beta < pi``, triangle inequality strict); the spring triangle K-E-A is
    non-degenerate; the spring is stretched at ``theta0`` and shortens as the leg extends
    (``s' < 0`` on ``[theta0, theta_k]``) so that it drives the leg.
    """
    def fl(v):
        return float(v.detach().max()) if isinstance(v, torch.Tensor) else float(v)

    th0, thmax, thk = fl(p.leg.theta0), fl(p.leg.theta_max), fl(p.extensor.theta_k)
    f, e = p.flexor, p.extensor
    thetas = np.linspace(th0, thmax, n)
    lf, lt, gf, pt = fl(f.l_f), fl(f.l_t), fl(f.gamma_f), fl(f.phi_t)
    beta = thetas + gf - pt
    d = np.sqrt(lf**2 + lt**2 - 2 * lf * lt * np.cos(beta))
    if not (np.all(d > abs(lf - lt) + 1e-12) and np.all(d < lf + lt - 1e-12)):
        raise ConfigError(
            f"{source}: flexor geometry cannot close: triangle knee-F-lump is degenerate for some theta in "
            f"[leg.theta0, leg.theta_max] (check flexor.l_f, flexor.l_t, flexor.gamma_f, flexor.phi_t)"
        )
    if not np.all(np.sin(beta) > 0):
        raise ConfigError(
            f"{source}: flexor geometry: the line's moment arm must stay positive over [leg.theta0, leg.theta_max] "
            f"(need 0 < theta + flexor.gamma_f - flexor.phi_t < pi)"
        )
    le, ae, ge, pa = fl(e.l_e), fl(e.a_e), fl(e.gamma_e), fl(e.phi_a)
    th_s = np.linspace(th0, thk, n)
    ang = th_s + ge - pa
    s = np.sqrt(le**2 + ae**2 - 2 * le * ae * np.cos(ang))
    if not (np.all(s > abs(le - ae) + 1e-12) and np.all(s < le + ae + 1e-12)) or np.any(s <= 0):
        raise ConfigError(
            f"{source}: extensor geometry cannot close: triangle knee-E-anchor is degenerate "
            f"(check extensor.l_e, extensor.a_e, extensor.gamma_e, extensor.phi_a)"
        )
    s1 = le * ae * np.sin(ang) / s
    if not np.all(s1[:-1] < 0) or not s[0] > s[-1]:
        raise ConfigError(
            f"{source}: extensor geometry: the spring must be stretched at leg.theta0 and shorten until "
            f"extensor.theta_k (it does not drive the leg with these angles)"
        )
