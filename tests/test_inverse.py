"""The inverse model: bounds by construction, training improves it, checkpoints, reachability, CLIs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from learned.inversion.network import InverseNet, ReachNet, load_inverse, switch_knots
from learned.residual.network import HybridRotorModel
from sysid import RotorModel, load_params
from sysid.control.seeds import _library_key
from sysid.control.shooting import ShootingProblem

ROOT = Path(__file__).resolve().parents[1]
BOX = (88.0, 104.0, 0.08, 0.14)  # a small box across the top of the reachable set (79.8-99 rad/s)


def _train(root: Path, extra: list[str]) -> Path:
    from learned.train_inverse import cli_main

    args = ["--trainer.default_root_dir", str(root), "--trainer.enable_progress_bar", "false",
            "--trainer.enable_model_summary", "false", "--model.box", json.dumps(list(BOX)),
            "--data.grid", "[6, 4]", "--data.samples_per_epoch", "32", "--data.batch_size", "16",
            "--data.val_targets", "8", "--data.progress", "false", "--model.warm_steps", "600",
            "--model.reach_steps", "600", "--model.hidden", "[32, 32]"] + extra
    cli = cli_main(args)
    ck = cli.trainer.checkpoint_callback
    return Path(ck.last_model_path or ck.best_model_path)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    return _train(tmp_path_factory.mktemp("inverse"), ["--trainer.max_epochs", "2"])


# ----------------------------------------------------------------------------- bounds by construction
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 1e3), w=st.floats(-1e4, 1e4), t=st.floats(-10, 10),
       parametrisation=st.sampled_from(["switch", "knots"]))
def test_knots_never_exceed_f_max(seed, scale, w, t, parametrisation):
    torch.manual_seed(seed)
    net = InverseNet(41, -3.0, 3.0, BOX, (16, 16), parametrisation).double()
    with torch.no_grad():
        for q in net.parameters():
            q.mul_(scale)                        # saturating weights: tanh hits +-1 exactly in floating point
    targets = torch.tensor([[w, t], [90.0, 0.1], [1e9, -1e9]], dtype=torch.float64)
    u = net(targets)
    assert torch.isfinite(u).all()
    assert float(u.max()) <= 3.0 and float(u.min()) >= -3.0


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match="lo < hi"):
        InverseNet(41, 3.0, -3.0)
    with pytest.raises(ValueError, match="target box"):
        ReachNet((90.0, 80.0, 0.1, 0.2))
    with pytest.raises(ValueError, match="n_knots"):
        InverseNet(1)
    with pytest.raises(ValueError, match="parametrisation"):
        InverseNet(41, parametrisation="spline")
    with pytest.raises(ValueError, match="switch family"):
        InverseNet(41, parametrisation="knots").switch_params(torch.zeros(1, 2, dtype=torch.float64))
    from learned.inversion.system import InverseSystem

    with pytest.raises(ValueError, match="family_grid"):
        InverseSystem(box=list(BOX), family_grid=[1, 50])


# ----------------------------------------------------------------------------- the switch family
def _outcome(knots: torch.Tensor):
    from sysid.model.profiles import Knots
    from sysid.solver.simulator import simulate

    p = load_params()
    r = simulate(RotorModel(), p.as_tensors(dtype=torch.float64), Knots(knots, 0.005), dt=1e-3, t_end=0.4, throw=False)
    full = r.launched & (r.theta_launch >= p.extensor.theta_k - 1e-6)
    return r.omega_launch.numpy(), r.t_launch.numpy(), full.numpy()


def test_switch_family_delay_shifts_the_launch_and_the_ramp_sets_the_rate():
    """Held at rest before release: a later switch launches later by as much, at the same rate;
    the return rate sets the launch rate monotonically across the whole full-stroke range."""
    a = torch.linspace(-1.0, 1.0, 21, dtype=torch.float64)
    s = torch.full_like(a, 0.02)
    u0 = switch_knots(s, a, 41, 0.005, -3.0, 3.0)
    u1 = switch_knots(s + 0.05, a, 41, 0.005, -3.0, 3.0)
    assert float(u0.max()) <= 3.0 and float(u0.min()) >= -3.0
    assert torch.all(u0[:, :4] == 3.0) and torch.allclose(u0[:, 5], torch.full_like(a, -3.0), atol=1e-9)  # held, dropped at s + 5 ms
    w0, t0, f0 = _outcome(u0)
    w1, t1, f1 = _outcome(u1)
    assert f0.all() and f1.all()                                         # every member launches at full stroke
    np.testing.assert_allclose(t1 - t0, 0.05, atol=1e-9)
    np.testing.assert_allclose(w1, w0, atol=1e-9)
    assert np.all(np.diff(w0[a.numpy() >= -0.8]) < 0)                    # faster return: slower launch
    assert w0[0] > 98.9 and w0[-1] < 80.0                                # spans 80-98.9 rad/s (the set: 79.8-99.0)


def test_warm_start_alone_hits_the_targets():
    """The switch network fitted to the family's simulated outcomes (no epoch through the simulator)
    already lands within 0.15 rad/s and 0.3 ms in the median, at full stroke."""
    from learned.inversion.family import family_table, fit_switch_net

    box = (80.0, 99.5, 0.06, 0.2)
    fam = family_table(RotorModel(), load_params(), box, 41, 0.005, -3.0, 3.0, (17, 81))
    tg = fam.targets(box)
    assert len(tg) > 500 and torch.all(tg[:, 0] >= 79.8) and torch.all(tg[:, 0] <= 99.0)
    torch.manual_seed(0)
    net = InverseNet(41, -3.0, 3.0, box, (32, 32), "switch").double()
    fit_switch_net(net, fam, tg, iterations=300)
    rng = np.random.default_rng(3)
    targets = np.column_stack([rng.uniform(81, 98, 40), rng.uniform(0.07, 0.19, 40)])
    with torch.no_grad():
        w, t, full = _outcome(net(torch.as_tensor(targets)))
    assert full.all()
    assert np.median(np.abs(w - targets[:, 0])) < 0.15 and np.median(np.abs(t - targets[:, 1])) < 3e-4


# ----------------------------------------------------------------------------- training helps
def test_trained_beats_untrained(trained, tmp_path):
    pol = load_inverse(trained)
    rng = np.random.default_rng(1)
    targets = np.column_stack([rng.uniform(89, 97, 12), rng.uniform(0.09, 0.13, 12)])
    fresh = InverseNet(pol.n_knots, -pol.f_max, pol.f_max, BOX, (32, 32)).double()

    def err(knots):
        o = pol.simulate(knots)
        ew = np.where(o["launched"], np.abs(o["omega_launch_rad_s"] - targets[:, 0]), 50.0)
        et = np.where(o["launched"], np.abs(o["t_launch_s"] - targets[:, 1]) / 1e-3, 50.0)
        return np.median(np.nan_to_num(ew, nan=50.0) + np.nan_to_num(et, nan=50.0))

    with torch.no_grad():
        untrained = fresh(torch.as_tensor(targets)).numpy()
    e_tr, e_un = err(pol.predict(targets)["knots_N"]), err(untrained)
    assert e_tr < 0.5 * e_un, (e_tr, e_un)
    assert e_tr < 6.0          # median |d omega| [rad/s] + |d t| [ms] after a warm start and 2 epochs


def test_unreachable_targets_are_flagged(trained):
    pol = load_inverse(trained)
    p = pol.predict(np.array([[103.0, 0.11], [120.0, 0.1], [60.0, 0.11], [92.0, 0.11]]))["p_reachable"]
    assert p[0] < 0.5, p                   # inside the box, above the fastest reachable rate
    assert p[1] == 0.0 and p[2] == 0.0     # outside the box: no claim
    assert p[3] > 0.5, p


# ----------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(trained):
    ck = torch.load(trained, map_location="cpu", weights_only=True)
    pol = load_inverse(trained)
    x = torch.tensor([[88.0, 0.1], [92.0, 0.12]], dtype=torch.float64)
    assert ck["hyper_parameters"]["parametrisation"] == "switch"
    net = InverseNet(41, -3.0, 3.0, BOX, (32, 32), "switch").double()
    net.load_state_dict({k[4:]: v for k, v in ck["state_dict"].items() if k.startswith("net.")})
    np.testing.assert_array_equal(pol.predict(x.numpy())["knots_N"], net(x).detach().numpy())
    assert pol.kind == "physics" and isinstance(pol.model, RotorModel)
    assert pol.params.to_dict() == load_params().to_dict()
    assert pol.n_knots == 41 and pol.knot_dt == 0.005 and len(pol.model_hash()) == 16


def test_hybrid_checkpoint_carries_the_residual(tmp_path):
    """An inverse model for the hybrid model stores the residual network's weights in its own checkpoint."""
    from learned.inversion.system import InverseSystem
    from learned.residual.system import ResidualSystem

    rs = ResidualSystem(hidden=[8])
    with torch.no_grad():
        rs.net.head.bias.fill_(0.3)                                 # a non-zero residual
    res_ck = tmp_path / "residual.ckpt"
    ck = {"state_dict": rs.state_dict(), "hyper_parameters": dict(rs.hparams)}
    rs.on_save_checkpoint(ck)                                        # what Lightning adds: the parameter set
    torch.save(ck, res_ck)
    sys_ = InverseSystem(hybrid=str(res_ck), box=list(BOX), hidden=[8], reach_hidden=[4])
    inv_ck = tmp_path / "inverse.ckpt"
    torch.save({"state_dict": sys_.state_dict(), "hyper_parameters": dict(sys_.hparams)}, inv_ck)
    res_ck.unlink()                                                  # the inverse checkpoint stands alone
    pol = load_inverse(inv_ck)
    assert pol.kind == "hybrid" and isinstance(pol.model, HybridRotorModel)
    x = torch.tensor([[0.8, 30.0, 0.0, 0.2]], dtype=torch.float64)
    np.testing.assert_allclose(pol.model.residual_force(x, torch.tensor([1.0], dtype=torch.float64)).numpy(),
                               rs.hybrid.residual_force(x, torch.tensor([1.0], dtype=torch.float64)).detach().numpy())
    # the hybrid model's shooting library is not the physics model's (same name, different fingerprint)
    p = load_params()
    assert _library_key(pol.model, p, 0.005, 41, 1e-3, 0.5) != _library_key(RotorModel(), p, 0.005, 41, 1e-3, 0.5)


def test_checkpoint_from_before_the_switch_family_loads(tmp_path):
    """A checkpoint without ``parametrisation`` in its hyperparameters is a per-knot network."""
    from learned.inversion.system import InverseSystem

    sys_ = InverseSystem(box=list(BOX), hidden=[8], reach_hidden=[4], parametrisation="knots")
    hp = {k: v for k, v in dict(sys_.hparams).items() if k not in ("parametrisation", "family_grid")}
    path = tmp_path / "old.ckpt"
    torch.save({"state_dict": sys_.state_dict(), "hyper_parameters": hp}, path)
    pol = load_inverse(path)
    assert pol.net.parametrisation == "knots"
    x = np.array([[90.0, 0.1], [95.0, 0.12]])
    np.testing.assert_array_equal(pol.predict(x)["knots_N"], sys_.net(torch.as_tensor(x)).detach().numpy())


def test_not_an_inverse_checkpoint(tmp_path):
    from sysid import InputError

    bad = tmp_path / "x.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"lr": 1.0}}, bad)
    with pytest.raises(InputError, match="not a checkpoint of the inverse model"):
        load_inverse(bad)
    (tmp_path / "junk.ckpt").write_text("not a zip")
    with pytest.raises(InputError, match="weights_only=True"):
        load_inverse(tmp_path / "junk.ckpt")
    with pytest.raises(InputError, match="does not exist"):
        load_inverse(tmp_path / "missing.ckpt")


def test_resume_skips_the_warm_start(trained, tmp_path):
    ck = torch.load(trained, map_location="cpu", weights_only=True)
    assert bool(ck["state_dict"]["warm_done"])


# ----------------------------------------------------------------------------- warm-started shooting
def test_warm_start_without_library(trained):
    pol = load_inverse(trained)
    targets = np.array([[88.0, 0.1], [92.0, 0.12]])
    knots = pol.predict(targets)["knots_N"]
    r = ShootingProblem(pol.model, pol.params, targets, initial_knots=knots, library_first=False).solve()
    assert r.converged.all()
    assert r.info["library_size"] == 0 or r.attempts.max() > 1     # the library is touched only for failures


# ----------------------------------------------------------------------------- CLIs
def _run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_inverse_cli_json(trained):
    r = _run("learned.inverse", "--checkpoint", str(trained), "--target", "90", "0.11", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["knots_N"]) == 41 and out["knot_dt_s"] == 0.005
    assert max(abs(v) for v in out["knots_N"]) <= 3.0
    assert out["predicted_reachable"] is True
    o = out["outcome"]
    assert o["launched"] and abs(o["error_omega_rad_s"]) < 5 and abs(o["error_t_s"]) < 0.01
    # the same knots re-simulated by the physics CLI give the same outcome
    knots = ",".join(repr(v) for v in out["knots_N"])
    s = _run("sysid.simulate", "--model", "rotor", "--knots", knots, "--knot-dt", "0.005")
    assert s.returncode == 0, s.stderr
    sim = json.loads(s.stdout)
    assert abs(sim["omega_launch_rad_s"] - o["omega_launch_rad_s"]) < 1e-6
    assert abs(sim["t_launch_s"] - o["t_launch_s"]) < 1e-9


@pytest.mark.parametrize("args, message", [
    (["--target", "-5", "0.1"], "OMEGA must be > 0"),
    (["--target", "90", "nan"], "T_LAUNCH"),
    (["--target", "90"], "--target"),
])
def test_inverse_cli_bad_input(trained, args, message):
    r = _run("learned.inverse", "--checkpoint", str(trained), *args)
    assert r.returncode == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_inverse_cli_missing_checkpoint(tmp_path):
    r = _run("learned.inverse", "--checkpoint", str(tmp_path / "none.ckpt"), "--target", "90", "0.1")
    assert r.returncode == 2 and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_compare_inverse_small_grid(trained, tmp_path):
    out = tmp_path / "cmp"
    r = _run("learned.compare_inverse", "--checkpoint", str(trained), "--grid", "89", "96", "2", "0.09", "0.13", "2",
             "--out", str(out), "--no-progress", "--per-target", "2")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    # cold and warm, batched and one at a time (library cached and cleared), are reported side by side
    pt = rep["warm_start"]["per_target"]
    assert pt["n"] == 2 and {"speedup_cached", "speedup_fresh"} <= pt.keys()
    for key in ("cold_cached", "warm_cached", "cold_fresh", "warm_fresh"):
        assert pt[key]["median_s"] > 0 and pt[key]["converged"] <= 2
    assert pt["cold_fresh"]["library_built"] == 2 and pt["cold_cached"]["library_built"] == 0
    calls = rep["warm_start"]["calls"]
    assert calls["cold"]["passes"] >= 1 and calls["cold"]["jacobian"] >= calls["cold"]["passes"]
    assert rep["warm_start"]["speedup"] == pytest.approx(rep["shooting"]["solve_time_s"] / rep["warm_start"]["solve_time_s"])
    assert rep["n_targets"] == 4 and rep["n_reachable"] == 4
    # timings are reported, not asserted (machines are noisy)
    assert {"inference_time_per_target_s", "shooting_time_per_target_s", "ratio_shooting_over_inference"} <= rep["timing"].keys()
    assert set(rep["criteria"]) >= {"median_abs_domega_rad_s", "p95_abs_dt_s", "warm_speedup"}
    assert (out / "errors.png").stat().st_size > 1000 and (out / "targets.csv").read_text().count("\n") == 5
    again = _run("learned.compare_inverse", "--checkpoint", str(trained), "--grid", "89", "96", "2", "0.09", "0.13", "2",
                 "--out", str(out))
    assert again.returncode == 2 and "exists" in again.stderr


def test_compare_inverse_bad_grid(trained, tmp_path):
    r = _run("learned.compare_inverse", "--checkpoint", str(trained), "--grid", "94", "86", "2", "0.09", "0.13", "2",
             "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "W_HI must be >= W_LO" in r.stderr and not (tmp_path / "x").exists()
