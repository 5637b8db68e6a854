"""Gradients of launch outcomes through the simulator, against central finite differences.

Launch time and launch omega depend on knots and physical parameters through the release
event, the integration, and the located launch event (implicit function theorem at the
crossing). Autograd of the batched simulator must agree with central differences of the
same (deterministic) simulator.
"""

from __future__ import annotations

import pytest
import torch

from sysid import Knots, PolyDecay, RotorModel, SimpleModel, load_params
from sysid.solver.simulator import simulate
from sysid.model import mechanics as M
P = load_params()
F_BAL = float(M.balance_force(P))


def _fd(fun, x0: torch.Tensor, eps: float) -> torch.Tensor:
    g = torch.zeros_like(x0)
    flat = x0.reshape(-1)
    for i in range(flat.numel()):
        e = torch.zeros_like(flat)
        e[i] = eps
        g.reshape(-1)[i] = (fun((flat + e).reshape(x0.shape)) - fun((flat - e).reshape(x0.shape))) / (2 * eps)
    return g


def _outcome(res, which):
    return res.omega_launch[0] if which == "omega" else res.t_launch[0]


@pytest.mark.parametrize("which", ["omega", "t"])
@pytest.mark.parametrize("case", ["full_stroke", "braking"])
def test_knot_gradients_match_finite_differences(which, case):
    base = [3.0] * 8 + [-3.0] * 33 if case == "full_stroke" else [3.0] * 8 + [-3.0] * 2 + [3.0] * 31
    # perturb away from the clip limits so that the map is smooth in every knot
    k0 = torch.tensor(base, dtype=torch.float64) * 0.9 + 0.01 * torch.arange(41, dtype=torch.float64) / 41

    def f(k):
        return _outcome(simulate(RotorModel(), P, Knots(k[None, :])), which)

    k = k0.clone().requires_grad_(True)
    out = f(k)
    (g,) = torch.autograd.grad(out, k)
    with torch.no_grad():
        g_fd = _fd(f, k0, 1e-6)
    scale = float(g_fd.abs().max())
    assert scale > 0
    assert float((g - g_fd).abs().max()) < 1e-4 * scale + 1e-9


@pytest.mark.parametrize("which", ["omega", "t"])
@pytest.mark.parametrize("name", ["actuator.mass", "actuator.damping", "friction.coulomb", "friction.static", "extensor.k"])
def test_parameter_gradients_match_finite_differences(which, name):
    v0 = float(P.to_dict()[name.split(".")[0]][name.split(".")[1]])
    prof = PolyDecay(3.0, 0.1, 2.0)

    def f(v):
        return _outcome(simulate(RotorModel(), P.replace(**{name: v}), prof), which)

    v = torch.tensor(v0, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(f(v), v)
    eps = 1e-6 * max(abs(v0), 1e-3)
    with torch.no_grad():
        g_fd = (f(torch.tensor(v0 + eps, dtype=torch.float64)) - f(torch.tensor(v0 - eps, dtype=torch.float64))) / (2 * eps)
    assert float(g) == pytest.approx(float(g_fd), rel=1e-4, abs=1e-9)


@pytest.mark.parametrize("which", ["omega", "t"])
def test_poly_parameter_gradients_simple_model(which):
    def f(x):
        return _outcome(simulate(SimpleModel(), P, PolyDecay(F_BAL, x[0:1], x[1:2])), which)

    x0 = torch.tensor([0.1, 2.0], dtype=torch.float64)
    x = x0.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(f(x), x)
    with torch.no_grad():
        g_fd = _fd(f, x0, 1e-7)
    assert torch.allclose(g, g_fd, rtol=1e-4, atol=1e-8)


def test_launch_time_gradient_flows_through_event():
    """d t_launch / d theta_k is -1/omega at a spring-end launch (the guard theta - theta_k)."""
    th_k = torch.tensor(P.extensor.theta_k, dtype=torch.float64, requires_grad=True)
    # moving theta_k also changes the spring's rest length; use the leg's own motion instead:
    # perturb only the guard by shifting the launch angle via theta_k with k, f_pl held.
    r = simulate(RotorModel(), P.replace(**{"extensor.theta_k": th_k}), PolyDecay(3.0, 0.1, 2.0))
    (g,) = torch.autograd.grad(r.t_launch[0], th_k)
    eps = 1e-6
    with torch.no_grad():
        tp = simulate(RotorModel(), P.replace(**{"extensor.theta_k": P.extensor.theta_k + eps}), PolyDecay(3.0, 0.1, 2.0)).t_launch[0]
        tm = simulate(RotorModel(), P.replace(**{"extensor.theta_k": P.extensor.theta_k - eps}), PolyDecay(3.0, 0.1, 2.0)).t_launch[0]
    assert float(g) == pytest.approx(float((tp - tm) / (2 * eps)), rel=1e-4)


def test_gradients_are_finite_for_a_batch():
    g = torch.Generator().manual_seed(3)
    k = (torch.rand(16, 41, generator=g, dtype=torch.float64) * 6 - 3)
    k[:, :4] = 3.0
    k.requires_grad_(True)
    r = simulate(RotorModel(), P, Knots(k))
    loss = (r.omega_launch[r.launched] ** 2).sum() + (r.t_launch[r.launched] ** 2).sum()
    (grad,) = torch.autograd.grad(loss, k)
    assert bool(torch.isfinite(grad).all())
