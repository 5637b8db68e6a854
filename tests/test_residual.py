"""The hybrid (physics + residual network) model and its training (issue 6, parts 1-2)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
import yaml

from learned.residual.data import TrialDataModule, collate_trials
from learned.residual.network import HybridRotorModel, ResidualNet
from learned.residual.system import ResidualSystem
from sysid.solver.dense import sample_trajectory
from sysid._errors import ConfigError
from sysid.model.params import load_params
from sysid.model.profiles import batch_profile
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

ROOT = Path(__file__).resolve().parents[1]
# fast, slow and knot profiles of the bundled set: p01, p05, p08, k01, k02, k09
PROFILES = [V1_PROFILES[i] for i in (0, 4, 7, 10, 11, 18)]


def _random_net(seed: int = 1, std: float = 0.5) -> ResidualNet:
    torch.manual_seed(seed)
    net = ResidualNet((16, 16)).double()
    torch.nn.init.normal_(net.head.weight, std=std)
    torch.nn.init.normal_(net.head.bias, std=std)
    return net


def _prof():
    return batch_profile([p.spec for p in PROFILES])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 3-profile x 2-trial virtual-rig dataset (low-speed friction on) and its rig run."""
    params = load_params()
    run = run_rig(params, [V1_PROFILES[i] for i in (0, 11, 1)], 2, seed=11, settings=RigSettings())
    root = tmp_path_factory.mktemp("tiny") / "data"
    write_dataset(root, run)
    return root, run


# ---------------------------------------------------------------------------- the model
def test_zero_network_is_the_physics_model_exactly(params):
    net = ResidualNet().double()
    with torch.no_grad():
        a = simulate(RotorModel(), params, _prof(), dense=True, t_end=0.3)
        b = simulate(HybridRotorModel(net), params, _prof(), dense=True, t_end=0.3)
    assert torch.equal(a.trajectory.x, b.trajectory.x)
    assert torch.equal(a.trajectory.t, b.trajectory.t)
    assert torch.equal(a.t_launch, b.t_launch) and torch.equal(a.omega_launch, b.omega_launch)
    assert torch.equal(a.mode_log, b.mode_log)
    # with gradients on, the located events get an IFT step: equal to round-off
    c = simulate(HybridRotorModel(net), params, _prof(), dense=True, t_end=0.3)
    assert torch.allclose(c.omega_launch, a.omega_launch, rtol=0, atol=1e-9)


def test_residual_is_bounded_and_vanishes_at_rest_and_high_speed():
    net = _random_net(std=3.0)
    n = 2000
    th = torch.rand(n) * 2 + 0.2
    om = torch.randn(n) * 50
    u = torch.rand(n) * 6 - 3
    v = torch.linspace(-4.0, 4.0, n)
    r = net(th, om, v, u)
    assert bool((r.abs() < net.f_scale).all())
    assert float(r.detach().abs().max()) > 0.1                                # the random net is not trivial
    assert torch.equal(net(th, om, torch.zeros(n), u), torch.zeros(n))   # rest: physics' static friction rules
    fast = net(th, om, torch.full((n,), 6.0), u)
    assert float(fast.abs().max()) < 1e-12 * net.f_scale + 3.0 * torch.exp(torch.tensor(-36.0)).item()


def test_residual_features_exclude_time_and_trial():
    net = ResidualNet()
    assert net.n_features == 4 and net.body[0].in_features == 4


def test_gradient_reaches_the_network_through_events(params):
    net = _random_net(std=0.3)
    model = HybridRotorModel(net)
    res = simulate(model, params, _prof(), t_end=0.3)
    assert bool(res.launched.all())
    loss = res.omega_launch.sum() + 10 * res.t_launch.sum()
    loss.backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and bool(torch.isfinite(g).all()) for g in grads)
    assert float(net.head.bias.grad.abs()) > 0
    # central difference on the head bias (the launch time is a located event)
    h = 1e-5
    with torch.no_grad():
        vals = []
        for s in (1, -1):
            net.head.bias += s * h
            r = simulate(model, params, _prof(), t_end=0.3)
            vals.append(float(r.omega_launch.sum() + 10 * r.t_launch.sum()))
            net.head.bias -= s * h
    fd = (vals[0] - vals[1]) / (2 * h)
    assert float(net.head.bias.grad) == pytest.approx(fd, rel=1e-3, abs=1e-6)


def test_constraints_hold_with_a_random_network(params):
    net = _random_net(std=0.8)
    model = HybridRotorModel(net)
    with torch.no_grad():
        res = simulate(model, params, _prof(), dense=True, t_end=0.3)
    tr = res.trajectory
    v = tr.valid
    f_max = float(params.actuator.f_max)
    assert float(tr.command[v].abs().max()) <= f_max + 1e-12          # the command is clipped
    taut = model.is_taut(tr.mode) & v
    assert float(tr.tension[taut].min()) >= -1e-6                       # tension >= 0 (slack guard)
    assert float(res.min_tension.nan_to_num(0.0).min()) >= -1e-6
    # launched rows end in post at the launch; the leg decelerates there (launch rule) or the spring ended
    for i in range(res.batch):
        if bool(res.launched[i]):
            assert res.modes(i)[-1][0] == "post"
    # the random net changes the outcome (it is not a no-op)
    with torch.no_grad():
        ref = simulate(RotorModel(), params, _prof(), t_end=0.3)
    assert float((ref.omega_launch - res.omega_launch).abs().max()) > 1e-3


def test_interpolation_matches_dense_points(params):
    with torch.no_grad():
        res = simulate(RotorModel(), params, _prof(), dense=True, t_end=0.3)
    tr = res.trajectory
    i = 0
    v = tr.valid[i]
    t, x = tr.t[i][v], tr.x[i][v]
    keep = torch.cat([t[1:] > t[:-1], torch.tensor([True])])
    t, x = t[keep], x[keep]
    tq = t[1:-1].expand(tr.t.shape[0], -1).contiguous()
    th, om = sample_trajectory(tr, tq, float(params.leg.theta0))
    assert torch.allclose(th[i], x[1:-1, 0], atol=1e-9)
    assert torch.allclose(om[i], x[1:-1, 1], atol=1e-9)
    before, _ = sample_trajectory(tr, torch.full_like(tq, -1.0), float(params.leg.theta0))
    assert torch.allclose(before, torch.full_like(before, float(params.leg.theta0)))


# ---------------------------------------------------------------------------- data
def test_datamodule_splits_by_profile_and_estimates_offsets(tiny):
    root, run = tiny
    dm = TrialDataModule(dataset=str(root), val_fraction=0.34, split_seed=0)
    dm.setup("fit")
    tr_p = {it["profile_id"] for it in dm.train_items_}
    va_p = {it["profile_id"] for it in dm.val_items_}
    assert tr_p and va_p and not (tr_p & va_p)
    assert sorted(va_p) == dm.val_profiles_
    true = {t.trial_id: t.trigger_offset_s for t in run.trials}
    for tid, off in dm.offsets_.items():
        # onset-based: the plain physics turns faster than the rig (low-speed friction): a bias of a few ms
        assert off == pytest.approx(true[tid], abs=6e-3)
    batch = next(iter(dm.train_dataloader()))
    assert batch["t"].shape == batch["theta"].shape == batch["mask_theta"].shape
    assert len(batch["specs"]) == batch["t"].shape[0]
    with pytest.raises(ValueError, match="val_fraction"):
        TrialDataModule(dataset=str(root), val_fraction=1.0)
    with pytest.raises(ValueError, match="split must be 'random' or 'stratified'"):
        TrialDataModule(dataset=str(root), split="by_trial")


def test_stratified_split_holds_out_one_profile_per_launch_speed_stratum(tiny):
    """Profiles sorted by recorded launch speed, cut into n_val strata, one held out from each."""
    from sysid.data.dataset import load_dataset
    from sysid.data.preprocess import process_trials

    root, _ = tiny
    kin, _ = process_trials(load_dataset(root).trials)
    speed = {}
    for k in kin:
        if k.launched:
            speed.setdefault(k.profile_id, []).append(k.omega_launch_rad_s)
    order = sorted(speed, key=lambda q: float(np.median(speed[q])))
    assert len(order) == 3
    for seed in range(4):
        dm = TrialDataModule(dataset=str(root), val_fraction=0.5, split="stratified", split_seed=seed)
        dm.setup("fit")
        # 2 strata: the two slowest profiles, the fastest alone: it is always held out, with one of the others
        assert len(dm.val_profiles_) == 2 and order[2] in dm.val_profiles_
        assert sorted(dm.train_profiles_ + dm.val_profiles_) == sorted(order)


def test_cosine_schedule_and_bad_schedule(tiny, tmp_path):
    with pytest.raises(ValueError, match="lr_schedule must be constant or cosine"):
        ResidualSystem(hidden=[4], lr_schedule="step")
    with pytest.raises(ConfigError, match="friction_law=bogus: 'friction.law' must be one of"):
        ResidualSystem(hidden=[4], friction_law="bogus")
    assert ResidualSystem(hidden=[4], friction_law="stribeck").params.friction.law.name == "stribeck"
    assert ResidualSystem(hidden=[4]).params.friction.law.name == "coulomb"
    root, _ = tiny
    model = ResidualSystem(hidden=[4], lr=1e-3, lr_schedule="cosine")
    tr = _trainer(tmp_path, max_epochs=2, num_sanity_val_steps=0, limit_train_batches=1, limit_val_batches=0)
    tr.fit(model, datamodule=TrialDataModule(dataset=str(root), val_fraction=0.34))
    assert tr.optimizers[0].param_groups[0]["lr"] == pytest.approx(1e-3 / 20)   # annealed to lr / 20 at the last epoch


# ---------------------------------------------------------------------------- training
def _trainer(tmp_path, **kw):
    return L.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                     enable_model_summary=False, default_root_dir=str(tmp_path), **kw)


def test_fast_dev_run(tiny, tmp_path):
    root, _ = tiny
    dm = TrialDataModule(dataset=str(root), val_fraction=0.34)
    _trainer(tmp_path, fast_dev_run=True).fit(ResidualSystem(hidden=[8]), datamodule=dm)


def test_short_training_lowers_the_training_loss(tiny, tmp_path):
    """The rig's low-speed friction is a kinetic rotor force the network can represent."""
    root, run = tiny
    L.seed_everything(0)
    # the rig's own trigger offsets, in a fit report: what is left is model error (no offset search)
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"offsets_s": {t.trial_id: t.trigger_offset_s for t in run.trials}}))
    dm = TrialDataModule(dataset=str(root), val_fraction=0.34, fit_report=str(report))
    dm.setup("fit")
    assert all(dm.offsets_[t.trial_id] == t.trigger_offset_s for t in run.trials if t.trial_id in dm.offsets_)
    model = ResidualSystem(hidden=[16, 16], lr=3e-3, offset_search_s=0.0)
    tr = _trainer(tmp_path, max_epochs=8, num_sanity_val_steps=0, gradient_clip_val=1.0)
    before = tr.validate(model, dataloaders=dm.train_dataloader(), verbose=False)[0]["val/loss"]
    assert before > 0
    tr.fit(model, datamodule=dm)
    after = tr.validate(model, dataloaders=dm.train_dataloader(), verbose=False)[0]["val/loss"]
    print(f"train-set loss {before:.4g} -> {after:.4g}")
    assert after < 0.9 * before


def test_cli_trains_checkpoints_and_resumes(tiny, tmp_path):
    root, _ = tiny
    out = tmp_path / "run"
    # a params.yaml as sysid.fit writes it
    physics = tmp_path / "params.yaml"
    fitted = load_params().replace(**{"actuator.damping": 6.0})
    physics.write_text("# fitted by python -m sysid.fit\n" + yaml.safe_dump(fitted.to_dict(), sort_keys=False))
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    base = [sys.executable, "-m", "learned.train", "--data.dataset", str(root), "--model.physics",
            str(physics), "--model.hidden", "[8]", "--trainer.default_root_dir", str(out),
            "--trainer.enable_progress_bar", "false"]
    r = subprocess.run(base + ["--trainer.max_epochs", "1"], cwd=tmp_path, env=env, capture_output=True, text=True, check=False,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    ckpts = sorted(out.rglob("*.ckpt"))
    assert ckpts, f"no checkpoint under {out}"
    last = next(p for p in ckpts if p.name == "last.ckpt")
    ck = torch.load(last, weights_only=True)
    assert ck["epoch"] == 0 and ck["hyper_parameters"]["hidden"] == [8]
    assert ck["hyper_parameters"]["physics"] == str(physics)
    assert ck["datamodule_hyper_parameters"]["physics"] == str(physics)      # linked to --data.physics
    # the parameter set itself (after the config's friction_law override): the checkpoint stands alone
    law = ck["hyper_parameters"]["friction_law"]
    assert ck["physics_params"] == fitted.replace(**{"friction.law": law or fitted.friction.law}).to_dict()
    model = ResidualSystem(**{k: v for k, v in ck["hyper_parameters"].items() if not k.startswith("_")})
    model.load_state_dict(ck["state_dict"])
    assert list(out.rglob("config.yaml")) and list(out.rglob("metrics.csv"))
    # resume from the checkpoint for one more epoch
    r = subprocess.run(base + ["--trainer.max_epochs", "2", "--ckpt_path", str(last)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, check=False, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert max(torch.load(p, weights_only=True)["epoch"] for p in out.rglob("last*.ckpt")) == 1


def test_default_config_validates_both_regimes_of_the_bundled_data():
    """configs/residual.yaml's split of datasets/virtual-rig-v2 holds out >= 2 profiles below 80 rad/s and >= 2 above."""
    import yaml

    from learned.residual.data import resolve_path

    cfg = yaml.safe_load(resolve_path("configs/residual.yaml").read_text())
    data = {k: v for k, v in cfg["data"].items() if k in ("dataset", "split", "val_fraction", "split_seed")}
    assert data["dataset"] == "datasets/virtual-rig-v2"
    dm = TrialDataModule(physics=cfg["model"]["physics"], friction_law=cfg["model"].get("friction_law"), **data)
    dm.setup("fit")
    speed = {q: [] for q in dm.train_profiles_ + dm.val_profiles_}
    from sysid.data.dataset import load_dataset
    from sysid.data.preprocess import process_trials

    kin, _ = process_trials(load_dataset(resolve_path(data["dataset"])).trials)
    for k in kin:
        if k.launched and k.profile_id in speed:
            speed[k.profile_id].append(k.omega_launch_rad_s)
    low = [p for p in dm.val_profiles_ if np.median(speed[p]) < 80.0]
    assert len(low) >= 2 and len(dm.val_profiles_) - len(low) >= 2, (dm.val_profiles_, low)
    assert not set(dm.val_profiles_) & set(dm.train_profiles_)


def test_launch_rate_term_and_its_gradient(tiny):
    """The optional launch-rate term: recorded hinge-fit launch rate against the simulated launch event,
    differentiable through the event time (autograd against central finite differences)."""
    root, _ = tiny
    dm = TrialDataModule(dataset=str(root), val_fraction=0.34)
    dm.setup("fit")
    batch = collate_trials(dm.train_items_)
    with pytest.raises(ValueError, match="launch_weight"):
        ResidualSystem(hidden=[4], launch_weight=-1.0)
    system = ResidualSystem(hidden=[16, 16], launch_weight=1.0, f_scale=1.0)
    torch.manual_seed(3)
    torch.nn.init.normal_(system.net.head.weight, std=0.3)
    bias = system.net.head.bias

    def term():
        res, _ = system.simulate_batch(batch, dense=False)
        e, hit = system.launch_rate_error(res, batch)
        assert bool(hit.all())
        return system._rho(e / system.hparams.rate_scale).sum()

    val = term()
    g, = torch.autograd.grad(val, bias)
    h = 1e-5
    with torch.no_grad():
        bias += h
        up = float(term())
        bias -= 2 * h
        down = float(term())
        bias += h
    fd = (up - down) / (2 * h)
    assert float(val) > 0 and abs(float(g[0])) > 1e-6
    assert float(g[0]) == pytest.approx(fd, rel=1e-4, abs=1e-8)


def test_a_folders_weight_counts_its_trials_that_many_times(tiny, tmp_path):
    """TrialDataModule.weights: with two folders, a trial of the folder weighted 2 scores exactly as the same
    trial listed twice at weight 1 (the loss is a weighted mean over points); a bad weight is refused."""
    import shutil
    import warnings

    root, _ = tiny
    rec = tmp_path / "rec"
    shutil.copytree(root, rec)
    dm = TrialDataModule(dataset=[str(root), str(rec)], val_fraction=0.34, weights={"rec": 2.0})
    dm.setup("fit")
    items = dm.train_items_
    assert {it["weight"] for it in items if it["trial_id"].startswith("rec/")} == {2.0}
    assert {it["weight"] for it in items if not it["trial_id"].startswith("rec/")} == {1.0}
    system = ResidualSystem(hidden=[8], output_penalty=0.0)      # the penalty is over states, not trials
    torch.manual_seed(4)
    torch.nn.init.normal_(system.net.head.weight, std=0.3)
    unit = [dict(it, weight=1.0) for it in items]
    twice = unit + [it for it in unit if it["trial_id"].startswith("rec/")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # self.log outside a trainer
        with torch.no_grad():
            weighted = float(system._common_step(collate_trials(items), "val"))
            doubled = float(system._common_step(collate_trials(twice), "val"))
            plain = float(system._common_step(collate_trials(unit), "val"))
    assert weighted == pytest.approx(doubled, rel=1e-9) and abs(weighted - plain) > 1e-6 * abs(plain)
    with pytest.raises(ValueError, match="--data.weights: rec: a weight must be a number in"):
        TrialDataModule(dataset=[str(root), str(rec)], weights={"rec": -1.0})
