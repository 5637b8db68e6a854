"""Force-knot vectors: their grid, their box, and their launch outcome with exact Jacobians.

A force profile for the controllers is ``K`` knots every ``knot_dt`` (linearly interpolated and
held after the last one: :class:`sysid.model.profiles.Knots`). :func:`evaluate_knots` simulates a
batch of them with the differentiable simulator (:func:`sysid.solver.simulator.simulate`) and,
on request, returns the exact gradients of the launch rate and time with respect to every knot
(event times included, by the implicit function theorem).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch

from sysid._errors import InputError
from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END, simulate

__all__ = ["Evaluation", "evaluate_knots", "knot_bounds", "n_knots_for"]


def n_knots_for(horizon: float, knot_dt: float) -> int:
    """Number of knots ``K = horizon / knot_dt + 1`` (``horizon`` must be a multiple of ``knot_dt``)."""
    if not (math.isfinite(knot_dt) and knot_dt > 0):
        raise InputError(f"shooting: knot_dt must be a positive number [s], got {knot_dt!r}")
    if not (math.isfinite(horizon) and horizon >= 0):
        raise InputError(f"shooting: horizon must be a non-negative number [s], got {horizon!r}")
    q = horizon / knot_dt
    k = int(round(q))
    if abs(q - k) > 1e-6 * max(1.0, q):
        raise InputError(f"shooting: the horizon {horizon:g} s must be a multiple of the knot interval {knot_dt:g} s")
    return k + 1


def knot_bounds(model: AbstractHybridModel, params: CatapultParams) -> tuple[float, float]:
    """Box ``(lo, hi)`` [N] of the knots: the model's clipping range intersected with ``[-f_max, f_max]``."""
    lo, hi = (float(torch.as_tensor(v).detach().reshape(-1)[0]) for v in model.command_limits(params))
    f_max = float(params.actuator.f_max)
    return max(lo, -f_max), min(hi, f_max)


@dataclass
class Evaluation:
    """Launch outcome of a batch of knot vectors (tensors of shape ``(B,)`` unless noted).

    ``omega`` [rad/s], ``t`` [s], ``theta`` [rad] (NaN where not launched), ``launched`` (bool),
    ``peak_tension``/``min_tension`` [N]; ``J_omega``, ``J_t`` ``(B, K)``: exact gradients
    ``d omega / du`` [rad/s/N] and ``d t / du`` [s/N] (``None`` unless requested; zero rows
    where not launched).
    """

    omega: torch.Tensor
    t: torch.Tensor
    theta: torch.Tensor
    launched: torch.Tensor
    peak_tension: torch.Tensor
    min_tension: torch.Tensor
    J_omega: Optional[torch.Tensor] = None
    J_t: Optional[torch.Tensor] = None


def evaluate_knots(model: AbstractHybridModel, params: CatapultParams, knots: torch.Tensor, knot_dt: float, *,
                   jacobian: bool = False, dt: float = DEFAULT_DT, t_end: float = DEFAULT_T_END) -> Evaluation:
    """Simulate ``B`` knot vectors in one batch; optionally the exact Jacobians of launch rate and time.

    Parameters
    ----------
    model, params
        Hybrid model and parameter set.
    knots : torch.Tensor, shape ``(B, K)``
        Knot values [N] (float64).
    knot_dt
        Knot interval [s].
    jacobian
        Also return ``J_omega`` and ``J_t``: the batch is simulated twice over (``2B`` rows) with
        the graph and one backward pass of ``sum(omega[:B]) + sum(t[B:])`` gives both (rows are
        independent, so the gradient of a row sum is every row's gradient).
    dt, t_end
        Simulator step and horizon [s].

    Returns
    -------
    Evaluation
    """
    knots = knots.detach().to(torch.float64)
    if not jacobian:
        with torch.no_grad():
            r = simulate(model, params, Knots(knots, knot_dt), dt=dt, t_end=t_end, throw=False)
        return Evaluation(r.omega_launch, r.t_launch, r.theta_launch, r.launched, r.peak_tension, r.min_tension)
    # Each knot vector is simulated twice in one batch (two leaves): one backward pass of
    # sum(omega of copy 1) + sum(t of copy 2) gives both Jacobians (rows are independent). This is
    # cheaper than two backward passes over one copy (the simulator's cost is per step, not per row).
    B = knots.shape[0]
    v_om = knots.clone().requires_grad_(True)
    v_t = knots.clone().requires_grad_(True)
    r = simulate(model, params, Knots(torch.cat([v_om, v_t]), knot_dt), dt=dt, t_end=t_end, throw=False)
    ok = r.launched[:B] & r.launched[B:]
    zero = torch.zeros((), dtype=knots.dtype)
    total = torch.where(ok, r.omega_launch[:B], zero).sum() + torch.where(ok, r.t_launch[B:], zero).sum()
    grads = [None, None]
    if total.requires_grad:
        grads = list(torch.autograd.grad(total, [v_om, v_t], allow_unused=True))
    jac = [torch.zeros_like(knots) if g is None else torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
           for g in grads]
    d = lambda x: x[:B].detach()  # noqa: E731
    return Evaluation(d(r.omega_launch), d(r.t_launch), d(r.theta_launch), ok, d(r.peak_tension),
                      d(r.min_tension), jac[0], jac[1])
