"""The residual network and the hybrid (physics + network) rotordynamics model.

:class:`ResidualNet` maps the normalised state features ``(theta, theta_dot, x_dot, u)`` (never
time, never a trial's identity) to a bounded residual force on the rotor [N]::

    r_nn = f_scale tanh(MLP(z)) (1 - exp(-(x_dot / v_rest)^2)) exp(-(x_dot / v_gate)^2)

The gate makes the correction vanish at high rotor speed (where the physics is right) and at
rest (``x_dot = 0``): the residual is a *kinetic* correction, so the release rule, sticking and
breakaway stay those of the physics (static friction): without it a non-zero residual at rest
contradicts the release decision (which reads the clipped command alone) and the model chatters
between ``pre`` and ``spring_taut``. The last layer starts at zero, so an untrained network is
exactly the physics model.

:class:`HybridRotorModel` is the :class:`sysid.model.rotor.RotorModel` with the residual in the rotor's
force balance: ``Q = f_fc + F(x_dot) + c x_dot`` becomes ``Q = (f_fc + r_nn) + F + c x_dot``.
Because the command enters ``Q`` additively, the model calls the physics with the effective
rotor force ``u_eff = u + r_nn(x, u)`` wherever the physics reads the command *in a moving mode*
(flows, guards, resets). Consequences, all by construction:

* the batched simulator (:func:`sysid.solver.simulator.simulate`) runs it unchanged; the tension is
  computed by the same closed form, so the slack guard (``T = 0``) and the launch rule hold;
* the *command* is clipped to ``+-f_max`` before it reaches the model; the residual is an extra
  force (friction-like, not an actuator output) and is **not** clipped; it is bounded by
  ``f_scale`` instead;
* the release from ``pre`` is decided by the clipped command alone (the rotor is at rest on the
  stop; the residual acts from the release on);
* gradients reach the network's parameters through flows, located events (IFT step) and resets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from sysid.model.hybrid import Aux
from sysid.model.rotor import RotorModel

__all__ = ["HybridRotorModel", "ResidualNet"]


class ResidualNet(nn.Module):
    """Small MLP: residual rotor force [N] from the normalised state and command.

    Parameters
    ----------
    hidden : sequence of int
        Hidden layer widths (tanh activations: a smooth vector field for the RK4 stepper).
    f_scale : float
        Bound of the output [N]: ``|r_nn| < f_scale``.
    v_gate : float
        High-speed gate [m/s]: the output is multiplied by ``exp(-(x_dot / v_gate)^2)``.
    v_rest : float
        Rest gate [m/s]: and by ``1 - exp(-(x_dot / v_rest)^2)`` (zero at rest).
    theta_scale, omega_scale, v_scale, u_scale : float
        Feature scales [rad], [rad/s], [m/s], [N]; the features are ``(theta - theta_ref) /
        theta_scale``, ``theta_dot / omega_scale``, ``x_dot / v_scale``, ``u / u_scale``.
    theta_ref : float
        Angle subtracted from theta before scaling [rad] (about mid-stroke).

    Shapes: :meth:`forward` takes ``theta, theta_dot, x_dot, u`` of shape ``(batch,)`` and returns
    ``(batch,)``.
    """

    n_features = 4

    def __init__(self, hidden: Sequence[int] = (32, 32), *, f_scale: float = 3.0, v_gate: float = 1.0, v_rest: float = 0.01,
                 theta_scale: float = 1.0, omega_scale: float = 100.0, v_scale: float = 1.0, u_scale: float = 3.0,
                 theta_ref: float = 1.3):
        super().__init__()
        for name, v in (("f_scale", f_scale), ("v_gate", v_gate), ("v_rest", v_rest), ("theta_scale", theta_scale),
                        ("omega_scale", omega_scale), ("v_scale", v_scale), ("u_scale", u_scale)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ResidualNet: {name} must be a number > 0, got {v!r}")
        hidden = [int(h) for h in hidden]
        if not hidden or any(h < 1 for h in hidden):
            raise ValueError(f"ResidualNet: hidden must be a non-empty list of widths >= 1, got {hidden!r}")
        #: constructor arguments: ``ResidualNet(**net.config)`` rebuilds the architecture (plain types)
        self.config = {"hidden": hidden, "f_scale": float(f_scale), "v_gate": float(v_gate), "v_rest": float(v_rest),
                       "theta_scale": float(theta_scale), "omega_scale": float(omega_scale), "v_scale": float(v_scale),
                       "u_scale": float(u_scale), "theta_ref": float(theta_ref)}
        layers: list[nn.Module] = []
        width = self.n_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.Tanh()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, 1)
        nn.init.zeros_(self.head.weight)   # zero output at init: the hybrid model is the physics model
        nn.init.zeros_(self.head.bias)
        self.f_scale, self.v_gate, self.v_rest = float(f_scale), float(v_gate), float(v_rest)
        self.register_buffer("_shift", torch.tensor([theta_ref, 0.0, 0.0, 0.0]))
        self.register_buffer("_scale", torch.tensor([theta_scale, omega_scale, v_scale, u_scale]))

    def gate(self, x_dot: torch.Tensor) -> torch.Tensor:
        """``(1 - exp(-(x_dot / v_rest)^2)) exp(-(x_dot / v_gate)^2)``, shape of ``x_dot``."""
        return -torch.expm1(-(x_dot / self.v_rest) ** 2) * torch.exp(-(x_dot / self.v_gate) ** 2)

    def forward(self, theta: torch.Tensor, theta_dot: torch.Tensor, x_dot: torch.Tensor,
                u: torch.Tensor) -> torch.Tensor:
        z = torch.stack([theta, theta_dot, x_dot, u], dim=-1)
        z = (z - self._shift.to(z.dtype)) / self._scale.to(z.dtype)
        raw = self.head(self.body(z.to(self.head.weight.dtype))).squeeze(-1).to(theta.dtype)
        return self.f_scale * torch.tanh(raw) * self.gate(x_dot)         # r_nn = f_s tanh(MLP) gate(x_dot)


class HybridRotorModel(RotorModel):
    """:class:`~sysid.model.rotor.RotorModel` with a learned residual rotor force (module notes).

    Parameters
    ----------
    net : ResidualNet
        The correction; held by reference (its parameters stay the caller's, e.g. a
        LightningModule's). ``None`` gives the plain physics model.
    """

    name = "rotor"

    def __init__(self, net: ResidualNet | None):
        self.net = net

    def fingerprint(self) -> str:
        """Digest of the network's current weights (keeps caches of a physics model and this one apart)."""
        import hashlib

        h = hashlib.sha256(b"physics" if self.net is None else repr(self.net.config).encode())
        if self.net is not None:
            for t in self.net.state_dict().values():
                h.update(t.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()[:16]

    def residual_force(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``r_nn`` [N], ``(batch,)``, for states ``x`` ``(batch, 4)`` and clipped commands ``u``."""
        if self.net is None:
            return torch.zeros_like(x[:, 0])
        return self.net(x[:, 0], x[:, 1], x[:, 3], u)

    def _u_eff(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        u = torch.as_tensor(u, dtype=x.dtype, device=x.device).expand(x.shape[0])
        return u + self.residual_force(x, u)                                     # Q -> Q + r_nn

    def flow(self, t, x, u, p, mode):
        return super().flow(t, x, self._u_eff(x, u), p, mode)

    def guards(self, t, x, u, aux: Aux, p, mode):
        return super().guards(t, x, self._u_eff(x, u), aux, p, mode)

    def guard_value(self, j, t, x, u, p, mode):
        g = self.guard_specs[j]
        ue = self._u_eff(x, u)
        aux = RotorModel.flow(self, t, x, ue, p, mode)[1] if g.needs_aux else None
        return torch.where(self._active(j, mode), g.fn(t, x, ue, aux, p, mode), torch.full_like(x[:, 0], -1.0))

    def transition(self, j, t, x, u, aux, p, mode):
        return super().transition(j, t, x, self._u_eff(x, u), aux, p, mode)
