"""Physics invariants of the two hybrid models and the batched simulator.

Each test asserts a property of the mechanics (conservation, limits, constraints, the
hybrid structure), not stored outputs. Reference values come from docs/physics.md
(an independent implementation).
"""

from __future__ import annotations

import math

import pytest
import torch

from sysid import Constant, Knots, PolyDecay, RotorModel, SimpleModel, load_params
from sysid.solver.simulator import simulate
from sysid.model import mechanics as M
P = load_params()
F_BAL = float(M.balance_force(P))
REF_KNOTS = [3.0] * 8 + [-3.0] * 33


def _internal_sequence(res, i):
    tr = res.trajectory
    m = tr.mode[i][tr.valid[i]]
    return [int(v) for v in torch.unique_consecutive(m)]


# ----------------------------------------------------------------------------- references
@pytest.mark.parametrize(
    "model, profile, t_ref, w_ref",
    [
        (SimpleModel(), PolyDecay(F_BAL, 0.1, 2), 0.07273, 116.125),
        (SimpleModel(), PolyDecay(F_BAL, 0.2, 8), 0.17027, 111.211),
        (RotorModel(), PolyDecay(3.0, 0.1, 2), 0.10635, 88.290),
        (RotorModel(), PolyDecay(3.0, 0.2, 1), 0.10027, 84.090),
        (RotorModel(), Knots([REF_KNOTS]), 0.07946, 98.975),
    ],
)
def test_reference_values(model, profile, t_ref, w_ref):
    r = simulate(model, P, profile)
    assert bool(r.launched[0])
    assert abs(float(r.t_launch[0]) - t_ref) < 1e-4
    assert abs(float(r.omega_launch[0]) - w_ref) < 0.05
    assert abs(float(r.theta_launch[0]) - P.extensor.theta_k) < 1e-9  # launch at the spring's end


def test_balance_force_value():
    assert F_BAL == pytest.approx(5.466, abs=1e-3)
    # the leg is in equilibrium at theta0 under F_bal: tau_e = r F_bal
    th0 = P.leg.theta0
    assert float(M.extensor_torque(th0, P)) == pytest.approx(float(M.moment_arm(th0, P)) * F_BAL, rel=1e-12)


# ----------------------------------------------------------------------------- invariants
def _lossless(**extra):
    over = {"actuator.damping": 0.0, "friction.coulomb": 0.0, "friction.static": 0.0}
    over.update(extra)
    return P.replace(**over)


def test_energy_conserved_rotor_lossless_constant_command():
    q = _lossless()
    u = 2.0
    r = simulate(RotorModel(), q, Constant([u]), dense=True)
    tr = r.trajectory
    qt = q.as_tensors()
    E = RotorModel().energy(tr.x[0], tr.command[0], qt)
    taut = tr.valid[0] & RotorModel().is_taut(tr.mode[0])
    assert int(taut.sum()) > 10
    e = E[taut]
    drift = float((e - e[0]).abs().max() / e[0].abs())
    assert drift < 1e-6


def test_energy_conserved_simple_constant_command():
    u = 3.0
    r = simulate(SimpleModel(), P, Constant([u]), dense=True)
    tr = r.trajectory
    v = tr.valid[0] & SimpleModel().is_spring(tr.mode[0])
    th, om = tr.x[0, :, 0][v], tr.x[0, :, 1][v]
    d0 = M.flexor_geometry(P.leg.theta0, P).length
    # work of a constant line force: u (d(theta) - d(theta0))
    E = 0.5 * P.inertia * om**2 + M.extensor_potential(th, P) + u * (M.flexor_geometry(th, P).length - d0)
    assert float((E - E[0]).abs().max() / E[0].abs()) < 1e-6


@pytest.mark.parametrize("t_d, n", [(0.1, 2.0), (0.05, 1.0), (0.2, 8.0), (0.02, 0.5)])
def test_rotor_tends_to_simple_as_rotor_vanishes(t_d, n):
    """m, c, friction -> 0: the tension equals the command (eq. 6 -> eq. 1)."""
    q = P.replace(**{"actuator.mass": 1e-7, "actuator.damping": 0.0, "friction.coulomb": 0.0,
                     "friction.static": 0.0, "actuator.f_max": 10.0})
    prof = PolyDecay(F_BAL, t_d, n)
    rs = simulate(SimpleModel(), q, prof)
    rr = simulate(RotorModel(), q, prof)
    assert bool(rs.launched[0]) and bool(rr.launched[0])
    assert float(rr.omega_launch[0]) == pytest.approx(float(rs.omega_launch[0]), rel=5e-3)
    assert float(rr.t_launch[0]) == pytest.approx(float(rs.t_launch[0]), abs=1e-3)


def _random_rotor_profiles(n=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    k = (torch.rand(n, 41, generator=g, dtype=torch.float64) * 6 - 3)
    k[:, :4] = 3.0
    return Knots(k)


def _pre_jump_points(tr):
    """Valid dense points followed by a valid point at the same time: the located states before jumps."""
    out = torch.zeros_like(tr.valid)
    for i in range(tr.t.shape[0]):
        idx = tr.valid[i].nonzero().squeeze(1)
        same = tr.t[i, idx[:-1]] == tr.t[i, idx[1:]]
        out[i, idx[:-1][same]] = True
    return out


def test_constraint_holds_and_tension_nonnegative():
    res = simulate(RotorModel(), P, _random_rotor_profiles(), dense=True)
    tr = res.trajectory
    taut = tr.valid & RotorModel().is_taut(tr.mode)
    gap = M.line_gap(tr.x[..., 0], tr.x[..., 2], P)
    # step ends are projected onto the constraint; a located event state lies on the step's
    # interpolant, off the constraint by its O(h^4) error
    located = _pre_jump_points(tr)
    assert float(gap[taut & ~located].abs().max()) < 1e-9
    assert float(gap[taut & located].abs().max()) < 1e-6
    slack = tr.valid & RotorModel().is_slack(tr.mode)
    if bool(slack.any()):
        assert float(gap[slack].min()) > -1e-9  # slack means line paid out, gap >= 0
    assert float(tr.tension[tr.valid].min()) >= 0.0
    assert float(res.peak_tension[res.launched].min()) > 0.0
    # peak tension never below the minimum
    ok = res.launched
    assert bool((res.peak_tension[ok] >= res.min_tension[ok]).all())


def test_constraint_velocity_consistent_while_taut():
    res = simulate(RotorModel(), P, PolyDecay(3.0, 0.1, 2.0), dense=True)
    tr = res.trajectory
    taut = tr.valid[0] & RotorModel().is_taut(tr.mode[0]) & ~_pre_jump_points(tr)[0]   # step ends
    th, om, v = tr.x[0, :, 0][taut], tr.x[0, :, 1][taut], tr.x[0, :, 3][taut]
    jt, jx = M.line_jacobian(th, P)
    assert float((jt * om + jx * v).abs().max()) < 1e-9  # J q_dot = 0


# ----------------------------------------------------------------------------- hybrid structure
def test_pre_holds_when_command_holds_the_leg():
    # rotor: released only once f_fc < F_bal - static (= 2.616 N)
    hold = F_BAL - P.friction.static
    r = simulate(RotorModel(), P, Constant([3.0, hold + 1e-6, hold - 1e-6]))
    assert r.modes(0) == [("pre", 0.0)] and not bool(r.launched[0])
    assert r.modes(1) == [("pre", 0.0)] and not bool(r.launched[1])
    assert bool(r.launched[2])
    # simple: released once f_fc < F_bal
    s = simulate(SimpleModel(), P, Constant([F_BAL + 1e-6, F_BAL - 1e-3]))
    assert s.modes(0) == [("pre", 0.0)] and bool(s.launched[1])


def test_release_time_is_exact_for_poly_decay():
    # rotor: f0 (1 - (t/t_d)^n) = F_bal - static  =>  t = t_d (1 - level/f0)^(1/n)
    level = F_BAL - P.friction.static
    t_d, n = 0.1, 2.0
    r = simulate(RotorModel(), P, PolyDecay(3.0, t_d, n))
    assert float(r.t_release[0]) == pytest.approx(t_d * (1 - level / 3.0) ** (1 / n), rel=1e-12)
    assert r.modes(0)[1] == ("spring_taut", pytest.approx(float(r.t_release[0])))


def test_every_simple_transition_reached():
    seqs = {}
    prof = Knots([[F_BAL, F_BAL, F_BAL] + [0.0] * 38,                     # spring end -> free -> post
                  [F_BAL, 0.0, 0.0, 30.0] + [30.0] * 37,                # brake -> decelerating launch
                  [F_BAL + 0.01, F_BAL - 0.003, F_BAL + 0.5, F_BAL + 0.5, F_BAL + 0.5] + [0.0] * 36])  # back at stop
    r = simulate(SimpleModel(), P, prof)
    for i in range(3):
        seqs[i] = [m for m, _ in r.modes(i)]
    assert seqs[0] == ["pre", "spring", "free", "post"]
    assert seqs[1] == ["pre", "spring", "post"] and float(r.theta_launch[1]) < P.extensor.theta_k
    assert seqs[2] == ["pre", "spring", "pre", "spring", "free", "post"]


def test_every_rotor_transition_reached():
    R = RotorModel
    POST = RotorModel().POST
    # default parameters: spring end while taut; braking launch
    r = simulate(R(), P, Knots([REF_KNOTS, [3.0] * 8 + [-3.0] * 2 + [3.0] * 31]), dense=True)
    assert [m for m, _ in r.modes(0)] == ["pre", "spring_taut", "nospring_taut", "post"]
    assert [m for m, _ in r.modes(1)] == ["pre", "spring_taut", "post"]
    assert float(r.theta_launch[1]) < P.extensor.theta_k and float(r.omega_launch[1]) < 30.0
    # released, comes to rest before arming, held mid-stroke by static friction, pulled back onto
    # the stop by the rising command (above F_hold + static), released again
    q = P.replace(**{"actuator.f_max": 10.0, "friction.static": P.friction.coulomb})
    lv = F_BAL - P.friction.coulomb
    r = simulate(R(), q, Knots([[lv + 0.2, lv - 0.001] + [10.0] * 3 + [0.0] * 36]), dense=True)
    assert [m for m, _ in r.modes(0)] == ["pre", "spring_taut", "pre", "spring_taut", "pre", "spring_taut",
                                          "nospring_taut", "post"]
    assert _internal_sequence(r, 0) == [R.PRE, R.TAUT_UNARMED, R.PRE, R.TAUT_BACK, R.PRE, R.TAUT_UNARMED, R.TAUT,
                                        POST]
    # slack line: low friction and damping, rotor pushed ahead
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "leg.arm_inertia": 3e-4})
    base = [3.0] * 7 + [-3.0] * 2
    k = [base + [-3.0] * 32,        # slack, spring ends while slack -> free
         base + [0.0] * 32,         # slack, rotor stops and sticks, re-tension impact
         base + [3.0] * 32]         # slack, rotor stops and reverses, re-tension impact
    r = simulate(R(), q, Knots(k), dense=True)
    assert [m for m, _ in r.modes(0)] == ["pre", "spring_taut", "spring_slack", "free", "post"]
    assert _internal_sequence(r, 1) == [R.PRE, R.TAUT_UNARMED, R.TAUT, R.FWD, R.STUCK, POST]
    assert [m for m, _ in r.modes(1)] == ["pre", "spring_taut", "spring_slack", "post"]
    assert float(r.theta_launch[1]) < P.extensor.theta_k  # re-tension impact before the spring's end
    assert _internal_sequence(r, 2) == [R.PRE, R.TAUT_UNARMED, R.TAUT, R.FWD, R.BACK, POST]
    # unstick: while stuck, push with more than the static friction
    tr = r.trajectory
    stuck_t = tr.t[1][tr.valid[1] & (tr.mode[1] == R.STUCK)]
    t_s, t_imp = float(stuck_t.min()), float(r.t_launch[1])
    dt = 2.5e-4
    grid = torch.arange(0, 0.2 + dt / 2, dt, dtype=torch.float64)
    vals = Knots(k[1]).value_matrix(grid[None, :])[0]
    vals = torch.where(grid > t_s + 0.3 * (t_imp - t_s), torch.full_like(vals, -3.0), vals)
    r2 = simulate(R(), q, Knots(vals[None, :], knot_dt=dt), dense=True)
    seq = _internal_sequence(r2, 0)
    assert seq[:6] == [R.PRE, R.TAUT_UNARMED, R.TAUT, R.FWD, R.STUCK, R.FWD]


def test_leg_at_rest_before_arming_is_held_or_turns_back():
    """comes_to_rest (guard 8): held if |f_fc - F_hold| <= static, else pulled back (taut_back)."""
    R = RotorModel()
    qt = P.replace(**{"actuator.f_max": 10.0}).as_tensors()
    x = torch.tensor([[0.25, 0.0, 1e-4, 0.0]] * 2, dtype=torch.float64)
    mode = torch.full((2,), R.TAUT_UNARMED)
    from sysid.model.hybrid import hold_force
    f_hold = float(hold_force(x[:1], qt))
    u = torch.tensor([f_hold + 0.5 * P.friction.static, f_hold + 1.5 * P.friction.static], dtype=torch.float64)
    t = torch.zeros(2, dtype=torch.float64)
    aux = R.flow(t, x, u, qt, mode)[1]
    new_mode, new_x, _ = R.transition(torch.full((2,), 8), t, x, u, aux, qt, mode)
    assert new_mode.tolist() == [R.PRE, R.TAUT_BACK]
    # pulled back, the leg returns to the stop: back_at_stop -> pre at theta0
    g = R.guards(t, torch.tensor([[P.leg.theta0 - 1e-9, -1.0, 0.0, -0.03]] * 2, dtype=torch.float64), u, aux, qt,
                 torch.full((2,), R.TAUT_BACK))
    assert float(g[0, 2]) > 0
    m2, x2, _ = R.transition(torch.full((2,), 2), t, x, u, aux, qt, torch.full((2,), R.TAUT_BACK))
    assert m2.tolist() == [R.PRE, R.PRE] and float(x2[0, 0]) == P.leg.theta0 and float(x2[0, 1]) == 0.0


def test_retension_impact_conserves_line_momentum():
    q = P.replace(**{"actuator.f_max": 3.0})
    th = torch.tensor([1.0], dtype=torch.float64)
    x = torch.tensor([[1.0, 80.0, 0.01, 1.5]], dtype=torch.float64)
    qt = q.as_tensors()
    mode = torch.tensor([RotorModel.FWD])
    j = torch.tensor([4])  # retension
    u = torch.tensor([0.0], dtype=torch.float64)
    aux = RotorModel().flow(th, x, u, qt, mode)[1]
    new_mode, new_x, _ = RotorModel().transition(j, th, x, u, aux, qt, mode)
    r = M.moment_arm(x[:, 0], qt)
    I, m = qt.inertia, qt.actuator.mass
    before = I * x[0, 1] + m * r * x[0, 3]
    after = I * new_x[0, 1] + m * r * new_x[0, 3]
    assert float(after) == pytest.approx(float(before), rel=1e-12)
    assert float(new_x[0, 3]) == pytest.approx(float(r * new_x[0, 1]), rel=1e-12)  # taut after the impact
    assert int(new_mode[0]) == RotorModel().POST


def test_launch_rule_decelerating_is_first_zero_of_theta_ddot():
    """At a deceleration launch theta_ddot crosses zero: it is > 0 just before."""
    prof = Knots([[3.0] * 8 + [-3.0] * 2 + [3.0] * 31])
    r = simulate(RotorModel(), P, prof, dense=True)
    tr = r.trajectory
    v = tr.valid[0] & RotorModel().is_taut(tr.mode[0])
    om = tr.x[0, :, 1][v]
    t = tr.t[0][v]
    acc = RotorModel().flow(t, tr.x[0][v], tr.command[0][v], P.as_tensors(), tr.mode[0][v])[1].theta_ddot
    assert float(acc[om > 1e-3].min()) > -1e-9
    assert float(om.max()) <= float(r.omega_launch[0]) + 1e-9  # launch at the peak of theta_dot


def test_batched_parameter_sets_match_single_runs():
    masses = torch.tensor([0.010, 0.015, 0.030], dtype=torch.float64)
    q = P.replace(**{"actuator.mass": masses})
    prof = PolyDecay(3.0, [0.1, 0.1, 0.1], [2.0, 2.0, 2.0])
    rb = simulate(RotorModel(), q, prof)
    for i, m in enumerate(masses.tolist()):
        r1 = simulate(RotorModel(), P.replace(**{"actuator.mass": m}), PolyDecay(3.0, 0.1, 2.0))
        # equal to the event locator's tolerance: a batch's locator iterates until every row's bracket
        # is closed, and batches of 2 or more step in chunks (the same steps, the same events)
        assert float(rb.omega_launch[i]) == pytest.approx(float(r1.omega_launch[0]), abs=1e-8)
        assert float(rb.t_launch[i]) == pytest.approx(float(r1.t_launch[0]), abs=1e-12)


def test_command_clipping_reported():
    r = simulate(RotorModel(), P, Knots([[5.0] * 5 + [-5.0] * 36, REF_KNOTS]))
    assert r.command_clipped.tolist() == [True, False]
    r = simulate(RotorModel(), P, Knots([[5.0] * 5 + [-5.0] * 36]), dense=True)
    c = r.trajectory.command[0]
    assert float(c.max()) <= 3.0 and float(c.min()) >= -3.0
    s = simulate(SimpleModel(), P, Knots([[F_BAL, -2.0, 0.0]]), dense=True)
    assert bool(s.command_clipped[0]) and float(s.trajectory.command[0].min()) >= 0.0


def test_energy_balance_with_coulomb_friction():
    """Constant command, no damping, launch taut at theta_k: the work balance is exact.

    (I + m r^2) omega^2 / 2 = V_e(theta0) - (u + coulomb) (d(theta_k) - d(theta0)).
    """
    q = P.replace(**{"actuator.damping": 0.0})
    u = 2.0
    r = simulate(RotorModel(), q, Constant([u]))
    assert r.modes(0)[-2][0] == "nospring_taut"
    thk = P.extensor.theta_k
    dx = float(M.flexor_geometry(thk, P).length - M.flexor_geometry(P.leg.theta0, P).length)
    rk = float(M.moment_arm(thk, P))
    e_in = float(M.extensor_potential(P.leg.theta0, P)) - (u + P.friction.coulomb) * dx
    w = math.sqrt(2 * e_in / (P.inertia + P.actuator.mass * rk**2))
    assert float(r.omega_launch[0]) == pytest.approx(w, rel=1e-6)


def test_stribeck_dissipates_more_than_coulomb():
    """F_stribeck(v) >= coulomb for all v, so with no damping the leg launches no faster."""
    q = P.replace(**{"actuator.damping": 0.0})
    rc = simulate(RotorModel(), q, Constant([2.0]))
    rs = simulate(RotorModel(), q.replace(**{"friction.law": "stribeck"}), Constant([2.0]))
    assert bool(rs.launched[0]) and float(rs.omega_launch[0]) < float(rc.omega_launch[0])
