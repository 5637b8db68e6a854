"""The simple (ideal-actuator) hybrid model, eqs. 1-4 of the paper.

The delivered flexor force equals the command, ``f_f = max(f_fc, 0)``::

    I theta_ddot = tau_e(theta) - r(theta) f_f(t)                                  (eq. 1)

State ``x = (theta, theta_dot)`` [rad, rad/s]. Modes (docs/physics.md):

=========  =====================================  ==========================================
``pre``    leg held at ``theta0``                 leaves when ``f_f(t) < F_bal``
``spring`` eq. 1 with the spring engaged          ``theta = theta_k`` (spring done), or
                                                  ``theta_ddot <= 0`` -> launch (once armed:
                                                  internal mode ``spring_unarmed`` until
                                                  ``theta_dot`` reaches ARM_OMEGA);
                                                  back at ``theta0`` -> ``pre``
``free``   spring done, no force                  launch at entry
``post``   projectile gone                        end
=========  =====================================  ==========================================

By default the command is only clipped to ``>= 0`` (the ideal model, with ``f0 = F_bal``
above the actuator limit as in the paper); ``limit_force=True`` also clips to ``f_max``.
"""

from __future__ import annotations

import math

import torch

from sysid.model import mechanics
from sysid.model.hybrid import (Aux, AbstractHybridModel, Guard, guard_armed, guard_back_at_stop, guard_decelerating,
                     guard_spring_end, hold_force, stop_reset)

__all__ = ["SimpleModel"]

_SPRING_UNARMED, _SPRING, _FREE = 1, 2, 3  # internal mode numbers (SimpleModel.mode_names)


class SimpleModel(AbstractHybridModel):
    """Ideal actuator: the line delivers the (non-negative) command."""

    name = "simple"
    state_names = ("theta", "theta_dot")
    mode_names = ("pre", "spring_unarmed", "spring", "free", "post")
    public_names = ("pre", "spring", "spring", "free", "post")
    release_mode = 1
    SPRING_UNARMED, SPRING, FREE = _SPRING_UNARMED, _SPRING, _FREE
    guard_specs = (
        Guard("spring_end", (_SPRING_UNARMED, _SPRING), lambda t, x, u, a, p, m: guard_spring_end(x, p)),
        Guard("decelerating", (_SPRING,), lambda t, x, u, a, p, m: guard_decelerating(x, a), needs_aux=True),
        Guard("back_at_stop", (_SPRING_UNARMED, _SPRING), lambda t, x, u, a, p, m: guard_back_at_stop(x, p)),
        Guard("armed", (_SPRING_UNARMED,), lambda t, x, u, a, p, m: guard_armed(x)),
    )

    def __init__(self, limit_force: bool = False):
        self.limit_force = bool(limit_force)

    def command_limits(self, p):
        return 0.0, (p.actuator.f_max if self.limit_force else math.inf)

    def release_level(self, x, p):
        return hold_force(x, p)

    def default_f0(self, p):
        return mechanics.balance_force(p)

    def initial_state(self, p, batch, dtype, device):
        th0 = torch.as_tensor(p.leg.theta0, dtype=dtype, device=device).expand(batch)
        return torch.stack([th0, torch.zeros_like(th0)], dim=1)

    def flow(self, t, x, u, p, mode):
        th, om = x[:, 0], x[:, 1]
        spring = self.is_spring(mode)
        tau = mechanics.extensor_torque(th, p, engaged=True)
        r = mechanics.moment_arm(th, p)
        acc = (tau - r * u) / p.inertia                      # eq. 1
        acc = torch.where(spring, acc, torch.zeros_like(acc))
        om_dot = torch.where(spring, om, torch.zeros_like(om))
        f_f = torch.where(spring | (mode == self.PRE), u, torch.zeros_like(u))
        return torch.stack([om_dot, acc], dim=1), Aux(acc, f_f, f_f)

    def is_spring(self, mode):
        """Rows in the spring-driven state (armed or not)."""
        return (mode == self.SPRING) | (mode == self.SPRING_UNARMED)

    def transition(self, j, t, x, u, aux, p, mode):
        # spring_end and decelerating launch (post); spring_end passes through free
        post = torch.full_like(mode, self.POST)
        none = torch.full_like(mode, -1)
        at_stop = self.fired(j, "back_at_stop")
        new_mode = torch.where(at_stop, torch.full_like(mode, self.PRE), post)
        new_mode = torch.where(self.fired(j, "armed"), torch.full_like(mode, self.SPRING), new_mode)
        via = torch.where(self.fired(j, "spring_end"), torch.full_like(mode, self.FREE), none)
        new_x = torch.where(at_stop[:, None], stop_reset(x, p), x)
        return new_mode, new_x, via
