"""The generic batched Levenberg-Marquardt (:mod:`sysid.control.levenberg_marquardt`) on problems with known optima."""

from __future__ import annotations

import numpy as np
import torch

from sysid.control.levenberg_marquardt import LMEvaluation, LMOptions, levenberg_marquardt


def _rosenbrock(x: torch.Tensor, rows: torch.Tensor, jacobian: bool) -> LMEvaluation:
    """r = (10 (x1 - x0^2), 1 - x0): minimum 0 at (1, 1)."""
    r = torch.stack([10.0 * (x[:, 1] - x[:, 0] ** 2), 1.0 - x[:, 0]], 1)
    J = None
    if jacobian:
        J = torch.zeros(x.shape[0], 2, 2, dtype=torch.float64)
        J[:, 0, 0], J[:, 0, 1], J[:, 1, 0] = -20.0 * x[:, 0], 10.0, -1.0
    return LMEvaluation(r, J, 0.5 * (r**2).sum(1), {"x0": x[:, 0].clone()})


def test_rosenbrock_rows_converge_independently():
    x0 = torch.tensor([[-1.2, 1.0], [0.5, -0.5], [1.0, 1.0]], dtype=torch.float64)
    res = levenberg_marquardt(x0, _rosenbrock, torch.zeros(2, 2, dtype=torch.float64), -5.0, 5.0,
                              LMOptions(max_iter=200, stall_tol=0.0, max_stall=10**6))
    np.testing.assert_allclose(res.x.numpy(), np.ones((3, 2)), atol=1e-6)
    assert res.n_trial_calls >= 1 and res.n_jacobian_calls >= 1
    assert list(res.rows) == [0, 1, 2] and not res.replaced.any()
    np.testing.assert_array_equal(res.outputs["x0"].numpy(), res.x[:, 0].numpy())
    # one row alone follows the same iterates as in the batch
    alone = levenberg_marquardt(x0[1:2], _rosenbrock, torch.zeros(2, 2, dtype=torch.float64), -5.0, 5.0,
                                LMOptions(max_iter=200, stall_tol=0.0, max_stall=10**6))
    assert torch.equal(alone.x[0], res.x[1]) and int(alone.nit[0]) == int(res.nit[1])


def test_box_and_penalty():
    """r = x - (5, -5) in [-2, 2]^2 with P = I: the penalised optimum 2.5 lies outside, so the bounds hold."""
    target = torch.tensor([5.0, -5.0], dtype=torch.float64)

    def ev(x, rows, jacobian):
        r = x - target
        cost = 0.5 * ((r**2).sum(1) + (x**2).sum(1))
        J = torch.eye(2, dtype=torch.float64).expand(x.shape[0], 2, 2).clone() if jacobian else None
        return LMEvaluation(r, J, cost, {})

    res = levenberg_marquardt(torch.zeros(1, 2, dtype=torch.float64), ev, torch.eye(2, dtype=torch.float64), -2.0, 2.0)
    np.testing.assert_allclose(res.x.numpy(), [[2.0, -2.0]], atol=1e-9)


def test_infeasible_start_is_replaced_by_its_fallback():
    def ev(x, rows, jacobian):
        r = _rosenbrock(x, rows, jacobian)
        cost = torch.where(x[:, 0] < -3.0, torch.full_like(r.cost, float("inf")), r.cost)   # infeasible left of -3
        return LMEvaluation(r.residuals, r.jacobian, cost, r.outputs)

    x0 = torch.tensor([[-4.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    calls = []

    def fallback(rows):
        calls.append(rows.tolist())
        return np.array([[0.5, 0.5]] * len(rows))

    res = levenberg_marquardt(x0, ev, torch.zeros(2, 2, dtype=torch.float64), -5.0, 5.0,
                              LMOptions(max_iter=200, stall_tol=0.0, max_stall=10**6),
                              satisfied=lambda out, cost: cost < 1e-12, fallback=fallback)
    assert calls[0] == [0] and bool(res.replaced[0])
    assert list(res.rows[:2]) == [0, 1] and 0 in res.rows[2:]        # abandoned starts come after the R rows
    assert not np.isfinite(res.cost[2:][res.rows[2:] == 0].numpy()).any()
    np.testing.assert_allclose(res.x[:2].numpy(), np.ones((2, 2)), atol=1e-6)
