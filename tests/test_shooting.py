"""Direct single shooting (:mod:`sysid.control.shooting`, ``python -m sysid.shoot``) and the reachable set.

Real behaviour, not stored outputs: a reachable target is hit within 0.5 rad/s and 1 ms and the
command-line simulator reproduces the result from the printed knots; an unreachable target comes
back as its closest point with ``converged: false``; the optimizer's gradients agree with central
finite differences; the boundary search finds the ends described in docs/physics.md and certifies them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import sysid
from sysid._cli import run_cli
from sysid.control.reachable import reachable_set
from sysid.shoot import main
from sysid._threads import torch_threads
from sysid.control.evaluation import evaluate_knots
from sysid.control.seeds import build_library, step_library, time_shift
from sysid.control.shooting import ShootingProblem, solve_shooting

REPO = Path(__file__).resolve().parents[1]
K = 41


@pytest.fixture(autouse=True)
def _one_thread():
    """The batched tensors are small: one intra-op thread (restored after each test)."""
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def rotor():
    return sysid.RotorModel()


def test_shoot_reachable_target_cli_json_and_resimulation(tmp_path, capsys):
    """``--target 90 0.1 --json`` converges; ``python -m sysid.simulate --knots`` reproduces it to 1e-6."""
    with pytest.raises(SystemExit) as exc:
        run_cli(main, ["--model", "rotor", "--target", "90", "0.1", "--json", "--no-progress"])
    assert exc.value.code == 0
    row = json.loads(capsys.readouterr().out)
    for key in ("target", "achieved", "knots_N", "knot_dt_s", "converged", "solve_time_s", "peak_tension_N",
                "min_tension_N"):
        assert key in row
    assert row["converged"] is True and row["full_stroke"] is True
    ach = row["achieved"]
    assert abs(ach["omega_launch_rad_s"] - 90.0) <= 0.5 and abs(ach["t_launch_s"] - 0.1) <= 1e-3
    knots = np.array(row["knots_N"])
    assert knots.shape == (K,) and row["knot_dt_s"] == 0.005
    assert np.all(knots >= -3.0) and np.all(knots <= 3.0)
    assert row["min_tension_N"] > 0.0
    proc = subprocess.run([sys.executable, "-m", "sysid.simulate", "--model", "rotor", "--knots",
                           ",".join(repr(v) for v in row["knots_N"]), "--knot-dt", "0.005"],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    sim = json.loads(proc.stdout)
    assert sim["omega_launch_rad_s"] == pytest.approx(ach["omega_launch_rad_s"], abs=1e-6)
    assert sim["t_launch_s"] == pytest.approx(ach["t_launch_s"], abs=1e-6)
    assert sim["peak_tension_N"] == pytest.approx(row["peak_tension_N"], abs=1e-6)


def test_shoot_unreachable_target_returns_closest_point(rotor, params):
    """120 rad/s is above the reachable maximum (~99 rad/s): not an error, converged false, the distance."""
    r = solve_shooting(rotor, params, [120.0, 0.1], restarts=1)
    assert not r.success and not r.converged[0]
    assert r.launched[0] and r.full_stroke[0]
    assert r.omega[0] == pytest.approx(98.97, abs=0.1)      # the closest point: the top of the set
    assert abs(r.error_t[0]) < 1e-3
    assert r.distance[0] == pytest.approx(np.hypot(r.error_omega[0], r.error_t[0] / 1e-3))
    assert r.distance[0] > 20.0
    row = r.row(0)
    assert row["converged"] is False and row["distance"] > 20.0
    assert r.min_tension[0] > 0.0 and np.min(r.knots[0]) == -3.0  # high omega: commanded -3 N, line taut


def test_shoot_batch_of_targets_converges_within_bounds(rotor, params):
    """Several targets in one batched solve, including both ends of the launch-rate range."""
    targets = [[81.0, 0.09], [88.0, 0.07], [95.0, 0.15], [98.7, 0.12]]
    r = ShootingProblem(rotor, params, targets).solve()
    assert r.converged.all(), (r.omega, r.t_launch)
    assert np.all(np.abs(r.error_omega) <= 0.5) and np.all(np.abs(r.error_t) <= 1e-3)
    assert np.all(r.knots >= -3.0) and np.all(r.knots <= 3.0)
    assert r.knots.shape == (4, K) and r.full_stroke.all()
    # the batched re-simulation is what a one-row simulation gives
    one = evaluate_knots(rotor, params, torch.as_tensor(r.knots[2:3]), 0.005)
    assert float(one.omega[0]) == pytest.approx(r.omega[2], abs=1e-9)
    assert float(one.t[0]) == pytest.approx(r.t_launch[2], abs=1e-12)


def test_shoot_gradients_agree_with_finite_differences(rotor, params):
    """d omega / du and d t / du (autograd through events) against central differences."""
    tk = np.arange(K) * 0.005
    # +3 N, a ramp through the release level to -1.5 N, then a slow rise: interior knots everywhere
    u = np.interp(tk, [0.0, 0.04, 0.06, 0.2], [2.9, 2.9, -1.5, 1.0])
    ev = evaluate_knots(rotor, params, torch.as_tensor(u[None]), 0.005, jacobian=True)
    Jw, Jt = ev.J_omega.numpy()[0], ev.J_t.numpy()[0]
    assert np.abs(Jw).max() > 0.1 and np.abs(Jt).max() > 1e-4
    h = 1e-5
    idx = [7, 8, 9, 11, 14]
    X = np.repeat(u[None], 2 * len(idx), axis=0)
    for q, k in enumerate(idx):
        X[2 * q, k] += h
        X[2 * q + 1, k] -= h
    fd = evaluate_knots(rotor, params, torch.as_tensor(X), 0.005)
    w, t = fd.omega.numpy(), fd.t.numpy()
    for q, k in enumerate(idx):
        dw = (w[2 * q] - w[2 * q + 1]) / (2 * h)
        dt = (t[2 * q] - t[2 * q + 1]) / (2 * h)
        assert Jw[k] == pytest.approx(dw, rel=2e-3, abs=2e-3), k
        assert Jt[k] == pytest.approx(dt, rel=2e-3, abs=2e-6), k


def test_shoot_fizzle_branch_only_when_allowed(rotor, params):
    """A slow launch (5 rad/s) exists only on the fizzle branch (theta < theta_k)."""
    r_fz = solve_shooting(rotor, params, [5.0, 0.1], full_stroke=False, restarts=1)
    assert r_fz.converged[0] and not r_fz.full_stroke[0]
    assert r_fz.theta_launch[0] < float(params.extensor.theta_k)
    r_full = solve_shooting(rotor, params, [5.0, 0.1], restarts=0, continuation=False, max_iter=5)
    assert not r_full.converged[0] and r_full.full_stroke[0] and r_full.omega[0] > 79.0


def test_reachable_boundary_at_one_launch_time(rotor, params):
    """At t = 0.1 s the full-stroke set spans ~79.8-99.0 rad/s (docs/physics.md), certified first-order optimal."""
    rs = reachable_set(rotor, params, [0.1], fizzle=False, extend=False, continuation_rounds=0, max_iter=12)
    assert rs.omega_min[0] == pytest.approx(79.79, abs=0.05)
    assert rs.omega_max[0] == pytest.approx(98.96, abs=0.05)
    assert abs(rs.t_at_min[0] - 0.1) < 2e-4 and abs(rs.t_at_max[0] - 0.1) < 2e-4
    assert rs.gain_min[0] < 0.02 and rs.gain_max[0] < 0.02          # no first-order gain left
    assert rs.tension_min_at_max[0] > 0.5                            # line taut although -3 N is commanded
    assert np.min(rs.knots_max[0]) == -3.0
    assert rs.t_fastest == pytest.approx(0.0421, abs=5e-4)           # the fastest stroke
    assert rs.contains(90.0, 0.1) and not rs.contains(101.0, 0.1) and not rs.contains(90.0, 0.03)


def test_library_and_time_shift():
    knots, spec = step_library(-3.0, 3.0, 2.616, 0.005, K)
    assert knots.shape[1] == K and knots.shape[0] == spec.shape[0]
    assert knots.min() >= -3.0 and knots.max() <= 3.0
    row = knots[100]
    back = time_shift(time_shift(row[None], [0.01], 0.005, fill=3.0), [-0.01], 0.005)[0]
    assert np.allclose(back[:-2], row[:-2])
    assert time_shift(row[None], [0.01], 0.005, fill=3.0)[0, 0] == 3.0


def test_secant_steps_and_exact_jacobians_reach_the_same_targets(rotor, params):
    """Secant (Broyden) updates between exact Jacobians change the path, not what a converged target means."""
    targets = [[84.0, 0.08], [92.0, 0.11], [97.0, 0.17]]
    for secant in (True, False):
        p = ShootingProblem(rotor, params, targets, secant=secant)
        out = p.iterate(p.library().knots[p.seeds(p.library(), np.arange(3), 1)[:, 0]], np.arange(3))
        assert out["n_jacobian_calls"] >= 1 and out["n_trial_calls"] >= 1
        r = p.solve()
        assert r.converged.all()
        assert np.all(np.abs(r.error_omega) <= 0.5) and np.all(np.abs(r.error_t) <= 1e-3)
        # the reported outcome is the final re-simulation of the returned knots
        again = evaluate_knots(rotor, params, torch.as_tensor(r.knots), 0.005)
        np.testing.assert_allclose(again.omega.numpy(), r.omega, atol=1e-9)
        np.testing.assert_allclose(again.t.numpy(), r.t_launch, atol=1e-12)


def test_failed_warm_start_falls_back_to_the_library_in_the_same_pass(rotor, params, monkeypatch):
    """A warm start that cannot launch (the leg held throughout) is replaced by its nearest library
    seed inside the first pass: no restart pass, and the abandoned start is counted as an attempt."""
    passes = []
    orig = ShootingProblem.iterate

    def counting(self, *a, **k):
        passes.append(k.get("desc", a[3] if len(a) > 3 else None))
        return orig(self, *a, **k)

    monkeypatch.setattr(ShootingProblem, "iterate", counting)
    targets = np.array([[90.0, 0.1], [95.0, 0.14]])
    held = np.full((2, K), 3.0)                       # +f_max: never released, never launches
    r = ShootingProblem(rotor, params, targets, initial_knots=held, library_first=False).solve()
    assert r.converged.all() and passes == ["shooting"]
    assert np.all(r.attempts == 2) and r.info["library_size"] > 0
    assert np.all(np.abs(r.error_omega) <= 0.5) and np.all(np.abs(r.error_t) <= 1e-3)
    # the reported call counts are the passes' own: the first with gradients, then the fallback's refresh
    assert r.info["n_passes"] == 1 and r.info["n_jacobian_calls"] >= 2 and r.info["n_trial_calls"] >= 1


def test_library_is_cached(rotor, params):
    a = build_library(rotor, params, 0.005, K)
    b = build_library(rotor, params, 0.005, K)
    assert a is b and a.launched.mean() > 0.9


def test_problem_rejects_bad_input(rotor, params):
    with pytest.raises(ValueError, match="shape"):
        ShootingProblem(rotor, params, [[90.0, 0.1, 1.0]])
    with pytest.raises(ValueError, match="omega must be > 0"):
        ShootingProblem(rotor, params, [-1.0, 0.1])
    with pytest.raises(ValueError, match="t_launch must be > 0"):
        ShootingProblem(rotor, params, [90.0, 0.0])
    with pytest.raises(ValueError, match="multiple of the knot interval"):
        ShootingProblem(rotor, params, [90.0, 0.1], horizon=0.2013)
    with pytest.raises(TypeError):
        solve_shooting(rotor, params, [90.0, 0.1], colour="blue")


BAD = {
    "target_unparsable": (["--target", "fast", "0.1"], "--target: OMEGA must be a number"),
    "target_negative_t": (["--target", "90", "-0.1"], "--target: T_LAUNCH must be > 0"),
    "target_zero_omega": (["--target", "0", "0.1"], "--target: OMEGA must be > 0"),
    "target_inf": (["--target", "inf", "0.1"], "--target: OMEGA must be finite"),
    "target_one_value": (["--target", "90"], "--target: expected 2 arguments"),
    "grid_reversed": (["--grid", "90", "80", "3", "0.1", "0.2", "3", "--out", "o"], "--grid: W_HI must be >= W_LO"),
    "grid_count": (["--grid", "80", "90", "0", "0.1", "0.2", "3", "--out", "o"], "--grid: NW must be between"),
    "grid_t_zero": (["--grid", "80", "90", "3", "0", "0.2", "3", "--out", "o"], "--grid: T_LO must be > 0"),
    "grid_no_out": (["--grid", "80", "90", "3", "0.1", "0.2", "3"], "--grid needs --out"),
    "horizon": (["--target", "90", "0.1", "--horizon", "0.2013"], "multiple of the knot interval"),
    "knot_dt": (["--target", "90", "0.1", "--knot-dt", "-1"], "--knot-dt must be > 0"),
    "both": (["--target", "90", "0.1", "--grid", "80", "90", "3", "0.1", "0.2", "3"], "not allowed with"),
    "set": (["--target", "90", "0.1", "--set", "leg.colour=1"], "--set: unknown parameter"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_shoot_cli_bad_input_exit_2_one_line(name, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, fragment = BAD[name]
    with pytest.raises(SystemExit) as exc:
        run_cli(main, argv + ["--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and fragment in err, err
    assert list(tmp_path.iterdir()) == []


def test_shoot_cli_bad_input_subprocess():
    proc = subprocess.run([sys.executable, "-m", "sysid.shoot", "--target", "90", "soon"], capture_output=True,
                          text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == "error: --target: T_LAUNCH must be a number, got 'soon'\n"


def test_shoot_cli_small_map(tmp_path, capsys):
    """A 2 x 2 map: targets.csv/png and summary.json (reachable set off to keep the test short)."""
    out = tmp_path / "map"
    with pytest.raises(SystemExit) as exc:
        run_cli(main, ["--grid", "84", "92", "2", "0.1", "0.12", "2", "--out", str(out), "--reachable", "off",
                       "--no-progress"])
    assert exc.value.code == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["summary.json", "targets.csv", "targets.png"]
    lines = (out / "targets.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].split(",")[:4] == ["target_omega_rad_s", "target_t_launch_s",
                                                           "omega_launch_rad_s", "t_launch_s"]
    assert lines[0].split(",")[-1] == "knot_40_N"
    s = json.loads((out / "summary.json").read_text())
    assert s["n_targets"] == 4 and s["n_converged"] == 4


def test_chunked_gauss_newton_solves_match_one_batch(rotor, params, monkeypatch):
    """The damped systems are solved in chunks of rows (memory); the iterates must not change."""
    targets = np.array([[85.0, 0.08], [92.0, 0.12], [98.0, 0.15]])
    one = ShootingProblem(rotor, params, targets).solve()
    monkeypatch.setattr(ShootingProblem, "_SOLVE_ROWS", 1)
    chunked = ShootingProblem(rotor, params, targets).solve()
    assert np.array_equal(one.knots, chunked.knots) and np.array_equal(one.iterations, chunked.iterations)
    assert one.converged.all()
