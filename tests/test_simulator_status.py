"""Failed rows, per-row status, pre-jump dense points, grazing crossings, mid-stroke holds.

* a row that goes non-finite is frozen and re-run out of the graph: the other rows' gradients are
  those they have alone (no ``0 * NaN``);
* every row has a status (launched / not_launched / failed with a reason), in ``summary`` and the
  ``python -m sysid.simulate`` JSON; with ``throw=False`` the step and event limits fail rows
  instead of raising;
* a transition is two dense points at one time (pre-jump, then reset), so the dense rate before a
  re-tension launch is the launch rate, for the samplers too;
* a guard that rises through zero and back within one step is caught (against a fine step);
* a leg held mid-stroke by static friction is pulled back by a command above ``F_hold + static``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from sysid import Knots, PolyDecay, RotorModel, SimulationError, load_params
from sysid.model import mechanics as M
from sysid.model.profiles import Constant
from sysid.solver.dense import DenseRows, sample_trajectory
from sysid.solver.simulator import simulate

P = load_params()
F64 = torch.float64


def _launch_rate_grad(arm_inertia):
    """d omega_launch[0] / d actuator.damping with ``leg.arm_inertia`` per row (shared damping)."""
    c = torch.tensor(P.actuator.damping, dtype=F64, requires_grad=True)
    B = len(arm_inertia)
    q = P.replace(**{"actuator.damping": c, "leg.arm_inertia": torch.tensor(arm_inertia, dtype=F64)})
    r = simulate(RotorModel(), q, PolyDecay(3.0, torch.full((B,), 0.1, dtype=F64), 2.0), throw=False, dense=True)
    g, = torch.autograd.grad(r.omega_launch[0], c)
    return r, float(g)


def test_a_failed_row_does_not_poison_the_shared_gradient():
    """Row 1 has zero inertia (arm inertia = -m_p r_p^2): it fails, row 0's gradient is its own."""
    degenerate = -P.leg.projectile_mass * P.leg.projectile_radius ** 2
    r2, g2 = _launch_rate_grad([P.leg.arm_inertia, degenerate])
    r1, g1 = _launch_rate_grad([P.leg.arm_inertia])
    assert math.isfinite(g2) and g1 < 0
    assert g2 == pytest.approx(g1, rel=1e-9)
    assert float(r2.omega_launch[0].detach()) == pytest.approx(float(r1.omega_launch[0].detach()), rel=1e-12)
    assert r2.status == ("launched", "failed")
    assert r2.failure[0] is None and r2.failure[1].startswith("non-finite state at t=")
    # the failed row is frozen at its last finite state: nothing non-finite in the dense output
    tr = r2.trajectory
    assert bool(torch.isfinite(tr.x).all()) and bool(tr.failed[1]) and not bool(tr.failed[0])
    with pytest.raises(SimulationError, match="non-finite state"):
        simulate(RotorModel(), P.replace(**{"leg.arm_inertia": torch.tensor([P.leg.arm_inertia, degenerate],
                                                                             dtype=F64)}),
                 PolyDecay(3.0, torch.full((2,), 0.1, dtype=F64), 2.0))


def test_status_in_summary_and_the_failed_rows_dense_points_end():
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "leg.arm_inertia": 3e-4})                       # slack lines
    # armed, slack, spring end (3 transitions); never released; armed, slack, rotor stops, re-tension (4)
    k = [[3.0] * 8 + [0.0] * 33, [3.0] * 41, [3.0] * 7 + [-3.0] * 2 + [0.0] * 32]
    r = simulate(RotorModel(), q, Knots(k), dense=True, throw=False, max_events=3, t_end=0.2)
    assert r.status == ("launched", "not_launched", "failed")
    s = [r.summary(i) for i in range(3)]
    assert [x["status"] for x in s] == ["launched", "not_launched", "failed"]
    assert s[0]["failure"] is None and s[1]["failure"] is None and s[1]["launched"] is False
    assert s[2]["failure"] == "more than 3 hybrid transitions (chattering?)" and s[2]["launched"] is False
    assert s[2]["omega_launch_rad_s"] is None
    json.dumps(s, allow_nan=False)
    tr = r.trajectory
    last = int(tr.valid[2].nonzero().max())
    assert not bool(tr.valid[2, last + 1:].any())          # nothing after the failure is a point
    t_fail = float(tr.t[2, last])
    assert bool((tr.t[2, last:] == t_fail).all())          # frozen: time and state stop changing
    assert bool((tr.x[2, last:] == tr.x[2, last]).all())
    # the samplers do not invent a motion after a failure
    th, om = sample_trajectory(tr, torch.tensor([[t_fail + 0.01]] * 3, dtype=F64), float(P.leg.theta0))
    assert math.isnan(float(th[2, 0])) and math.isnan(float(om[2, 0])) and math.isfinite(float(th[0, 0]))


def test_step_limit_fails_the_row_with_throw_false():
    """A tiny rotor mass makes the slack rows' stable step tiny: the step limit is reached."""
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "leg.arm_inertia": 3e-4, "actuator.mass": 1e-6})
    prof = Knots([[3.0] * 7 + [-3.0] * 2 + [0.0] * 32])
    r = simulate(RotorModel(), q, prof, t_end=0.06, max_events=4, throw=False)
    assert r.status == ("failed",) and r.failure[0].startswith("step limit ")
    with pytest.raises(SimulationError, match="step limit"):
        simulate(RotorModel(), q, prof, t_end=0.06, max_events=4)


def test_cli_json_reports_the_status(capsys):
    from sysid.simulate import main

    assert main(["--model", "rotor", "--poly", "0.1", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "launched" and out["failure"] is None
    assert main(["--model", "rotor", "--knots", "3,3,3"]) == 0          # held throughout
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "not_launched" and out["launched"] is False


def test_dense_keeps_the_state_before_a_retension_launch():
    """Slack line, constant -2.5 N: the launch is a re-tension impact (theta_dot drops at the reset)."""
    q = P.replace(**{"actuator.mass": 0.003, "actuator.damping": 0.5, "actuator.f_max": 6.0})
    r = simulate(RotorModel(), q, Constant(-2.5), dense=True)
    w = float(r.omega_launch[0])
    t_l = float(r.t_launch[0])
    assert w == pytest.approx(17.957, abs=1e-3)
    row = r.trajectory.row(0)
    at = np.nonzero(row["t"] == t_l)[0]
    assert at.size == 2 and at[1] == row["t"].size - 1             # pre-jump point, then the reset
    assert row["state"][at[0]] == "spring_slack" and row["state"][at[1]] == "post"
    assert row["theta_dot"][at[0]] == pytest.approx(w, rel=1e-14, abs=0)
    assert row["theta_dot"][at[1]] < w - 0.1                        # the impact's reset state
    # the samplers: the rate up to and after the launch is the launch rate
    rows = DenseRows(r, float(P.leg.theta0))
    assert rows.rows[0][0][-1] == t_l and rows.rows[0][2][-1] == pytest.approx(w, rel=1e-14)
    assert rows.eval_rate(0, np.array([t_l + 1e-3]))[0] == pytest.approx(w, rel=1e-14)
    tq = torch.tensor([[t_l - 1e-12, t_l + 1e-3]], dtype=F64)
    _, om = sample_trajectory(r.trajectory, tq, float(P.leg.theta0))
    assert float(om[0, 0]) == pytest.approx(w, rel=1e-9) and float(om[0, 1]) == pytest.approx(w, rel=1e-14)


def _grazing_profile():
    """Release, then re-grip within the next knot interval: theta_dot peaks at ~1.4 ARM_OMEGA inside it."""
    q = P.replace(**{"actuator.f_max": 10.0, "friction.static": P.friction.coulomb})
    lv = float(M.balance_force(P)) - P.friction.coulomb
    d = 2e-3
    return q, Knots([[lv + d, lv - d, lv + d] + [10.0] * 3 + [0.0] * 30])


def test_a_guard_that_crosses_and_recrosses_within_one_step_is_caught():
    """theta_dot rises through the arming level and back inside a 5 ms step: armed, then a fizzle launch."""
    q, prof = _grazing_profile()
    fine = simulate(RotorModel(), q, prof, dt=1e-5, t_end=0.05)
    coarse = simulate(RotorModel(), q, prof, dt=5e-3, t_end=0.05, dense=True)
    assert [m for m, _ in fine.modes(0)] == ["pre", "spring_taut", "post"]
    assert [m for m, _ in coarse.modes(0)] == ["pre", "spring_taut", "post"]
    tr = coarse.trajectory
    v = tr.valid[0]
    # the 5 ms step from the 5 ms knot ended below the arming level at both ends
    ends = tr.t[0][v]
    assert float(ends[ends > 0.0025].min()) == pytest.approx(0.005) and float(tr.x[0][v][:, 1].max()) < 2e-3
    assert float(coarse.t_launch[0]) == pytest.approx(float(fine.t_launch[0]), abs=1e-6)
    assert float(coarse.omega_launch[0]) == pytest.approx(float(fine.omega_launch[0]), rel=2e-3)


def test_a_leg_held_mid_stroke_is_pulled_back_by_a_rising_command():
    """Held at rest by static friction, then the command exceeds F_hold + static: taut_back to the stop."""
    R = RotorModel
    q = P.replace(**{"actuator.f_max": 10.0, "friction.static": P.friction.coulomb})
    lv = float(M.balance_force(P)) - P.friction.coulomb
    r = simulate(R(), q, Knots([[lv + 0.2, lv - 0.001] + [10.0] * 3 + [0.0] * 36]), dense=True)
    tr = r.trajectory
    modes = tr.mode[0][tr.valid[0]].tolist()
    seq = [m for k, m in enumerate(modes) if k == 0 or m != modes[k - 1]]
    assert seq[:5] == [R.PRE, R.TAUT_UNARMED, R.PRE, R.TAUT_BACK, R.PRE]
    t_pre = tr.t[0][tr.valid[0]]
    held = t_pre[tr.mode[0][tr.valid[0]] == R.PRE]
    x_held = tr.x[0][tr.valid[0]][tr.mode[0][tr.valid[0]] == R.PRE]
    assert float(x_held[1, 0]) > P.leg.theta0                        # held mid-stroke ...
    # ... until the command reaches F_hold + static
    t_back = float(t_pre[tr.mode[0][tr.valid[0]] == R.TAUT_BACK].min())
    from sysid.model.hybrid import hold_force

    f_up = float(hold_force(x_held[1:2], q.as_tensors())) + P.friction.coulomb
    assert float(Knots([[lv + 0.2, lv - 0.001] + [10.0] * 3 + [0.0] * 36]).value(torch.tensor([t_back], dtype=F64))) \
        == pytest.approx(f_up, abs=1e-9)
    assert float(held[2]) > t_back and float(x_held[2, 0]) == P.leg.theta0   # back on the stop
    assert bool(r.launched[0])


def test_a_failed_row_leaves_a_learned_force_finite_gradients():
    """A network inside the flow sees the failed row's states: its gradient is still row 0's own."""
    from learned.residual.network import HybridRotorModel, ResidualNet

    torch.manual_seed(0)
    net = ResidualNet((8,)).double()
    degenerate = -P.leg.projectile_mass * P.leg.projectile_radius ** 2
    grads = []
    for arm in ([P.leg.arm_inertia, degenerate], [P.leg.arm_inertia]):
        net.zero_grad()
        B = len(arm)
        q = P.replace(**{"leg.arm_inertia": torch.tensor(arm, dtype=F64)})
        r = simulate(HybridRotorModel(net), q, PolyDecay(3.0, torch.full((B,), 0.1, dtype=F64), 2.0),
                     throw=False, dense=True)
        tq = torch.linspace(0.0, 0.2, 50, dtype=F64).expand(B, -1).contiguous()
        th, _ = sample_trajectory(r.trajectory, tq, float(P.leg.theta0))
        (r.omega_launch[0] + th[0].sum()).backward()
        grads.append(torch.cat([p.grad.reshape(-1) for p in net.parameters()]))
    assert bool(torch.isfinite(grads[0]).all()) and float(grads[1].abs().max()) > 0
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-9, atol=1e-12)
