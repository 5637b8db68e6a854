"""Geometry and spring mechanics: closed forms against coordinates and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid import load_params
from sysid.model import mechanics as M
P = load_params()
TH = np.linspace(P.leg.theta0, P.leg.theta_max, 57)


def _polar(rho, a):
    return np.array([rho * np.cos(a), rho * np.sin(a)])


def test_lengths_match_point_coordinates():
    f, e = P.flexor, P.extensor
    for th in TH:
        F = _polar(f.l_f, th + f.gamma_f)
        L = _polar(f.l_t, f.phi_t)
        E = _polar(e.l_e, th + e.gamma_e)
        A = _polar(e.a_e, e.phi_a)
        assert M.flexor_geometry(th, P).length == pytest.approx(np.linalg.norm(F - L), rel=1e-13)
        assert M.spring_geometry(th, P).length == pytest.approx(np.linalg.norm(E - A), rel=1e-13)


def test_moment_arm_is_perpendicular_distance():
    """r = d'(theta) equals the lever arm of the line F->L about the knee (|O F x u|)."""
    f = P.flexor
    for th in TH:
        F = _polar(f.l_f, th + f.gamma_f)
        L = _polar(f.l_t, f.phi_t)
        u = (L - F) / np.linalg.norm(L - F)
        lever = abs(F[0] * u[1] - F[1] * u[0])
        assert float(M.moment_arm(th, P)) == pytest.approx(lever, rel=1e-12)
        assert float(M.moment_arm(th, P)) > 0


@pytest.mark.parametrize("fn", ["flexor_geometry", "spring_geometry"])
def test_derivatives_match_finite_differences(fn):
    geo = getattr(M, fn)
    h = 1e-6
    for th in TH[1:-1]:
        g = geo(th, P)
        gp, gm = geo(th + h, P), geo(th - h, P)
        assert g.d1 == pytest.approx((gp.length - gm.length) / (2 * h), rel=1e-7, abs=1e-12)
        assert g.d2 == pytest.approx((gp.d1 - gm.d1) / (2 * h), rel=1e-6, abs=1e-10)


def test_torque_is_minus_potential_gradient_and_spring_stops():
    h = 1e-7
    for th in np.linspace(P.leg.theta0, P.extensor.theta_k - 1e-3, 40):
        dv = (M.extensor_potential(th + h, P) - M.extensor_potential(th - h, P)) / (2 * h)
        assert float(M.extensor_torque(th, P)) == pytest.approx(-dv, rel=1e-6)
        assert float(M.extensor_torque(th, P)) > 0  # the spring extends the leg
    # at and beyond the preload length the spring is done
    for th in [P.extensor.theta_k + 1e-9, 2.2, P.leg.theta_max]:
        assert float(M.extensor_force(th, P)) == 0.0
        assert float(M.extensor_potential(th, P)) == 0.0
    # the engaged (smooth) extension is continuous through theta_k with the preload
    assert float(M.extensor_force(P.extensor.theta_k, P, engaged=True)) == pytest.approx(P.extensor.f_pl)


def test_line_jacobian_and_its_derivative():
    h = 1e-6
    x = 0.004
    for th in TH[1:-1]:
        jt, jx = M.line_jacobian(th, P)
        assert float(jt) == pytest.approx((M.line_gap(th + h, x, P) - M.line_gap(th - h, x, P)) / (2 * h), rel=1e-7)
        assert float(jx) == 1.0
        om = 37.0
        jdt, jdx = M.line_jacobian_dot(th, om, P)
        jtp, _ = M.line_jacobian(th + h, P)
        jtm, _ = M.line_jacobian(th - h, P)
        assert float(jdt) == pytest.approx(float((jtp - jtm) / (2 * h)) * om, rel=1e-6)
        assert float(jdx) == 0.0
    assert float(M.line_gap(P.leg.theta0, 0.0, P)) == 0.0


def test_torch_and_numpy_paths_agree_and_batch():
    th = torch.tensor(TH, dtype=torch.float64)
    pt = P.as_tensors()
    t_torch = M.extensor_torque(th, pt).numpy()
    t_np = M.extensor_torque(TH, P)
    np.testing.assert_allclose(t_torch, t_np, rtol=1e-14)
    # batched parameter sets broadcast row-wise
    ks = torch.tensor([1000.0, 2780.0, 4000.0], dtype=torch.float64)
    q = pt.replace(**{"extensor.k": ks})
    out = M.extensor_torque(torch.full((3,), 1.0, dtype=torch.float64), q)
    for i, k in enumerate(ks.tolist()):
        assert float(out[i]) == pytest.approx(float(M.extensor_torque(1.0, P.replace(**{"extensor.k": k}))), rel=1e-14)


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.005, 0.2), b=st.floats(0.005, 0.2), ang=st.floats(0.05, math.pi - 0.05))
def test_cosine_law_triangle_inequality(a, b, ang):
    c = M.cosine_law(a, b, ang)
    assert abs(a - b) < c.length < a + b
    assert c.d1 > 0  # the side grows with the opposite angle in (0, pi)


def test_balance_force_matches_paper_scale():
    fb = float(M.balance_force(P))
    assert 5.4 < fb < 5.5
    assert fb > P.actuator.f_max  # the simple model's f0 is above the actuator limit, as in the paper
