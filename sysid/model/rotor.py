"""The rotordynamics hybrid model, eqs. 5-6 of the paper derived consistently.

The voice-coil rotor (mass ``m``, damping ``c``, dry friction ``F``) is coupled to the leg
by the flexor line, a holonomic constraint ``Phi = x - (d(theta) - d(theta0)) = 0`` whose
multiplier is the line tension ``T >= 0``. State ``x = (theta, theta_dot, x, x_dot)``
[rad, rad/s, m, m/s]; ``x`` grows as line is paid out to the leg.

Taut line (eq. 6, consistent form; ``Q = f_fc + F(x_dot) + c x_dot``)::

    [ I   0   r ] [theta_ddot]   [ tau_e            ]
    [ 0   m  -1 ] [x_ddot    ] = [ -Q               ]
    [ r  -1   0 ] [T         ]   [ -r' theta_dot^2  ]

    T = (Q + m r tau_e / I + m r' theta_dot^2) / (1 + m r^2 / I)
    theta_ddot = (tau_e - r T) / I,   x_ddot = r theta_ddot + r' theta_dot^2

Slack line: ``I theta_ddot = tau_e``; ``m x_ddot = -f_fc - sigma F(|x_dot|) - c x_dot`` while
the rotor slides in direction ``sigma``, ``x_ddot = 0`` while it sticks (``|f_fc| <= static``).
Re-tension (gap closes) is a perfectly inelastic line impact conserving
``I theta_dot + m r x_dot``; before launch it *is* the launch, with ``omega = theta_dot^-``.

Internal modes and their public names (docs/physics.md):

================  ================  ===============================================
internal          public            leaves by
================  ================  ===============================================
``pre``           ``pre``           ``f_fc < F_hold - static`` -> ``spring_taut``
                                    (``F_hold = tau_e / r``: F_bal on the stop; a
                                    leg that comes to rest before arming is held
                                    where it stopped, and there also released
                                    back, ``taut_back``, by ``f_fc > F_hold + static``)
``taut_unarmed``  ``spring_taut``   just released, ``theta_dot < ARM_OMEGA``: arms when
                                    ``theta_dot`` reaches it (a located event); if the
                                    leg comes to rest first it is held (``pre``) or
                                    turns back (``taut_back``, friction reversed)
``taut_back``     ``spring_taut``   leg pulled back; back at ``theta0`` -> ``pre``
``spring_taut``   ``spring_taut``   ``T = 0`` -> slack; ``theta = theta_k`` ->
                                    ``nospring_taut`` (launch); ``theta_ddot <= 0``
                                    -> launch (armed only); back at ``theta0`` -> ``pre``
``slack_fwd``     ``spring_slack``  rotor sliding toward the lump (sigma = +1)
``slack_back``    ``spring_slack``  rotor sliding away (sigma = -1)
``slack_stuck``   ``spring_slack``  rotor stuck; slides when ``|f_fc| > static``
                                    (all slack: gap = 0 -> impact = launch;
                                    ``theta = theta_k`` -> ``free`` = launch)
``nospring_taut`` ``nospring_taut`` launch at entry
``free``          ``free``          launch at entry
``post``          ``post``          end
================  ================  ===============================================
"""

from __future__ import annotations

import math

import torch

from sysid.model import mechanics
from sysid.model.hybrid import (Aux, AbstractHybridModel, Guard, guard_armed, guard_back_at_stop, guard_decelerating,
                     guard_spring_end, hold_force, stop_reset)

__all__ = ["RotorModel", "line_tension"]

# internal mode numbers (RotorModel.mode_names)
_TAUT_UNARMED, _TAUT, _TAUT_BACK, _FWD, _BACK, _STUCK, _NOSPRING_TAUT, _FREE = 1, 2, 3, 4, 5, 6, 7, 8


def line_tension(theta, theta_dot, x_dot, u, p, tau=None, geo=None, sigma=1.0):
    """Taut-line tension ``T`` [N] and leg acceleration [rad/s^2] (eq. 6, closed form).

    Parameters
    ----------
    theta, theta_dot, x_dot : tensors ``(batch,)``
        Leg angle [rad], leg rate [rad/s], rotor velocity [m/s].
    u : tensor ``(batch,)``
        Commanded force ``f_fc`` [N] (positive pulls the rotor back, restraining the leg).
    sigma : float or tensor ``(batch,)``
        Direction of the rotor's sliding (+1: toward the lump, the leg extending; -1: back).
        Friction is ``sigma F(x_dot)``: the smooth law of that direction (a reversal is an event).
    """
    if tau is None:
        tau = mechanics.extensor_torque(theta, p, engaged=True)
    if geo is None:
        geo = mechanics.flexor_geometry(theta, p)
    r, r1 = geo.d1, geo.d2
    inertia, m, c = p.inertia, p.actuator.mass, p.actuator.damping
    q = u + sigma * p.friction.law.kinetic(x_dot, p) + c * x_dot              # Q = f_fc + F + c x_dot
    om2 = theta_dot * theta_dot
    tension = (q + m * r * tau / inertia + m * r1 * om2) / (1.0 + m * r * r / inertia)
    acc = (tau - r * tension) / inertia
    return tension, acc


class RotorModel(AbstractHybridModel):
    """Rotor inertia, damping and friction in the loop through the line constraint."""

    name = "rotor"
    state_names = ("theta", "theta_dot", "x", "x_dot")
    mode_names = ("pre", "taut_unarmed", "spring_taut", "taut_back", "slack_fwd", "slack_back", "slack_stuck",
                  "nospring_taut", "free", "post")
    public_names = ("pre", "spring_taut", "spring_taut", "spring_taut", "spring_slack", "spring_slack",
                    "spring_slack", "nospring_taut", "free", "post")
    release_mode = 1
    TAUT_UNARMED, TAUT, TAUT_BACK, FWD, BACK, STUCK = _TAUT_UNARMED, _TAUT, _TAUT_BACK, _FWD, _BACK, _STUCK
    NOSPRING_TAUT, FREE = _NOSPRING_TAUT, _FREE
    _TAUT_MODES = (_TAUT_UNARMED, _TAUT, _TAUT_BACK)
    _SLACK_MODES = (_FWD, _BACK, _STUCK)
    guard_specs = (
        Guard("spring_end", _TAUT_MODES + _SLACK_MODES, lambda t, x, u, a, p, m: guard_spring_end(x, p)),
        Guard("decelerating", (_TAUT,), lambda t, x, u, a, p, m: guard_decelerating(x, a), needs_aux=True),
        Guard("back_at_stop", _TAUT_MODES, lambda t, x, u, a, p, m: guard_back_at_stop(x, p)),
        Guard("slack", _TAUT_MODES, lambda t, x, u, a, p, m: -a.tension, needs_aux=True),           # T = 0
        Guard("retension", _SLACK_MODES, lambda t, x, u, a, p, m: -mechanics.line_gap(x[:, 0], x[:, 2], p)),
        # the sliding rotor stops: -x_dot (sliding toward the lump) or +x_dot (sliding back)
        Guard("rotor_stop", (_FWD, _BACK), lambda t, x, u, a, p, m: torch.where(m == _BACK, x[:, 3], -x[:, 3])),
        Guard("rotor_unstick", (_STUCK,), lambda t, x, u, a, p, m: u.abs() - p.friction.law.static(p),
              can_graze=False),   # |command|: convex between breakpoints, its maximum at a step's end
        Guard("armed", (_TAUT_UNARMED,), lambda t, x, u, a, p, m: guard_armed(x)),
        # before arming the leg may come to rest with the rotor (x_dot through 0)
        Guard("comes_to_rest", (_TAUT_UNARMED, _TAUT_BACK),
              lambda t, x, u, a, p, m: torch.where(m == _TAUT_BACK, x[:, 3], -x[:, 3])),
    )

    def command_limits(self, p):
        return -p.actuator.f_max, p.actuator.f_max

    def release_level(self, x, p):
        # the rotor breaks free once the holding tension exceeds command + static friction
        return hold_force(x, p) - p.friction.law.static(p)

    release_up_mode = _TAUT_BACK

    def release_up_level(self, x, p):
        # held mid-stroke (theta > theta0): a command above the holding tension plus static friction
        # drags the rotor back and the leg with it (taut_back); on the stop it only presses harder
        hold_up = hold_force(x, p) + p.friction.law.static(p)
        return torch.where(x[:, 0] > p.leg.theta0, hold_up, torch.full_like(hold_up, math.inf))

    def initial_state(self, p, batch, dtype, device):
        th0 = torch.as_tensor(p.leg.theta0, dtype=dtype, device=device).expand(batch)
        z = torch.zeros_like(th0)
        return torch.stack([th0, z, z, z], dim=1)

    def is_slack(self, mode):
        """Rows whose line is slack (rotor sliding or stuck)."""
        return (mode >= self.FWD) & (mode <= self.STUCK)

    def is_taut(self, mode):
        """Rows in the spring-driven taut state (armed or not, leg moving out or back)."""
        return (mode >= self.TAUT_UNARMED) & (mode <= self.TAUT_BACK)

    def _mode_masks(self, mode, dtype):
        """``(taut, slack, sigma_t, moving, all_taut)`` of a mode vector (cached per vector in eager mode).

        ``all_taut`` (eager only) says every row is taut (the flow then needs no selection by mode).
        The simulator replaces its mode vector at every transition, so one vector is many steps'
        flows; the cache holds the last one (keyed by identity and version: an in-place change misses;
        an inference-mode vector, which has no version, is not cached).
        """
        eager = not torch.compiler.is_compiling()
        cache = eager and not mode.is_inference()   # inference tensors keep no version counter
        if cache:
            hit = self.__dict__.get("_masks")
            if hit is not None and hit[0] is mode and hit[1] == mode._version and hit[2] == dtype:
                return hit[3]
        taut = self.is_taut(mode)
        slack = self.is_slack(mode)
        sigma_t = torch.where(mode == self.TAUT_BACK, -1.0, 1.0).to(dtype)
        out = (taut, slack, sigma_t, taut | slack, eager and bool(taut.all()), not eager or bool(slack.any()))
        if cache:
            self.__dict__["_masks"] = (mode, mode._version, dtype, out)
        return out

    def flow(self, t, x, u, p, mode):
        th, om, _, v = x.unbind(1)
        tau = mechanics.extensor_torque(th, p, engaged=True)
        geo = mechanics.flexor_geometry(th, p)
        taut, slack, sigma_t, moving, all_taut, any_slack = self._mode_masks(mode, th.dtype)
        tension, acc_t = line_tension(th, om, v, u, p, tau, geo, sigma_t)
        xacc_t = geo.d1 * acc_t + geo.d2 * om * om                               # x_ddot = r theta_ddot + r' theta_dot^2
        if all_taut:      # every row taut: no selection by mode (the same values as below)
            return torch.stack([om, acc_t, v, xacc_t], dim=1), Aux(acc_t, tension, tension)
        zero = torch.zeros_like(th)
        if any_slack:  # skip the slack flow when no row is slack (always evaluated when compiled)
            # slack: free leg, free rotor sliding in direction sigma (0: stuck)
            sigma = torch.where(mode == self.FWD, 1.0, torch.where(mode == self.BACK, -1.0, 0.0)).to(th.dtype)
            acc_s = tau / p.inertia
            f_rotor = -u - sigma * p.friction.law.kinetic(v, p) - p.actuator.damping * v
            xacc_s = torch.where(mode == self.STUCK, zero, f_rotor / p.actuator.mass)
            acc = torch.where(taut, acc_t, torch.where(slack, acc_s, zero))
            xacc = torch.where(taut, xacc_t, torch.where(slack, xacc_s, zero))
        else:
            acc = torch.where(taut, acc_t, zero)
            xacc = torch.where(taut, xacc_t, zero)
        om_dot = torch.where(moving, om, zero)
        v_dot = torch.where(moving, v, zero)
        tension = torch.where(taut, tension, zero)
        return torch.stack([om_dot, acc, v_dot, xacc], dim=1), Aux(acc, tension, tension)

    def transition(self, j, t, x, u, aux, p, mode):
        full = lambda m: torch.full_like(mode, m)  # noqa: E731
        fired = lambda name: self.fired(j, name)  # noqa: E731
        post, none = full(self.POST), full(-1)
        slack = self.is_slack(mode)
        th, om, xr, v = x.unbind(1)
        static = p.friction.law.static(p)
        slide_dir = torch.where(u < 0, full(self.FWD), full(self.BACK))         # -f_fc pushes toward +x
        # the sliding rotor stops: stick if the command cannot break it free, else reverse
        stopped = torch.where(u.abs() <= static, full(self.STUCK), slide_dir)
        # slack entry: direction of the rotor's current motion; at rest (slack at the release
        # instant) it follows the line forward: a stuck rotor would hold the line taut
        into_slack = torch.where(v < 0, full(self.BACK), full(self.FWD))
        at_stop, to_slack, retension = fired("back_at_stop"), fired("slack"), fired("retension")
        rotor_stop, unstick, armed, at_rest = fired("rotor_stop"), fired("rotor_unstick"), fired("armed"), fired("comes_to_rest")
        spring_end = fired("spring_end")
        # spring_end, decelerating, retension: launch (post)
        new_mode = post
        new_mode = torch.where(at_stop, full(self.PRE), new_mode)
        new_mode = torch.where(to_slack, into_slack, new_mode)
        new_mode = torch.where(rotor_stop, stopped, new_mode)
        new_mode = torch.where(unstick, slide_dir, new_mode)
        new_mode = torch.where(armed, full(self.TAUT), new_mode)
        # leg and rotor at rest mid-stroke: held by static friction (pre, at this theta) unless
        # the command exceeds the holding tension plus static friction: then it keeps moving back
        held = (u - hold_force(x, p)).abs() <= static
        turn = torch.where(mode == self.TAUT_BACK, full(self.TAUT_UNARMED), full(self.TAUT_BACK))
        new_mode = torch.where(at_rest, torch.where(held, full(self.PRE), turn), new_mode)
        via = torch.where(spring_end & slack, full(self.FREE), torch.where(spring_end, full(self.NOSPRING_TAUT), none))
        # resets
        r = mechanics.moment_arm(th, p)
        m, inertia = p.actuator.mass, p.inertia
        om_plus = (inertia * om + m * r * v) / (inertia + m * r * r)             # inelastic line impact
        x_imp = torch.stack([th, om_plus, xr, r * om_plus], dim=1)
        x_stopped = torch.stack([th, om, xr, torch.zeros_like(v)], dim=1)
        new_x = torch.where(to_slack[:, None], self.project(x, torch.full_like(mode, self.TAUT), p), x)
        new_x = torch.where(at_stop[:, None], stop_reset(x, p), new_x)
        new_x = torch.where(retension[:, None], x_imp, new_x)
        new_x = torch.where((rotor_stop | unstick)[:, None], x_stopped, new_x)
        x_rest = torch.stack([th, torch.zeros_like(om), xr, torch.zeros_like(v)], dim=1)
        new_x = torch.where(at_rest[:, None], x_rest, new_x)
        return new_mode, new_x, via

    def max_step(self, x, mode, p):
        """Slack rows: ``h <= 0.5 m / (c + max|F'|)``, the free rotor's time constant (explicit RK accuracy)."""
        slope = p.actuator.damping + p.friction.law.max_slope(p)
        tau_r = p.actuator.mass / torch.as_tensor(slope, dtype=x.dtype, device=x.device).clamp(min=1e-300)
        lim = (0.5 * tau_r).expand(x.shape[0])
        return torch.where(self.is_slack(mode), lim, torch.full_like(lim, math.inf))

    def project(self, x, mode, p):
        """Coordinate projection of taut rows onto the line constraint (Hairer & Wanner, VII.2).

        ``x = d(theta) - d(theta0)``, ``x_dot = r(theta) theta_dot``; the integrator's drift
        off the constraint (``O(h^4)``) is removed after every step, and the slack state starts
        exactly on the constraint (gap 0).
        """
        th, om = x[:, 0], x[:, 1]
        geo = mechanics.flexor_geometry(th, p)
        on = torch.stack([th, om, geo.length - p.flexor_rest_length, geo.d1 * om], dim=1)
        taut, *_, all_taut, _ = self._mode_masks(mode, x.dtype)
        return on if all_taut else torch.where(taut[:, None], on, x)

    def energy(self, x, u, p):
        """``I theta_dot^2/2 + m x_dot^2/2 + V_e(theta) + f_fc x`` [J] (conserved, lossless, constant command)."""
        return super().energy(x, u, p) + 0.5 * p.actuator.mass * x[:, 3] ** 2 + u * x[:, 2]
