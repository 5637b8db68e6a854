"""The Hermite sampler of the simulator's dense output (:mod:`sysid.solver.dense`).

* against an analytic cubic: the cubic Hermite interpolant of a cubic's values and slopes is the
  cubic itself, so value, first and second derivative are exact between the nodes (numpy), and
  the value is exact in the batched torch form, whose rate (linear in the simulated rate) is
  exact for a quadratic;
* the conventions outside the simulated span: at rest at ``theta0`` before, constant rate after;
* the torch form is the one the residual network trains with.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from sysid.solver.dense import DenseRows, hermite, sample_trajectory

A, B, C, D = 0.3, -1.2, 4.0, 25.0      # y = A + B t + C t^2 + D t^3


def _cubic(t):
    return A + B * t + C * t**2 + D * t**3, B + 2 * C * t + 3 * D * t**2, 2 * C + 6 * D * t


def _nodes():
    rng = np.random.default_rng(0)
    return np.sort(np.concatenate([[0.0, 0.2], rng.uniform(0.0, 0.2, 9)]))


def test_numpy_hermite_is_exact_on_a_cubic():
    td = _nodes()
    y, v, _ = _cubic(td)
    tq = np.linspace(0.0, 0.2, 397, endpoint=False)
    val, der, acc = hermite(td, y, v, tq, y0=-7.0)
    ey, ev, ea = _cubic(tq)
    assert np.allclose(val, ey, atol=1e-12, rtol=0)
    assert np.allclose(der, ev, atol=1e-10, rtol=0)
    assert np.allclose(acc, ea, atol=1e-7, rtol=0)


def test_numpy_hermite_outside_the_span():
    td = _nodes()
    y, v, _ = _cubic(td)
    val, der, acc = hermite(td, y, v, np.array([-1.0, -1e-9, 0.2, 0.5]), y0=-7.0)
    assert val[:2].tolist() == [-7.0, -7.0] and der[:2].tolist() == [0.0, 0.0]
    assert val[3] == pytest.approx(y[-1] + v[-1] * 0.3) and der[2] == der[3] == v[-1]
    assert acc.tolist() == [0.0] * 4
    empty = hermite(np.array([]), np.array([]), np.array([]), np.array([0.1]), y0=2.0)
    assert [float(a[0]) for a in empty] == [2.0, 0.0, 0.0]


def _traj(td, y, v):
    x = np.zeros((1, td.size, 4))
    x[0, :, 0], x[0, :, 1] = y, v
    return SimpleNamespace(t=torch.tensor(td[None, :]), x=torch.tensor(x))


def test_torch_sampler_value_is_exact_on_a_cubic_and_rate_on_a_quadratic():
    td = _nodes()
    y, v, _ = _cubic(td)
    tq = np.linspace(0.0, 0.2, 397, endpoint=False)
    val, _ = sample_trajectory(_traj(td, y, v), torch.tensor(tq[None, :]), theta0=-7.0)
    assert np.allclose(val[0].numpy(), _cubic(tq)[0], atol=1e-12, rtol=0)
    assert np.allclose(val[0].numpy(), hermite(td, y, v, tq, -7.0)[0], atol=1e-13, rtol=0)
    yq, vq = 1.0 + 2.0 * td - 3.0 * td**2, 2.0 - 6.0 * td           # quadratic: its rate is linear
    _, rate = sample_trajectory(_traj(td, yq, vq), torch.tensor(tq[None, :]), theta0=0.0)
    assert np.allclose(rate[0].numpy(), 2.0 - 6.0 * tq, atol=1e-12, rtol=0)
    before, r0 = sample_trajectory(_traj(td, y, v), torch.tensor([[-0.5, 0.3]]), theta0=-7.0)
    assert before[0, 0] == -7.0 and r0[0, 0] == 0.0
    assert float(before[0, 1]) == pytest.approx(y[-1] + v[-1] * 0.1) and float(r0[0, 1]) == pytest.approx(v[-1])


def test_torch_sampler_agrees_with_the_numpy_rows(params):
    from sysid.model.rotor import RotorModel
    from sysid.solver.simulator import simulate
    from sysid.model.profiles import batch_profile
    from sysid.synth import V1_PROFILES

    with torch.no_grad():
        res = simulate(RotorModel(), params, batch_profile([V1_PROFILES[i].spec for i in (0, 11)]), dense=True, t_end=0.3)
    tq = torch.linspace(-0.01, 0.32, 500, dtype=torch.float64).expand(2, -1).contiguous()
    a = sample_trajectory(res.trajectory, tq, float(params.leg.theta0))
    rows = DenseRows(res, float(params.leg.theta0))
    assert len(rows) == 2 and rows.peak_rotor_speed(0) > 0
    th, om, _ = rows.eval(0, tq[0].numpy())
    assert np.allclose(th, a[0][0].numpy(), atol=1e-12)        # the same Hermite value
