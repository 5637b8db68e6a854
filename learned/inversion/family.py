"""The switch family's outcome table and the supervised warm start of a ``"switch"`` inverse network.

The switch family (:func:`learned.inversion.network.switch_knots`) holds ``hi`` until the switch
time ``s``, drops to ``lo`` over one knot interval and returns towards ``hi`` at an initial rate set
by ``a in [-1, 1]``.
Its launch outcome is nearly a separable function of its two parameters:

* before the command crosses the release level the leg is held at ``theta0`` (state ``pre``:
  nothing moves), so delaying the switch by ``d`` delays the launch by ``d`` and leaves the
  launch rate as it is: ``t(s, a) = s + T(a)``, ``omega(s, a) = W(a)`` (exactly, for ``s >= 0``);
* ``W`` falls monotonically from the fastest launch (``a <= -0.85``: ``lo`` held, 98.97 rad/s
  with ``configs/catapult.yaml``) to the slowest full stroke with a fast stroke (``a = 1``: the
  return starts at 1200 N/s, 79.90 rad/s), while the stroke time ``T`` grows from 44.4 to 60.7 ms.

So ``(s, a) -> (omega, t)`` is a smooth bijection onto the full-stroke reachable set above the
line ``t = T(W^-1(omega))`` (from 0.06 s on: all of it but the last ~0.1 rad/s above the 79.8 rad/s
floor), and its inverse is a smooth map a small network fits to a fraction of a rad/s and a
fraction of a millisecond. The shooting solver's own solutions are step-like in the target
(:mod:`learned.inversion.data`): they are the solver's seeds refined, and neighbouring targets land
on different seeds.

:func:`family_table` simulates a ``(n_s, n_a)`` grid of the family in one batched call (no
gradients; ~1 s for 33 x 161 rows); :meth:`FamilyTable.surrogate` interpolates its outcomes
bilinearly (differentiable in ``s`` and ``a``); :func:`fit_switch_net` fits the network's
``(s, a)`` by full-batch L-BFGS so that the surrogate's outcome matches the targets: the loss is the
outcome error in units of 0.1 rad/s and 0.1 ms, over the table's own full-stroke outcomes inside
the target box (every one of them reachable, by construction).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional, Sequence

import torch
import torch.nn.functional as F

from sysid.model.hybrid import AbstractHybridModel, full_stroke
from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.solver.simulator import simulate

from learned.inversion.network import InverseNet, switch_knots

__all__ = ["FamilyTable", "family_table", "fit_switch_net", "FIT_OMEGA_UNIT", "FIT_T_UNIT"]

FIT_OMEGA_UNIT = 0.1     # rad/s: unit of the warm start's launch-rate error
FIT_T_UNIT = 1e-4        # s: unit of its launch-time error


@dataclass
class FamilyTable:
    """Simulated outcomes of the switch family on a grid (arrays over the ``(n_s, n_a)`` grid).

    ``s`` ``(n_s,)`` switch times [s] and ``a`` ``(n_a,)`` ramp parameters (evenly spaced); ``omega``
    [rad/s], ``t`` [s] and ``full`` (launched at full stroke) ``(n_s, n_a)``; ``wall_time_s`` of
    the simulation.
    """

    s: torch.Tensor
    a: torch.Tensor
    omega: torch.Tensor
    t: torch.Tensor
    full: torch.Tensor
    wall_time_s: float

    def pairs(self, box: Sequence[float]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Full-stroke outcomes inside ``box``: ``(targets (M, 2) = (omega, t), s (M,), a (M,))``, exact and reachable."""
        w_lo, w_hi, t_lo, t_hi = (float(v) for v in box)
        m = self.full & (self.omega >= w_lo) & (self.omega <= w_hi) & (self.t >= t_lo) & (self.t <= t_hi)
        ss, aa = torch.meshgrid(self.s, self.a, indexing="ij")
        return torch.stack([self.omega[m], self.t[m]], dim=-1), ss[m], aa[m]

    def targets(self, box: Sequence[float]) -> torch.Tensor:
        """``(M, 2)`` full-stroke outcomes ``(omega, t)`` inside ``box`` (:meth:`pairs`)."""
        return self.pairs(box)[0]

    def surrogate(self, s: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bilinear interpolation of ``(omega [rad/s], t [s])``, each ``(B,)``, at ``(s, a)`` ``(B,)`` (clamped to the grid)."""
        s_lo, s_hi = float(self.s[0]), float(self.s[-1])
        a_lo, a_hi = float(self.a[0]), float(self.a[-1])
        img = torch.stack([self.omega, self.t * 1e3], dim=0)[None].to(device=s.device, dtype=s.dtype)        # (1, 2, n_s, n_a); t in ms
        gx = 2.0 * (a - a_lo) / (a_hi - a_lo) - 1.0
        gy = 2.0 * (s - s_lo) / (s_hi - s_lo) - 1.0
        g = torch.stack([gx, gy], dim=-1)[None, :, None, :]                          # (1, B, 1, 2)
        o = F.grid_sample(img, g, mode="bilinear", padding_mode="border", align_corners=True)[0, :, :, 0]
        return o[0], o[1] * 1e-3


def family_table(model: AbstractHybridModel, params: CatapultParams, box: Sequence[float], n_knots: int,
                 knot_dt: float, lo: float, hi: float, grid: Sequence[int] = (33, 161), *,
                 dt: float = 1e-3, t_end: float = 0.4) -> FamilyTable:
    """Simulate the switch family on ``grid = (n_s, n_a)`` points, in one batch.

    Switch times run from 0 (a drop before the command start fizzles) to ``t_hi - 0.035 s``, past
    the last switch any target in ``box`` needs (strokes take at least ~44 ms); ``a`` over ``[-1, 1]``.
    """
    n_s, n_a = (int(v) for v in grid)
    if n_s < 2 or n_a < 2:
        raise ValueError(f"family_table: grid must be two ints >= 2, got {list(grid)!r}")
    _, _, t_lo, t_hi = (float(v) for v in box)
    S = torch.linspace(0.0, max(t_hi - 0.035, knot_dt), n_s, dtype=torch.float64)
    A = torch.linspace(-1.0, 1.0, n_a, dtype=torch.float64)
    ss, aa = torch.meshgrid(S, A, indexing="ij")
    knots = switch_knots(ss.reshape(-1), aa.reshape(-1), n_knots, knot_dt, lo, hi)
    t0 = time.perf_counter()
    with torch.no_grad():
        r = simulate(model, params.as_tensors(dtype=torch.float64), Knots(knots, knot_dt), dt=dt, t_end=t_end,
                     throw=False)
    wall = time.perf_counter() - t0
    theta_k = float(params.extensor.theta_k)
    full = full_stroke(r.launched, r.theta_launch, theta_k)
    omega = torch.nan_to_num(r.omega_launch, nan=0.0).reshape(n_s, n_a)
    t = torch.nan_to_num(r.t_launch, nan=t_end).reshape(n_s, n_a)
    return FamilyTable(S, A, omega, t, full.reshape(n_s, n_a), wall)


def fit_switch_net(net: InverseNet, table: FamilyTable, targets: torch.Tensor, iterations: int = 500,
                   weights: Optional[torch.Tensor] = None) -> dict[str, float]:
    """Fit ``net`` (``"switch"``) so that ``table.surrogate(net(targets))`` hits ``targets`` ``(M, 2)``.

    Full-batch L-BFGS (strong Wolfe line search, ``iterations`` at most) on
    ``mean[((omega - omega*) / 0.1 rad/s)^2 + ((t - t*) / 0.1 ms)^2]`` (optionally weighted per row).
    Returns the final loss and the surrogate's median errors [rad/s, ms].
    """
    x = targets.to(torch.float64)
    w = torch.ones(len(x), dtype=torch.float64) if weights is None else weights.to(torch.float64)
    opt = torch.optim.LBFGS(net.parameters(), lr=1.0, max_iter=max(int(iterations), 1), history_size=50,
                            line_search_fn="strong_wolfe", tolerance_grad=1e-12, tolerance_change=1e-15)

    def loss_fn() -> torch.Tensor:
        s, a = net.switch_params(x)
        om, t = table.surrogate(s, a)
        e = ((om - x[:, 0]) / FIT_OMEGA_UNIT) ** 2 + ((t - x[:, 1]) / FIT_T_UNIT) ** 2
        return (w * e).sum() / w.sum()

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    with torch.no_grad():
        s, a = net.switch_params(x)
        om, t = table.surrogate(s, a)
        return {"family_loss": float(loss_fn()), "family_median_abs_domega_rad_s": float((om - x[:, 0]).abs().median()),
                "family_median_abs_dt_ms": float(1e3 * (t - x[:, 1]).abs().median())}
