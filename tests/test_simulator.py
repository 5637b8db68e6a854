"""Simulator mechanics: batching, dense output, compiled path, error behaviour."""

from __future__ import annotations

import math

import pytest
import torch

from sysid import Knots, PolyDecay, RotorModel, SimpleModel, SimulationError, load_params
from sysid.solver.simulator import simulate

P = load_params()


def _profiles(B=24, seed=4):
    g = torch.Generator().manual_seed(seed)
    k = torch.rand(B, 41, generator=g, dtype=torch.float64) * 6 - 3
    k[:, :5] = 3.0
    return Knots(k)


def test_batch_rows_are_independent():
    prof = _profiles()
    full = simulate(RotorModel(), P, prof)
    for i in [0, 7, 23]:
        one = simulate(RotorModel(), P, prof.index(torch.tensor([i])))
        assert float(one.omega_launch[0]) == pytest.approx(float(full.omega_launch[i]), abs=1e-10)
        assert float(one.t_launch[0]) == pytest.approx(float(full.t_launch[i]), abs=1e-12)
        assert [m for m, _ in one.modes(0)] == [m for m, _ in full.modes(i)]


def test_dense_trajectory_is_consistent_with_summary():
    r = simulate(RotorModel(), P, PolyDecay(3.0, 0.1, 2.0), dense=True)
    row = r.trajectory.row(0)
    assert list(row)[:5] == ["t", "theta", "theta_dot", "x", "x_dot"]
    assert (row["t"][1:] >= row["t"][:-1]).all()  # time never goes back
    # the launch state is recorded
    assert row["t"][-1] == pytest.approx(float(r.t_launch[0]))
    assert row["theta"][-1] == pytest.approx(float(r.theta_launch[0]))
    assert row["state"][0] == "pre" and row["state"][-1] == "post"
    assert float(r.peak_tension[0]) == pytest.approx(max(row["tension"][row["state"] == "spring_taut"]), rel=1e-12)


def test_not_launched_within_horizon():
    r = simulate(RotorModel(), P, PolyDecay(3.0, 0.4, 2.0), t_end=0.05)
    assert not bool(r.launched[0]) and math.isnan(float(r.t_launch[0]))


def test_bad_step_raises():
    with pytest.raises(SimulationError, match="dt"):
        simulate(RotorModel(), P, PolyDecay(3.0, 0.1, 2.0), dt=0.0)


def test_simple_model_limit_force_option_clips_to_f_max():
    r = simulate(SimpleModel(limit_force=True), P, PolyDecay(5.47, 0.1, 2.0), dense=True)
    assert bool(r.command_clipped[0])
    assert float(r.trajectory.command[0].max()) <= P.actuator.f_max


@pytest.mark.slow
def test_compiled_step_matches_eager():
    prof = _profiles(B=16, seed=8)
    a = simulate(RotorModel(), P, prof)
    b = simulate(RotorModel(), P, prof, compile=True)
    assert torch.allclose(a.omega_launch, b.omega_launch, atol=1e-9, equal_nan=True)
    assert torch.allclose(a.t_launch, b.t_launch, atol=1e-12, equal_nan=True)
    assert torch.equal(a.mode_log, b.mode_log)


@pytest.mark.parametrize("model_cls", [SimpleModel, RotorModel])
def test_resets_follow_the_guard_name_not_its_column(model_cls):
    """The reset map selects by the fired guard's name: reordering the guard columns changes nothing."""
    class Reordered(model_cls):
        guard_specs = tuple(reversed(model_cls.guard_specs))

    assert Reordered().guard_index("spring_end") == len(model_cls.guard_specs) - 1
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "actuator.mass": 0.005})                       # slack line, rotor stops and sticks
    prof = _profiles(B=16, seed=9)
    a, b = simulate(model_cls(), q, prof), simulate(Reordered(), q, prof)
    assert a.launched.tolist() == b.launched.tolist()
    torch.testing.assert_close(b.t_launch, a.t_launch, rtol=0, atol=1e-12, equal_nan=True)
    torch.testing.assert_close(b.omega_launch, a.omega_launch, rtol=0, atol=1e-9, equal_nan=True)
    assert [a.modes(i) == b.modes(i) for i in range(prof.batch)] == [True] * prof.batch
