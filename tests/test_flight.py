"""The ball's flight: release geometry, the drag-free closed form, drag against scipy, gradients, references.

References (docs/physics.md, "Projectile flight"; an independent implementation): a full-stroke launch
(theta = theta_k = 2.0) at 79.8 rad/s lands at 2.423 m after 0.706 s, apex 0.640 m; at 99.0 rad/s at
3.666 m, 0.868 s, 0.953 m; at 130.2 rad/s at 6.230 m (6.323 m without drag).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from sysid import load_params
from sysid.model.flight import G, ball_diameter, drag_constant, release_state
from sysid.solver.flight import fly

P = load_params()


def _t(*v):
    return torch.tensor(v, dtype=torch.float64)


@pytest.mark.parametrize("omega, rng, T, apex", [(79.8, 2.423, 0.706, 0.640), (99.0, 3.666, 0.868, 0.953),
                                                  (130.2, 6.230, None, None)])
def test_reference_flights(omega, rng, T, apex):
    f = fly(_t(omega), _t(2.0), _t(0.1), P)
    assert float(f.range_m[0]) == pytest.approx(rng, abs=1.5e-3)
    if T is not None:
        assert float(f.flight_time_s[0]) == pytest.approx(T, abs=1.5e-3)
        assert float(f.apex_m[0]) == pytest.approx(apex, abs=1.5e-3)
    assert float(f.t_arrival_s[0]) == pytest.approx(0.1 + float(f.flight_time_s[0]), abs=1e-12)
    # a full stroke leaves at 45 degrees at omega r_p
    assert float(f.launch_angle_rad[0]) == pytest.approx(math.pi / 4, abs=1e-7)
    assert float(f.launch_speed_m_s[0]) == pytest.approx(omega * 0.06, rel=1e-12)


def test_drag_free_is_the_closed_form_and_the_paper_s_v2_over_g():
    f = fly(_t(130.2), _t(2.0), _t(0.0), P, drag=False)
    assert float(f.range_m[0]) == pytest.approx(6.323, abs=1e-3)
    v = 130.2 * 0.06
    x0, y0 = float(f.release_x_m[0]), float(f.release_y_m[0])
    assert x0 == pytest.approx(0.06 * math.cos(math.pi / 4 - math.pi / 2), abs=1e-7)
    # with the release point at the landing plane's height and the knee at the origin: v^2 / g
    q = P.with_overrides({"launcher.pivot_height": 0.06 * math.sin(math.pi / 4)})
    g = fly(_t(130.2), _t(2.0), _t(0.0), q, drag=False)
    assert float(g.range_m[0]) - float(g.release_x_m[0]) == pytest.approx(v * v / G, rel=1e-9)
    # the integrator with the drag set to zero reproduces the closed form
    nodrag = P.with_overrides({"launcher.drag_coefficient": 0.0})
    h = fly(_t(130.2, 90.0), _t(2.0, 1.7), _t(0.0, 0.0), nodrag, drag=True)
    c = fly(_t(130.2, 90.0), _t(2.0, 1.7), _t(0.0, 0.0), nodrag, drag=False)
    for k in ("range_m", "flight_time_s", "apex_m"):
        np.testing.assert_allclose(getattr(h, k).numpy(), getattr(c, k).numpy(), rtol=1e-9, atol=1e-9)
    assert y0 > 0


def _scipy_flight(omega, theta):
    s0 = release_state(_t(omega), _t(theta), P.as_tensors())[0].numpy()
    k = float(drag_constant(P.as_tensors()))

    def rhs(t, s):
        sp = math.hypot(s[2], s[3])
        return [s[2], s[3], -k * sp * s[2], -G - k * sp * s[3]]

    land = lambda t, s: s[1] - 0.0  # noqa: E731
    land.terminal, land.direction = True, -1
    apex = lambda t, s: s[3]  # noqa: E731
    apex.direction = -1
    sol = solve_ivp(rhs, (0, 10), s0, events=[land, apex], rtol=1e-12, atol=1e-13)
    top = sol.y_events[1][0][1] if len(sol.y_events[1]) else s0[1]  # thrown downwards: the release is the top
    return sol.t_events[0][0], sol.y_events[0][0][0], top


def test_drag_against_a_tight_scipy_solution_batched():
    om, th = [79.8, 92.0, 99.0, 50.0, 20.0], [2.0, 2.0, 2.0, 1.5, 0.6]
    f = fly(_t(*om), _t(*th), _t(*[0.1] * 5), P)
    for i, (o, t) in enumerate(zip(om, th)):
        T, x, apex = _scipy_flight(o, t)
        assert float(f.flight_time_s[i]) == pytest.approx(T, abs=1e-7)
        assert float(f.range_m[i]) == pytest.approx(x, abs=1e-6)
        assert float(f.apex_m[i]) == pytest.approx(apex, abs=1e-7)
    # drag only shortens
    c = fly(_t(*om), _t(*th), _t(*[0.1] * 5), P, drag=False)
    assert torch.all(f.range_m < c.range_m)


def test_no_launch_rows_are_nan_and_do_not_touch_the_others():
    om = torch.tensor([99.0, math.nan], dtype=torch.float64, requires_grad=True)
    f = fly(om, _t(2.0, math.nan), _t(0.1, math.nan), P)
    assert bool(f.landed[0]) and not bool(f.landed[1]) and math.isnan(float(f.range_m[1].detach()))
    f.range_m[0].backward()
    assert torch.isfinite(om.grad).all() and float(om.grad[1]) == 0.0
    assert f.summary(1) is None and set(f.summary(0)) == {
        "range_m", "flight_time_s", "t_arrival_s", "apex_m", "launch_speed_m_s", "launch_angle_rad",
        "release_x_m", "release_y_m"}


@pytest.mark.parametrize("drag", [True, False])
def test_gradients_match_finite_differences(drag):
    def outs(om, th):
        f = fly(om, th, _t(0.1), P, drag=drag)
        return torch.stack([f.range_m[0], f.t_arrival_s[0], f.apex_m[0]])

    om = _t(95.0).requires_grad_(True)
    th = _t(1.9).requires_grad_(True)
    jac = torch.autograd.functional.jacobian(outs, (om, th))
    eps = 1e-5
    for j, (x0, name) in enumerate(((95.0, "omega"), (1.9, "theta"))):
        a = [95.0, 1.9]
        b = [95.0, 1.9]
        a[j] += eps
        b[j] -= eps
        fd = (outs(_t(a[0]), _t(a[1])) - outs(_t(b[0]), _t(b[1]))) / (2 * eps)
        np.testing.assert_allclose(jac[j].squeeze(-1).numpy(), fd.detach().numpy(), rtol=2e-5, atol=1e-8,
                                   err_msg=name)


def test_ball_diameter_and_trajectory_shape():
    assert float(ball_diameter(P.as_tensors())) == pytest.approx(0.01749, abs=1e-5)
    f = fly(_t(90.0, 99.0), _t(2.0, 2.0), _t(0.1, 0.1), P, trajectory=True)
    assert f.xy.shape[0] == 2 and f.xy.shape[2] == 2 and f.t.shape == f.xy.shape[:2]
    # the trajectory starts at the release point and ends on the landing plane at the range
    assert float(f.xy[0, 0, 0]) == pytest.approx(float(f.release_x_m[0]))
    assert float(f.xy[1, -1, 1]) == pytest.approx(0.0, abs=1e-9)
    assert float(f.xy[1, -1, 0]) == pytest.approx(float(f.range_m[1]), abs=1e-9)
    assert float(f.xy[..., 1].max()) <= float(f.apex_m.max()) + 1e-9


def test_simulate_cli_reports_the_flight_of_its_launch(tmp_path, capsys):
    import json

    from sysid._cli import run_cli
    from sysid.simulate import main

    with pytest.raises(SystemExit) as e:
        run_cli(main, ["--model", "rotor", "--poly", "0.1", "2", "--plot", str(tmp_path / "p.png")])
    assert e.value.code == 0
    doc = json.loads(capsys.readouterr().out)
    f = fly(_t(doc["omega_launch_rad_s"]), _t(doc["theta_launch_rad"]), _t(doc["t_launch_s"]), P)
    assert set(doc["flight"]) == {"range_m", "flight_time_s", "t_arrival_s", "apex_m", "launch_speed_m_s",
                                  "launch_angle_rad", "release_x_m", "release_y_m"}
    assert doc["flight"]["range_m"] == pytest.approx(float(f.range_m[0]), abs=1e-12)
    assert doc["flight"]["t_arrival_s"] == pytest.approx(doc["t_launch_s"] + doc["flight"]["flight_time_s"], abs=1e-12)
    assert (tmp_path / "p.png").stat().st_size > 10_000
    # no launch: the flight is null
    with pytest.raises(SystemExit) as e:
        run_cli(main, ["--model", "rotor", "--knots", "3,3,3"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["launched"] is False and doc["flight"] is None
