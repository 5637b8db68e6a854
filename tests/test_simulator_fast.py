"""The simulator's fast paths give what the general paths give.

Each shortcut of the eager loop is checked against the computation it replaces: float parameters
against 0-d tensors, the per-mode guard plan against :meth:`AbstractHybridModel.guards`, the rotor
flow without mode selection (every row taut) against the same rows in a mixed batch, the cached
mode masks against an in-place change of the mode vector, and the joint search of several guard
columns against each column searched alone.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from sysid import Knots, RotorModel, load_params
from sysid.solver.events import locate
from sysid.solver.simulator import _Ctx, simulate
from sysid.solver.stepping import ModePlan

P = load_params()


def _knots(B=12, seed=5):
    g = torch.Generator().manual_seed(seed)
    k = torch.rand(B, 41, generator=g, dtype=torch.float64) * 6 - 3
    k[:, :5] = 3.0
    return Knots(k)


def _tensor_params(p):
    """``p`` with every float field a 0-d float64 tensor (what the compiled step gets)."""
    groups = {}
    for group in dataclasses.fields(p):
        grp = getattr(p, group.name)
        kw = {f.name: (torch.tensor(float(getattr(grp, f.name)), dtype=torch.float64)
                       if isinstance(getattr(grp, f.name), float) else getattr(grp, f.name))
              for f in dataclasses.fields(grp)}
        groups[group.name] = type(grp)(**kw)
    return type(p)(**groups)


def test_float_parameters_give_the_results_of_tensor_parameters():
    prof = _knots()
    a = simulate(RotorModel(), P, prof)
    b = simulate(RotorModel(), _tensor_params(P), prof)
    assert torch.allclose(a.omega_launch, b.omega_launch, atol=1e-12, rtol=0, equal_nan=True)
    assert torch.allclose(a.t_launch, b.t_launch, atol=1e-14, rtol=0, equal_nan=True)
    assert torch.equal(a.mode_log, b.mode_log)


def _mixed_state(B=9):
    """Rows in every moving rotor mode (taut, slack, stuck...), mid-stroke, with some rotor speed."""
    g = torch.Generator().manual_seed(3)
    m = RotorModel()
    modes = torch.tensor([m.TAUT_UNARMED, m.TAUT, m.TAUT_BACK, m.FWD, m.BACK, m.STUCK, m.TAUT, m.FWD, m.TAUT])[:B]
    th = P.leg.theta0 + 0.4 * torch.rand(B, generator=g, dtype=torch.float64)
    om = 50 * torch.rand(B, generator=g, dtype=torch.float64)
    xr = 1e-3 * torch.rand(B, generator=g, dtype=torch.float64)
    v = torch.rand(B, generator=g, dtype=torch.float64) - 0.5
    u = 3 * torch.rand(B, generator=g, dtype=torch.float64) - 1.5
    return m, torch.stack([th, om, xr, v], dim=1), u, modes


def test_the_mode_plan_gives_the_models_guards():
    m, x, u, mode = _mixed_state()
    t = torch.full((x.shape[0],), 0.02, dtype=torch.float64)
    _, aux = m.flow(t, x, u, P, mode)
    plan = ModePlan(m, mode, x, P)
    assert torch.equal(plan.guards(t, x, u, aux, P, mode), m.guards(t, x, u, aux, P, mode))
    assert torch.equal(plan.guards(t, x, u, aux, P, mode, stage=True), m.stage_guards(t, x, u, aux, P, mode))
    # the step limit is the model's (slack rows only) and which rows move follows the modes
    assert torch.equal(plan.h_max, m.max_step(x, mode, P))
    assert bool(plan.moving.all())
    # a taut-only plan leaves out the slack guards and has no step limit
    taut = torch.full_like(mode, m.TAUT)
    plan_t = ModePlan(m, taut, x, P)
    assert plan_t.h_max is None
    assert m.guard_index("retension") not in plan_t.cols
    assert torch.equal(plan_t.guards(t, x, u, aux, P, taut), m.guards(t, x, u, aux, P, taut))


def test_the_all_taut_flow_equals_the_mixed_flow():
    m, x, u, mode = _mixed_state()
    t = torch.zeros(x.shape[0], dtype=torch.float64)
    f_mixed, aux_mixed = RotorModel().flow(t, x, u, P, mode)
    taut = m.is_taut(mode)
    idx = taut.nonzero().squeeze(1)
    f_taut, aux_taut = RotorModel().flow(t[idx], x[idx], u[idx], P, mode[idx])   # every row taut
    assert torch.equal(f_taut, f_mixed[idx])
    assert torch.equal(aux_taut.tension, aux_mixed.tension[idx])
    assert torch.equal(aux_taut.theta_ddot, aux_mixed.theta_ddot[idx])


def test_the_cached_mode_masks_follow_an_in_place_change_of_the_modes():
    m, x, u, mode = _mixed_state()
    t = torch.zeros(x.shape[0], dtype=torch.float64)
    mode = mode.clone()
    m.flow(t, x, u, P, mode)                    # fills the cache for this vector
    mode[:] = m.STUCK                           # same tensor, new content
    got, _ = m.flow(t, x, u, P, mode)
    want, _ = RotorModel().flow(t, x, u, P, mode.clone())
    assert torch.equal(got, want)
    assert float(got[:, 3].abs().max()) == 0.0  # a stuck rotor does not accelerate


def test_several_guard_columns_are_located_as_each_column_alone():
    """Rows of one step crossing different guards (and one row crossing two): the joint search
    returns, per row, the earliest of the roots that each column's own search finds."""
    m = RotorModel()
    B = 3
    mode = torch.full((B,), m.TAUT_UNARMED)
    theta_k = P.extensor.theta_k
    # leg near the spring's end and theta_dot near the arming level, both rising through the step
    x0 = torch.tensor([[theta_k - 2e-3, 0.0, 0.0, 0.0]] * B, dtype=torch.float64)
    x1 = torch.tensor([[theta_k + 1e-3, 2e-3, 0.0, 0.0]] * B, dtype=torch.float64)
    x0[1, 0], x1[1, 0] = theta_k - 3e-3, theta_k - 1e-3     # row 1: only armed crosses
    x0[2, 1], x1[2, 1] = 0.0, 5e-4                          # row 2: only spring_end crosses
    f0 = (x1 - x0) / 1e-3
    f1 = f0.clone()
    t = torch.zeros(B, dtype=torch.float64)
    h = torch.full((B,), 1e-3, dtype=torch.float64)
    prof = Knots(torch.full((B, 3), -1.0, dtype=torch.float64))
    ctx = _Ctx(m, P, prof, t)
    u = ctx.command(t)
    g0 = m.guards(t, x0, u, m.flow(t, x0, u, P, mode)[1], P, mode)
    g1 = m.guards(t + h, x1, u, m.flow(t + h, x1, u, P, mode)[1], P, mode)
    crossed = (g0 < 0) & (g1 >= 0)
    j_end, j_arm = m.guard_index("spring_end"), m.guard_index("armed")
    assert crossed[0, j_end] and crossed[0, j_arm] and crossed[1, j_arm] and crossed[2, j_end]
    assert not crossed[1, j_end] and not crossed[2, j_arm]
    rows = torch.arange(B)
    ones = torch.ones_like(g1)
    with torch.no_grad():
        s, j, _, _ = locate(ctx, rows, t, h, x0, f0, x1, f1, mode, g0, g1, ones, crossed)
        alone = {}
        for col in (j_end, j_arm):
            only = torch.zeros_like(crossed)
            only[:, col] = crossed[:, col]
            r = only.any(dim=1).nonzero().squeeze(1)
            s_c, _, _, _ = locate(ctx, r, t, h, x0, f0, x1, f1, mode, g0, g1, ones, only)
            alone[col] = dict(zip(r.tolist(), s_c.tolist()))
    want = [min(alone[c][i] for c in (j_end, j_arm) if i in alone[c]) for i in range(B)]
    assert s.tolist() == pytest.approx(want, abs=1e-9)
    cols = [min((c for c in (j_end, j_arm) if i in alone[c]), key=lambda c: alone[c][i]) for i in range(B)]
    assert j.tolist() == cols


def test_inference_mode_gives_the_same_launches():
    """Under ``torch.inference_mode`` (tensors without version counters) nothing is cached, same results."""
    prof = _knots(B=4, seed=6)
    a = simulate(RotorModel(), P, prof)
    with torch.inference_mode():
        b = simulate(RotorModel(), P, prof)
    assert torch.equal(a.omega_launch, b.omega_launch)
    assert torch.equal(a.mode_log, b.mode_log)
