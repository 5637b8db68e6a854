"""Force profiles: values, exact crossing times (release and clip kinks), gradients, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sysid import Constant, InputError, Knots, PolyDecay

T = torch.float64


def _rand_knots(B=8, K=41, seed=0):
    g = torch.Generator().manual_seed(seed)
    return Knots(torch.rand(B, K, generator=g, dtype=T) * 8 - 4)


def test_knots_interpolate_and_hold():
    k = Knots([[0.0, 1.0, 3.0]], knot_dt=0.01)
    t = torch.tensor([-1.0, 0.0, 0.005, 0.01, 0.015, 0.02, 0.5], dtype=T)
    vals = [float(Knots(k.values.expand(1, 3), 0.01).value(tt.reshape(1))) for tt in t]
    assert vals == pytest.approx([0.0, 0.0, 0.5, 1.0, 2.0, 3.0, 3.0])
    assert k.horizon == pytest.approx(0.02)


def test_value_matrix_matches_rowwise_values():
    k = _rand_knots()
    t = torch.rand(k.batch, 13, dtype=T) * 0.25
    vm = k.value_matrix(t)
    for j in range(13):
        assert torch.allclose(vm[:, j], k.value(t[:, j]), atol=0, rtol=0)


def test_knots_first_time_below_is_exact():
    k = _rand_knots(B=16)
    level = torch.full((16,), 1.0, dtype=T)
    t_from = torch.rand(16, dtype=T) * 0.05
    tc = k.first_time_below(level, t_from)
    grid = torch.linspace(0, 0.3, 30001, dtype=T)
    vals = k.value_matrix(grid.expand(16, -1).contiguous())
    for i in range(16):
        below = (vals[i] < 1.0) & (grid >= t_from[i])
        if bool(below.any()):
            t_grid = float(grid[below.nonzero()[0, 0]])
            assert float(tc[i]) == pytest.approx(t_grid, abs=2e-5)
            assert float(tc[i]) >= float(t_from[i])
            if float(tc[i]) > float(t_from[i]):
                assert float(k.value(tc)[i]) == pytest.approx(1.0, abs=1e-12)
        else:
            assert math.isinf(float(tc[i]))


def test_knots_next_crossing_within_segment():
    k = Knots([[0.0, 4.0, -4.0]], knot_dt=0.01)
    t = torch.tensor([0.0], dtype=T)
    # 0 -> 4 crosses 3 at 7.5 ms, within the first segment
    assert float(k.next_crossing(3.0, t)) == pytest.approx(0.0075)
    # from 8 ms the next crossing of 3 is in the next segment (after the knot): not reported
    assert math.isinf(float(k.next_crossing(3.0, torch.tensor([0.008], dtype=T))))
    assert float(k.next_crossing(-3.0, torch.tensor([0.01], dtype=T))) == pytest.approx(0.01 + 0.01 * 7 / 8)


def test_knots_breakpoints_are_knot_times():
    k = Knots([[0.0] * 5], knot_dt=0.005)
    t = torch.tensor([0.0], dtype=T)
    seen = []
    for _ in range(6):
        t = k.next_breakpoint(t)
        seen.append(float(t))
    assert seen[:4] == pytest.approx([0.005, 0.010, 0.015, 0.020])
    assert math.isinf(seen[4])


def test_poly_values_and_release_time_closed_form():
    p = PolyDecay(3.0, 0.1, 2.0)
    t = torch.tensor([0.05], dtype=T)
    assert float(p.value(t)) == pytest.approx(3.0 * (1 - 0.25))
    assert float(p.value(torch.tensor([0.2], dtype=T))) == 0.0
    tc = p.first_time_below(torch.tensor([1.0], dtype=T), torch.zeros(1, dtype=T))
    assert float(tc) == pytest.approx(0.1 * (1 - 1.0 / 3.0) ** 0.5, rel=1e-14)
    assert float(p.next_crossing(torch.tensor([1.0], dtype=T), torch.zeros(1, dtype=T))) == pytest.approx(float(tc))
    # a level above f0 is crossed at once; a level <= 0 never (the decay ends at 0)
    assert float(p.first_time_below(torch.tensor([4.0], dtype=T), torch.zeros(1, dtype=T))) == 0.0
    assert math.isinf(float(p.first_time_below(torch.tensor([0.0], dtype=T), torch.zeros(1, dtype=T))))


def test_release_time_gradients_match_finite_differences():
    x0 = torch.tensor([3.0, 0.1, 2.0], dtype=T)

    def f(x):
        return PolyDecay(x[0:1], x[1:2], x[2:3]).first_time_below(torch.tensor([1.3], dtype=T), torch.zeros(1, dtype=T))[0]

    x = x0.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(f(x), x)
    eps = 1e-7
    for i in range(3):
        e = torch.zeros(3, dtype=T)
        e[i] = eps
        assert float(g[i]) == pytest.approx(float((f(x0 + e) - f(x0 - e)) / (2 * eps)), rel=1e-6)
    kv0 = torch.tensor([[3.0, 2.0, 0.5, 0.0]], dtype=T)
    kv = kv0.clone().requires_grad_(True)
    tk = Knots(kv).first_time_below(torch.tensor([1.0], dtype=T), torch.zeros(1, dtype=T))[0]
    (gk,) = torch.autograd.grad(tk, kv)
    for i in range(4):
        e = torch.zeros_like(kv0)
        e[0, i] = eps
        fd = (Knots(kv0 + e).first_time_below(torch.tensor([1.0], dtype=T), torch.zeros(1, dtype=T))
              - Knots(kv0 - e).first_time_below(torch.tensor([1.0], dtype=T), torch.zeros(1, dtype=T))) / (2 * eps)
        assert float(gk[0, i]) == pytest.approx(float(fd[0]), abs=1e-8)


def test_bounds():
    lo, hi = Knots([[1.0, -2.0, 5.0]]).bounds()
    assert (float(lo), float(hi)) == (-2.0, 5.0)
    lo, hi = PolyDecay(3.0, 0.1, 1.0).bounds()
    assert (float(lo), float(hi)) == (0.0, 3.0)
    lo, hi = Constant(-1.5).bounds()
    assert (float(lo), float(hi)) == (-1.5, -1.5)


@pytest.mark.parametrize("make, match", [
    (lambda: PolyDecay(3.0, 0.0, 2.0), "t_d"),
    (lambda: PolyDecay(3.0, -0.1, 2.0), "t_d"),
    (lambda: PolyDecay(3.0, 0.1, 0.0), "'n'"),
    (lambda: PolyDecay(float("nan"), 0.1, 2.0), "f0"),
    (lambda: Knots([[1.0, float("inf")]]), "finite"),
    (lambda: Knots([[1.0, 2.0], [1.0]]), "knots"),
    (lambda: Knots(np.zeros((1, 0))), "K >= 1"),
    (lambda: Knots([[1.0]], knot_dt=0.0), "knot_dt"),
    (lambda: Constant("abc"), "'f'"),
])
def test_bad_profiles_raise_input_error(make, match):
    with pytest.raises(InputError, match=match):
        make()
