"""Empirical convergence order of the steppers and of the simulator's launch outcome."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sysid import PolyDecay, RotorModel, load_params
from sysid.solver.simulator import simulate
from sysid.solver.integrators import RK4, Euler, Midpoint, hermite


def _oscillator(t, x):
    return torch.stack([x[:, 1], -x[:, 0]], dim=1)


def _slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


@pytest.mark.parametrize("stepper", [Euler(), Midpoint(), RK4()])
def test_stepper_order_on_harmonic_oscillator(stepper):
    T = 2.0
    hs, errs = [], []
    for n in [20, 40, 80, 160]:
        h = T / n
        x = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
        t = torch.zeros(1, dtype=torch.float64)
        hh = torch.full((1,), h, dtype=torch.float64)
        for _ in range(n):
            x = stepper.step(_oscillator, t, x, hh)
            t = t + hh
        exact = torch.tensor([math.cos(T), -math.sin(T)], dtype=torch.float64)
        hs.append(h)
        errs.append(float((x[0] - exact).abs().max()))
    assert _slope(hs, errs) == pytest.approx(stepper.order, abs=0.25)


def test_hermite_interpolant_order():
    errs, hs = [], []
    for h in [0.1, 0.05, 0.025]:
        t0 = 0.3
        x0 = torch.tensor([[math.sin(t0)]], dtype=torch.float64)
        x1 = torch.tensor([[math.sin(t0 + h)]], dtype=torch.float64)
        f0 = torch.tensor([[math.cos(t0)]], dtype=torch.float64)
        f1 = torch.tensor([[math.cos(t0 + h)]], dtype=torch.float64)
        s = torch.tensor([0.37], dtype=torch.float64)
        xs = hermite(x0, f0, x1, f1, torch.tensor([h], dtype=torch.float64), s)
        errs.append(abs(float(xs) - math.sin(t0 + 0.37 * h)))
        hs.append(h)
    assert _slope(hs, errs) == pytest.approx(4.0, abs=0.3)
    # endpoints are reproduced exactly
    s = torch.tensor([0.0, 1.0], dtype=torch.float64)
    x0 = torch.tensor([[1.0], [1.0]], dtype=torch.float64)
    x1 = torch.tensor([[2.0], [2.0]], dtype=torch.float64)
    f = torch.zeros_like(x0)
    out = hermite(x0, f, x1, f, torch.ones(2, dtype=torch.float64), s)
    assert out[:, 0].tolist() == [1.0, 2.0]


def test_simulator_launch_converges_at_fourth_order():
    p = load_params()
    prof = PolyDecay(3.0, 0.1, 2.0)
    ref = simulate(RotorModel(), p, prof, dt=2.5e-5)
    hs, ew = [], []
    for dt in [4e-3, 2e-3, 1e-3]:
        r = simulate(RotorModel(), p, prof, dt=dt)
        hs.append(dt)
        ew.append(abs(float(r.omega_launch[0] - ref.omega_launch[0])))
    order = _slope(hs, ew)
    assert order > 3.3, (hs, ew)
