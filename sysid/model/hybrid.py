"""The hybrid-model interface and the launch rule shared by both models.

A hybrid model (docs/physics.md, "Hybrid states") is described by

* a set of internal modes (each mapped to a public state name: ``pre``, ``spring_taut``...),
* one smooth flow per mode, ``flow(t, x, u, p, mode) -> (x_dot, aux)``: within a mode the
  vector field is the smooth extension of that mode's law (e.g. the spring stays engaged
  past ``theta_k``), so that integration steps across a guard stay accurate;
* signed guards ``g(t, x, u, aux, p)``, one column each, that *fire* when they cross from
  ``< 0`` to ``>= 0`` while their mode is active (inactive entries are ``-1``);
* a reset map ``transition(j, ...)`` applied when guard ``j`` fires; it selects each row's
  reset by the fired guard's *name* (:meth:`AbstractHybridModel.fired`), so that the order of
  ``guard_specs`` is free.

The simulator (:mod:`sysid.solver.simulator`) integrates flows, locates guard crossings and applies
transitions; it never looks inside a model. State rows are ``(batch, n_state)`` with
``x[:, 0] = theta`` [rad] and ``x[:, 1] = theta_dot`` [rad/s] in every model.

The launch rule (shared by the models, docs/physics.md "Launch"): the projectile separates the
first time ``theta_ddot <= 0`` once the leg moves (detection armed once
``theta_dot >= ARM_OMEGA``), which includes the spring's end at ``theta_k`` (``theta_ddot``
jumps to ``<= 0``) and, in the rotordynamics model, a re-tension impact. A launch at
``theta >= theta_k - FULL_STROKE_EPS`` is a *full stroke* (the spring's end, located to
round-off); an earlier one (the leg braked mid-stroke) is a *fizzle*.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import torch

from sysid.model import mechanics
__all__ = [
    "Aux",
    "Guard",
    "AbstractHybridModel",
    "ARM_OMEGA",
    "FULL_STROKE_EPS",
    "full_stroke",
    "guard_spring_end",
    "guard_back_at_stop",
    "guard_decelerating",
    "guard_armed",
    "stop_reset",
    "hold_force",
]

ARM_OMEGA = 1e-3  # rad/s: the theta_ddot <= 0 launch test is armed once theta_dot reaches this
FULL_STROKE_EPS = 1e-9  # rad: a launch at theta >= theta_k - FULL_STROKE_EPS is a full stroke


def full_stroke(launched: Any, theta: Any, theta_k: Any) -> Any:
    """Which launches are full strokes: ``launched & (theta >= theta_k - FULL_STROKE_EPS)``, elementwise.

    ``launched`` (bool) and ``theta`` [rad] (the launch angle, NaN where none) are numpy arrays or
    torch tensors of one shape; the result is of their kind. ``theta_k`` [rad]: the spring's end.
    """
    if isinstance(theta, torch.Tensor):
        return launched & (torch.nan_to_num(theta, nan=-math.inf) >= theta_k - FULL_STROKE_EPS)
    import numpy as np

    return np.asarray(launched, dtype=bool) & (np.nan_to_num(np.asarray(theta, dtype=float), nan=-np.inf)
                                               >= theta_k - FULL_STROKE_EPS)


class Aux(NamedTuple):
    """Quantities computed with a flow, each ``(batch,)``.

    theta_ddot : leg angular acceleration [rad/s^2]
    tension    : flexor line tension on the leg side [N] (0 when slack)
    delivered  : flexor force delivered to the leg [N] (the tension; the simple model's f_f)
    """

    theta_ddot: torch.Tensor
    tension: torch.Tensor
    delivered: torch.Tensor


@dataclass(frozen=True)
class Guard:
    """A signed guard: fires when ``fn`` rises through 0 while the row is in one of ``modes``.

    ``fn(t, x, u, aux, p, mode) -> (rows,)``; ``needs_aux`` says whether it reads the flow's
    :class:`Aux` (tension, acceleration): the others are evaluated without a flow call.
    """

    name: str
    modes: tuple[int, ...]
    fn: Callable[..., torch.Tensor]
    needs_aux: bool = False
    #: whether the guard can rise through 0 and back within one step (False: its maximum over a
    #: step is at an end, e.g. a function of the command alone, which is linear or monotone between
    #: the breakpoints the steps end on); the simulator checks only these at the step's midpoint
    can_graze: bool = True


class AbstractHybridModel(ABC):
    """Interface of a hybrid catapult model, consumed by :func:`sysid.solver.simulator.simulate`.

    Class attributes
    ----------------
    name : str
        ``"simple"`` or ``"rotor"``.
    state_names : tuple of str
        Names of the continuous state components (``theta``, ``theta_dot``, ...).
    mode_names : tuple of str
        Internal modes; index 0 is ``pre``, the last is ``post``.
    public_names : tuple of str
        Public state name (docs/physics.md) of each internal mode.
    guard_specs : tuple of Guard
        One :class:`Guard` per guard column (``guard_names`` lists their names).
    release_mode : int
        Mode entered when ``pre`` releases.
    """

    name: str
    state_names: tuple[str, ...]
    mode_names: tuple[str, ...]
    public_names: tuple[str, ...]
    release_mode: int
    PRE = 0

    @property
    def POST(self) -> int:  # noqa: N802 - a mode constant
        return len(self.mode_names) - 1

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    # -- commands -------------------------------------------------------------------
    @abstractmethod
    def command_limits(self, p) -> tuple[Any, Any]:
        """Clipping range ``(lo, hi)`` [N] applied to the raw command."""

    @abstractmethod
    def release_level(self, x: torch.Tensor, p) -> Any:
        """``pre`` releases the first time the clipped command drops below this level [N].

        ``x`` is the held state (``theta0`` on the stop, or a mid-stroke hold).
        """

    #: mode entered when ``pre`` releases upward (:meth:`release_up_level`); None: never
    release_up_mode: int | None = None

    def release_up_level(self, x: torch.Tensor, p) -> Any:
        """``pre`` also releases the first time the clipped command rises above this level [N].

        Default ``inf``: a command can only press the held leg harder onto its stop. A model that
        holds the leg mid-stroke (by static friction) releases it back the other way
        (into :attr:`release_up_mode`) once the command exceeds the holding tension plus the
        static friction.
        """
        return math.inf

    def default_f0(self, p) -> Any:
        """Default initial force of a polynomial decay [N]."""
        return p.actuator.f_max

    # -- continuous part ------------------------------------------------------------
    @abstractmethod
    def initial_state(self, p, batch: int, dtype: torch.dtype, device) -> torch.Tensor:
        """State at rest in ``pre``, shape ``(batch, n_state)``."""

    @abstractmethod
    def flow(self, t: torch.Tensor, x: torch.Tensor, u: torch.Tensor, p, mode: torch.Tensor) -> tuple[torch.Tensor, Aux]:
        """Vector field of each row's mode: ``x_dot`` ``(batch, n_state)`` and :class:`Aux`."""

    # -- discrete part --------------------------------------------------------------
    guard_specs: tuple[Guard, ...]

    @property
    def guard_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.guard_specs)

    def guard_index(self, name: str) -> int:
        """Column of the guard called ``name`` in :attr:`guard_specs`."""
        index = self.__dict__.get("_guard_index")
        if index is None:
            index = {g.name: k for k, g in enumerate(self.guard_specs)}
            self.__dict__["_guard_index"] = index
        return index[name]

    def fired(self, j: torch.Tensor, name: str) -> torch.Tensor:
        """Rows of ``j`` (fired guard columns, ``(rows,)``) where the guard ``name`` fired (bool)."""
        return j == self.guard_index(name)

    def _active_table(self, device) -> torch.Tensor:
        """``(n_modes, n_guards)`` bool: which guards each mode activates (one table per device)."""
        cache = self.__dict__.setdefault("_active_tables", {})
        table = cache.get(device)
        if table is None:
            table = torch.zeros(len(self.mode_names), len(self.guard_specs), dtype=torch.bool, device=device)
            for k, g in enumerate(self.guard_specs):
                table[list(g.modes), k] = True
            cache[device] = table
        return table

    def _active(self, j: int, mode: torch.Tensor) -> torch.Tensor:
        """Rows whose mode activates guard ``j``."""
        return self._active_table(mode.device)[:, j][mode]

    def guards(self, t: torch.Tensor, x: torch.Tensor, u: torch.Tensor, aux: Aux, p, mode: torch.Tensor) -> torch.Tensor:
        """Guard values ``(batch, n_guards)``; ``-1`` where a guard is inactive."""
        shape = x[:, 0].shape
        vals = torch.stack([g.fn(t, x, u, aux, p, mode).expand(shape) for g in self.guard_specs], dim=1)
        return torch.where(self._active_table(mode.device)[mode], vals, torch.full_like(vals, -1.0))

    def stage_guards(self, t: torch.Tensor, x: torch.Tensor, u: torch.Tensor, aux: Aux, p,
                     mode: torch.Tensor) -> torch.Tensor:
        """Guards that :attr:`Guard.can_graze` at an integrator stage whose :class:`Aux` is known, ``(batch, n_guards)``.

        ``-1`` where a guard is inactive or cannot graze. The stage's flow already computed
        ``aux``, so no flow (nor, in a model with a learned force, network) is evaluated here.
        """
        shape = x[:, 0].shape
        neg = torch.full(shape, -1.0, dtype=x.dtype, device=x.device)
        act = self._active_table(mode.device)[mode]
        # eager: skip the guards no row's mode activates (e.g. the slack guards while all are taut)
        used = [True] * act.shape[1] if torch.compiler.is_compiling() else act.any(dim=0).tolist()
        vals = torch.stack([g.fn(t, x, u, aux, p, mode).expand(shape) if g.can_graze and on else neg
                            for g, on in zip(self.guard_specs, used)], dim=1)
        return torch.where(act, vals, torch.full_like(vals, -1.0))

    def guard_value(self, j: int, t: torch.Tensor, x: torch.Tensor, u: torch.Tensor, p, mode: torch.Tensor) -> torch.Tensor:
        """Guard ``j`` alone (``-1`` where inactive), with a flow call only if it needs :class:`Aux`."""
        g = self.guard_specs[j]
        aux = self.flow(t, x, u, p, mode)[1] if g.needs_aux else None
        return torch.where(self._active(j, mode), g.fn(t, x, u, aux, p, mode), torch.full_like(x[:, 0], -1.0))

    @abstractmethod
    def transition(self, j: torch.Tensor, t: torch.Tensor, x: torch.Tensor, u: torch.Tensor, aux: Aux, p,
                   mode: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reset for guard ``j`` (``(rows,)``): returns ``(new_mode, new_x, via_mode)``.

        Implementations select a row's reset by the guard's name (``self.fired(j, "slack")``).

        ``via_mode`` is a mode passed through at the same instant (``-1`` if none), e.g.
        ``nospring_taut`` on the way from ``spring_taut`` to ``post``.
        """

    def max_step(self, x: torch.Tensor, mode: torch.Tensor, p) -> torch.Tensor | float:
        """Largest stable/accurate step [s] for each row's mode (default: no limit)."""
        return math.inf

    def project(self, x: torch.Tensor, mode: torch.Tensor, p) -> torch.Tensor:
        """Project states onto their mode's constraint manifold after a step (default: none)."""
        return x

    def energy(self, x: torch.Tensor, u: torch.Tensor, p) -> torch.Tensor:
        """Mechanical energy ``I theta_dot^2 / 2 + V_e(theta) + ...`` [J] (for invariants)."""
        th, om = x[:, 0], x[:, 1]
        return 0.5 * p.inertia * om * om + mechanics.extensor_potential(th, p)


def guard_spring_end(x: torch.Tensor, p) -> torch.Tensor:
    """Spring reaches its preload length: ``theta - theta_k`` (fires upward)."""
    return x[:, 0] - p.extensor.theta_k


def guard_back_at_stop(x: torch.Tensor, p) -> torch.Tensor:
    """Leg pulled back onto the hard stop: ``theta0 - theta`` (fires upward)."""
    return p.leg.theta0 - x[:, 0]


def guard_decelerating(x: torch.Tensor, aux: Aux) -> torch.Tensor:
    """Launch test ``theta_ddot <= 0`` as ``-theta_ddot`` (active in armed modes only)."""
    return -aux.theta_ddot


def guard_armed(x: torch.Tensor) -> torch.Tensor:
    """Arming of the launch test: ``theta_dot - ARM_OMEGA`` (fires upward; a located event)."""
    return x[:, 1] - ARM_OMEGA


def hold_force(x: torch.Tensor, p) -> torch.Tensor:
    """Line tension that holds the leg at rest at ``theta``: ``tau_e(theta) / r(theta)`` [N] (F_bal at theta0)."""
    th = x[:, 0]
    return mechanics.extensor_torque(th, p) / mechanics.moment_arm(th, p)


def stop_reset(x: torch.Tensor, p) -> torch.Tensor:
    """Inelastic stop at ``theta0``: the leg (and rotor, taut line) come to rest at the start pose."""
    th0 = torch.as_tensor(p.leg.theta0, dtype=x.dtype, device=x.device).expand(x.shape[0])
    return torch.cat([th0[:, None], torch.zeros_like(x[:, 1:])], dim=1)
