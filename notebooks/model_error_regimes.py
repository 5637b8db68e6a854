# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Where and why the model errs (issue 6, part 4)
#
# This notebook fits the rotordynamics model to a dataset (`sysid.identify.trial_fit.TrialFitter`), trains (or
# loads) the hybrid model with a learned residual rotor force (`learned.train.cli_main`), scores
# both per profile (`learned.residual.evaluate.evaluate`) and looks for the regime where the physics fails:
# against launch speed, peak rotor speed and line tension. It then draws the learned residual force
# against rotor velocity and compares it with what a low-speed (Stribeck-type) friction excess
# over the fitted Coulomb law would look like, computed from the **fitted** parameters only.
#
# The default dataset, `datasets/virtual-rig-v2`, is **synthetic** (the virtual rig, not the lab's
# catapult); unlike v1 its slow releases launch below 80 rad/s, the paper's failing regime. Its
# `truth.json` is the generator's truth: nothing here reads it.
#
# Settings (environment variables):
#
# * `NOTEBOOK_DATASET=DIR`: another dataset in the format (default `datasets/virtual-rig-v2`).
# * `NOTEBOOK_QUICK=1`: a small, fast run (a subset of profiles and trials, a cheap fit, one
#   training epoch, a small network): what the test suite runs. Its numbers are a smoke test,
#   not results.
# * `RESIDUAL_CKPT=PATH`: use this `python -m learned.train` checkpoint instead of training (the
#   checkpoint's own physics parameters are then those the residual corrects).
# * `NOTEBOOK_EPOCHS=N`: training epochs of the full run (default 15).
# * `NOTEBOOK_OUT=DIR`: where the run folders and figures go (default `out/model_error_regimes`
#   under the working directory).

# %%
import csv
import json
import os
import shutil
import warnings
from pathlib import Path

import matplotlib

try:
    get_ipython  # noqa: B018  (defined inside Jupyter / IPython: keep its inline backend)
except NameError:
    if "MPLBACKEND" not in os.environ:
        matplotlib.use("Agg")  # a plain script: figures go to files only
import matplotlib.pyplot as plt
import numpy as np
import torch
import yaml

from learned.residual.data import resolve_path
from learned.residual.checkpoint import load_checkpoint
from learned.residual.evaluate import evaluate
from learned.train import cli_main
from sysid.model import mechanics
from sysid.data.dataset import DatasetWarning, load_dataset
from sysid.identify.trial_fit import DEFAULT_FIT, TrialFitter
from sysid.model.params import default_config_path, load_params
from sysid.model.profiles import batch_profile
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

DATASET = os.environ.get("NOTEBOOK_DATASET") or "datasets/virtual-rig-v2"
QUICK = os.environ.get("NOTEBOOK_QUICK", "0") == "1"
RESIDUAL_CKPT = os.environ.get("RESIDUAL_CKPT") or None
EPOCHS = 1 if QUICK else int(os.environ.get("NOTEBOOK_EPOCHS", "15"))
OUT = Path(os.environ.get("NOTEBOOK_OUT", "out/model_error_regimes"))
FIG = OUT / "figures"
FIG.mkdir(parents=True, exist_ok=True)
torch.set_num_threads(1)
warnings.simplefilter("ignore", DatasetWarning)


def savefig(fig, name):
    """Save a figure under FIG (the test checks these files) and show it in Jupyter."""
    fig.tight_layout()
    fig.savefig(FIG / name, dpi=100)
    plt.show()
    plt.close(fig)


print(f"dataset {DATASET}, QUICK={QUICK}, epochs {EPOCHS}, checkpoint {RESIDUAL_CKPT}, output {OUT}")

# %% [markdown]
# ## The data
#
# In QUICK mode the dataset is cut to a few profiles (evenly over the sorted profile names) and
# trials, copied into a temporary dataset folder in the same format, so the fit and the training
# read the same data through the same loader.

# %%
src = resolve_path(DATASET)
with open(src / "manifest.csv", newline="", encoding="utf-8") as fh:
    rows = list(csv.DictReader(fh))
synthetic = any("synthetic" in (r.get("notes") or "").lower() for r in rows)
if QUICK:
    names = sorted({r["profile_id"] for r in rows})
    keep = {names[i] for i in np.linspace(0, len(names) - 1, min(4, len(names))).round().astype(int)}
    per: dict = {}
    sub = [r for r in rows if r["profile_id"] in keep and per.setdefault(r["profile_id"], []).append(1) is None
           and len(per[r["profile_id"]]) <= 2]
    data_dir = OUT / "quick-dataset"
    if data_dir.exists():
        shutil.rmtree(data_dir)
    for r in sub:
        (data_dir / r["file"]).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / r["file"], data_dir / r["file"])
    with open(data_dir / "manifest.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(sub)
else:
    data_dir = src
ds = load_dataset(data_dir)
label = "synthetic (virtual rig)" if synthetic else "recorded"
print(f"{data_dir}: {len(ds.trials)} usable trials of {len({t.profile_id for t in ds.trials})} profiles, "
      f"{len(ds.rejected)} rejected; data: {label}")

# %% [markdown]
# ## Physics fit
#
# Output-error fit of rotor mass, damping and friction (`sysid.identify.trial_fit.TrialFitter`, the library behind
# `python -m sysid.fit`). QUICK: Coulomb friction alone, one start, a handful of evaluations.

# %%
params0 = load_params(default_config_path())
fit_names = ("friction.coulomb",) if QUICK else DEFAULT_FIT
fitter = TrialFitter(params0, fit_names, n_starts=1, max_nfev=3 if QUICK else 40)
fitter.fit(ds)
fit_dir = OUT / "fit"
fit_dir.mkdir(parents=True, exist_ok=True)
(fit_dir / "params.yaml").write_text(yaml.safe_dump(fitter.params_.to_dict(), sort_keys=False))
rep_fit = fitter.report_
(fit_dir / "report.json").write_text(json.dumps({"offsets_s": rep_fit["offsets_s"]}, indent=1))
for n, v in rep_fit["estimates"].items():
    print(f"{n}: {v['value']:.4g} (start {v['start']:.4g}, 95% CI {v['ci95'][0]:.4g}..{v['ci95'][1]:.4g})")
print(f"converged {rep_fit['converged']}, cost {rep_fit['cost']:.4g}, {rep_fit['nfev']} evaluations, "
      f"{rep_fit['fit_time_s']:.1f} s")
print("regime:", rep_fit["regime"]["summary"])

# %% [markdown]
# ### A Stribeck-law fit, for comparison
#
# The same data fitted with the Stribeck friction law (`friction="stribeck"`: static level at rest
# decaying to Coulomb over `stribeck_velocity`), starting from the Coulomb fit. Its curve minus
# the fitted Coulomb law is the low-speed friction excess that the residual is compared with below.
# QUICK: the static level alone, two evaluations.

# %%
s_names = ("friction.static",) if QUICK else ("friction.coulomb", "friction.static", "friction.stribeck_velocity")
s_start = fitter.params_.replace(**{"friction.static": max(float(fitter.params_.friction.static),
                                                           float(params0.friction.static),
                                                           1.05 * float(fitter.params_.friction.coulomb))})
sfitter = TrialFitter(s_start, s_names, friction="stribeck", n_starts=1, max_nfev=2 if QUICK else 25)
sfitter.fit(ds)
rep_s = sfitter.report_
for n, v in rep_s["estimates"].items():
    print(f"stribeck fit {n}: {v['value']:.4g} (95% CI {v['ci95'][0]:.4g}..{v['ci95'][1]:.4g})")
print(f"cost: Coulomb law {rep_fit['cost']:.5g} ({rep_fit['nfev']} evaluations), Stribeck law {rep_s['cost']:.5g} "
      f"({rep_s['nfev']} evaluations); Stribeck regime: {rep_s['regime']['summary']}")
if not rep_fit["converged"]:
    print(f"caveat: the Coulomb fit stopped without converging ({rep_fit['message']}); the Stribeck fit starts from it "
          f"with its own evaluations, so part of the cost difference is continued optimisation, not the law.")

# %% [markdown]
# ## Hybrid model: train (or load) the residual network
#
# `learned.train.cli_main` on the fitted physics (`--model.physics` the fit's `params.yaml`, trigger
# offsets from the fit). QUICK: one epoch of a one-layer, 8-unit network.

# %%
if RESIDUAL_CKPT:
    ckpt = Path(RESIDUAL_CKPT)
else:
    args = ["--data.dataset", str(data_dir), "--model.physics", str(fit_dir / "params.yaml"),
            "--data.fit_report", str(fit_dir / "report.json"), "--trainer.max_epochs", str(EPOCHS),
            "--trainer.default_root_dir", str(OUT / "train"), "--trainer.enable_progress_bar", "false",
            "--trainer.enable_model_summary", "false"]
    if QUICK:
        args += ["--model.hidden", "[8]"]
    cli = cli_main(args)
    best = cli.trainer.checkpoint_callback.best_model_path if cli.trainer.checkpoint_callback else ""
    ckpt = Path(best) if best else sorted((OUT / "train").rglob("last.ckpt"))[-1]
system, dm_hp = load_checkpoint(ckpt)
rep = evaluate(system, dm_hp, data_dir)
print(f"checkpoint {ckpt}; trained on this dataset: {rep['trained_on_this_dataset']}; "
      f"held-out profiles: {', '.join(rep['held_out_profiles'])}")

# %% [markdown]
# ## Per-profile quantities
#
# For each profile: the recorded launch speed and the largest angle / rate error (physics-only and
# hybrid, each at its best trigger offset; `learned.evaluate`), and, from one simulation of the
# profile's command with the checkpoint's physics parameters and with the hybrid model, the peak
# rotor speed and the minimum / peak line tension over the moving states (`SimResult`).

# %%
specs = {}
for t in ds.trials:
    specs.setdefault(t.profile_id, t.profile)
P = [p for p in rep["profiles"] if p["profile_id"] in specs]
ids = [p["profile_id"] for p in P]
prof = batch_profile([specs[i] for i in ids])
ptens = system.params.as_tensors(dtype=torch.float64)
sim = {}
with torch.no_grad():
    for name, model in (("physics", RotorModel()), ("hybrid", system.hybrid)):
        res = simulate(model, ptens, prof, dt=1e-3, t_end=0.3, dense=True, throw=False)
        tr = res.trajectory
        moving = tr.valid & (tr.mode > 0) & (tr.mode < model.POST)
        xd = torch.where(moving, tr.x[..., 3].abs(), torch.zeros_like(tr.x[..., 3]))
        sim[name] = {"peak_rotor_m_s": xd.max(1).values.numpy(), "peak_T": res.peak_tension.numpy(),
                     "min_T": res.min_tension.numpy(), "launched": res.launched.numpy(), "traj": tr,
                     "moving": moving}
w = np.array([p["launch_omega_rad_s"] for p in P])
err = {m: {k: np.array([p[m][k] for p in P], dtype=float) for k in ("max_angle_error_rad", "max_omega_error_rad_s")}
       for m in ("physics", "hybrid")}
held = np.array([p["split"] != "train" for p in P])
print(f"{'profile':8s} {'split':5s} {'w_launch':>8s} {'v_rotor':>7s} {'T_min':>6s} {'T_peak':>6s} "
      f"{'e_th phys':>9s} {'e_th hyb':>9s} {'e_w phys':>9s} {'e_w hyb':>9s}")
for i, p in enumerate(P):
    print(f"{p['profile_id']:8s} {p['split']:5s} {w[i]:8.2f} {sim['physics']['peak_rotor_m_s'][i]:7.3f} "
          f"{sim['physics']['min_T'][i]:6.2f} {sim['physics']['peak_T'][i]:6.2f} "
          f"{err['physics']['max_angle_error_rad'][i]:9.4f} {err['hybrid']['max_angle_error_rad'][i]:9.4f} "
          f"{err['physics']['max_omega_error_rad_s'][i]:9.3f} {err['hybrid']['max_omega_error_rad_s'][i]:9.3f}")

# %% [markdown]
# ## Error against launch speed, peak rotor speed and line tension
#
# Filled markers: held-out profiles (validation / never seen); open: training profiles.


# %%
def scatter_errors(ax, x, key, xlabel):
    for m, c, mk in (("physics", "tab:red", "o"), ("hybrid", "tab:blue", "s")):
        y = err[m][key]
        ax.scatter(x[held], y[held], c=c, marker=mk, label=f"{m} (held out)")
        ax.scatter(x[~held], y[~held], facecolors="none", edgecolors=c, marker=mk, label=f"{m} (train)")
    for xi, a, b in zip(x, err["physics"][key], err["hybrid"][key]):
        ax.plot([xi, xi], [a, b], c="gray", lw=0.6, zorder=0)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(key.replace("_", " "))


fig, ax = plt.subplots(1, 2, figsize=(11, 4))
scatter_errors(ax[0], w, "max_angle_error_rad", "recorded launch speed [rad/s]")
scatter_errors(ax[1], w, "max_omega_error_rad_s", "recorded launch speed [rad/s]")
ax[0].legend(fontsize=7)
fig.suptitle(f"per-profile max error vs launch speed ({label} data)")
savefig(fig, "error_vs_launch_speed.png")

v_rot = sim["physics"]["peak_rotor_m_s"]
fig, ax = plt.subplots(1, 3, figsize=(15, 4))
scatter_errors(ax[0], v_rot, "max_angle_error_rad", "peak rotor speed, fitted physics [m/s]")
scatter_errors(ax[1], sim["physics"]["min_T"], "max_angle_error_rad", "min line tension while moving [N]")
scatter_errors(ax[2], sim["physics"]["peak_T"], "max_angle_error_rad", "peak line tension [N]")
ax[0].legend(fontsize=7)
fig.suptitle(f"per-profile max angle error vs rotor speed and line tension ({label} data)")
savefig(fig, "error_vs_rotor_speed_tension.png")

# %%
e_p, e_h = err["physics"]["max_angle_error_rad"], err["hybrid"]["max_angle_error_rad"]
q = np.nanmedian(e_p)
bad = e_p > q
order = np.argsort(w)


def corr(a, b):
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1]) if ok.sum() >= 3 else float("nan")


print(f"Physics-only model ({label} data), {len(P)} profiles: max angle error "
      f"{np.nanmin(e_p):.4f}-{np.nanmax(e_p):.4f} rad (median {q:.4f} rad).")
print(f"The profiles above the median error launch at {w[bad].min():.1f}-{w[bad].max():.1f} rad/s "
      f"(peak rotor speed {v_rot[bad].min():.3f}-{v_rot[bad].max():.3f} m/s); those below it at "
      f"{w[~bad].min():.1f}-{w[~bad].max():.1f} rad/s ({v_rot[~bad].min():.3f}-{v_rot[~bad].max():.3f} m/s).")
w_mid = float(np.median(w))
slow = w < w_mid
if slow.any() and (~slow).any():
    print(f"Split at the median launch speed {w_mid:.1f} rad/s: physics median max angle error {np.nanmedian(e_p[slow]):.4f} rad "
          f"below it ({slow.sum()} profiles, peak rotor speed {v_rot[slow].min():.3f}-{v_rot[slow].max():.3f} m/s) vs "
          f"{np.nanmedian(e_p[~slow]):.4f} rad above it ({(~slow).sum()} profiles, {v_rot[~slow].min():.3f}-"
          f"{v_rot[~slow].max():.3f} m/s); hybrid {np.nanmedian(e_h[slow]):.4f} vs {np.nanmedian(e_h[~slow]):.4f} rad.")
    print(f"Largest physics error: profile {ids[int(np.nanargmax(e_p))]} at {w[int(np.nanargmax(e_p))]:.1f} rad/s "
          f"({np.nanmax(e_p):.4f} rad, rate error {err['physics']['max_omega_error_rad_s'][int(np.nanargmax(e_p))]:.3f} rad/s).")
print(f"Correlation (Pearson) of the log max angle error with launch speed {corr(np.log(e_p), w):+.2f}, "
      f"vs peak rotor speed {corr(np.log(e_p), v_rot):+.2f}, vs min tension {corr(np.log(e_p), sim['physics']['min_T']):+.2f}, "
      f"vs peak tension {corr(np.log(e_p), sim['physics']['peak_T']):+.2f}.")
ratio = np.nanmedian(e_h) / q
print(f"Hybrid: median max angle error {np.nanmedian(e_h):.4f} rad ({ratio:.2f} x physics); on held-out "
      f"profiles {np.nanmedian(e_h[held]) if held.any() else float('nan'):.4f} rad vs physics "
      f"{np.nanmedian(e_p[held]) if held.any() else float('nan'):.4f} rad.")
print("fit regime summary:", rep_fit["regime"]["summary"])

# %% [markdown]
# **Reading.** The printed lines above say, from this run's numbers, in which launch-speed and
# rotor-speed range the physics-only error is largest, and whether it follows the launch speed,
# the rotor speed or the line tension more closely (a negative correlation with speed means the
# error grows as the launch gets slower: a low-speed effect). The line-tension panels test an
# alternative explanation (a line or spring effect would grow with tension, not with slowness).

# %% [markdown]
# ## The learned residual force
#
# `HybridRotorModel.residual_force` on a grid of states: rotor velocity `x_dot` swept, the leg
# angle just past rest and `theta_dot = x_dot / r(theta)` (the taut line's kinematics), for a few
# commands `u`. Overlaid: the force that the fitted Stribeck law adds on top of the fitted Coulomb
# level, `sign(x_dot) (F_stribeck(|x_dot|) - F_c)`, from **fitted** parameters only (the rotor
# force is `-(u + r) - sigma F`, so extra friction appears as a residual of the sign of the
# motion). `configs/residual.yaml` trains on the physics file with `friction.law: stribeck`
# (`--model.friction_law`), so the hybrid's own law already carries a Stribeck excess: the dotted
# lines add it to the residual (`physics law - F_c + r_nn`: what the hybrid as a whole adds to the
# Coulomb level). Grey dots: the residual along the hybrid model's own simulated trajectories.

# %%
pf = system.params
fs = sfitter.params_.friction
F_c = float(pf.friction.coulomb)
S_c, S_s, v_s = float(fs.coulomb), float(fs.static), float(fs.stribeck_velocity)
v_max = max(1.2 * float(np.nanmax(v_rot)), 3 * v_s)
v = torch.linspace(-v_max, v_max, 801, dtype=torch.float64)
th = torch.full_like(v, float(pf.leg.theta0) + 0.05)
r_arm = mechanics.flexor_geometry(th, pf.as_tensors(dtype=torch.float64)).d1
x = torch.stack([th, v / r_arm, torch.zeros_like(v), v], dim=1)
excess = np.sign(v.numpy()) * (S_c + (S_s - S_c) * np.exp(-(v.numpy() / v_s) ** 2) - F_c)
own_law = pf.friction.law                     # the friction law of the physics the residual corrects
own_excess = np.sign(v.numpy()) * (np.asarray(own_law.kinetic(np.abs(v.numpy()), pf), dtype=float) - F_c)
fig, ax = plt.subplots(1, 3, figsize=(16, 4.2))
r_grid = {}
with torch.no_grad():
    for u in (-3.0, -1.0, 0.0, 1.0, 3.0):
        r = system.hybrid.residual_force(x, torch.full_like(v, u)).numpy()
        r_grid[u] = r
        for a in ax[:2]:
            line, = a.plot(v.numpy(), r, label=f"r_nn, u = {u:+.0f} N")
            if pf.friction.law.name != "coulomb" and u == 0.0:
                a.plot(v.numpy(), own_excess + r, ":", c=line.get_color(), lw=2,
                       label=f"{pf.friction.law} law - F_c + r_nn, u = 0 N")
    trh, mv = sim["hybrid"]["traj"], sim["hybrid"]["moving"]
    xs, us = trh.x[mv], trh.command[mv]
    r_traj = system.hybrid.residual_force(xs, us).numpy()
for a in ax[:2]:
    a.plot(v.numpy(), excess, "k--", lw=2, label="fitted Stribeck - fitted Coulomb")
ax[1].set_xlim(-4 * v_s, 4 * v_s)
ax[2].scatter(xs[:, 3].numpy(), r_traj, s=3, c="gray", label="r_nn along hybrid trajectories")
ax[2].plot(v.numpy(), excess, "k--", lw=2, label="fitted Stribeck - fitted Coulomb")
for a in ax:
    a.axhline(0, c="gray", lw=0.5)
    a.set_xlabel("rotor velocity x_dot [m/s]")
    a.set_ylabel("residual rotor force [N]")
    a.legend(fontsize=7)
ax[0].set_title("learned residual on a state grid")
ax[1].set_title("the same, low rotor speed")
ax[2].set_title("learned residual where the model goes")
savefig(fig, "residual_vs_rotor_velocity.png")

# %%
r0 = r_grid[0.0]
vv = v.numpy()
low = (vv > 0) & (vv <= 2 * v_s)   # forward rotor motion: where the launches go (x_dot > 0)
peak_i = int(np.argmax(np.abs(r0)))
amp = {u: float(np.max(np.abs(r))) for u, r in r_grid.items()}
spread = max(amp.values()) - min(amp.values())
tot0 = own_excess + r0                       # what the hybrid adds to the Coulomb level at u = 0
cos = float(np.dot(tot0[low], excess[low]) / (np.linalg.norm(tot0[low]) * np.linalg.norm(excess[low]) + 1e-300))
shape = np.sign(vv) * np.exp(-(vv / v_s) ** 2)
implied = float(np.dot(r0[low], shape[low]) / np.dot(shape[low], shape[low]))
print(f"Physics the residual corrects: law {pf.friction.law}, Coulomb {F_c:.3f} N (static {float(pf.friction.static):.3f} N, "
      f"stribeck_velocity {float(pf.friction.stribeck_velocity):.4f} m/s). Fitted Stribeck "
      f"law: coulomb {S_c:.3f} N, static {S_s:.3f} N, stribeck_velocity {v_s:.4f} m/s; its excess over the "
      f"Coulomb law at x_dot -> 0: {S_s - F_c:+.3f} N, at high speed: {S_c - F_c:+.3f} N.")
print(f"Least-squares amplitude of the residual on the shape sign(x_dot) exp(-(x_dot/v_s)^2) for "
      f"0 < x_dot <= {2 * v_s:.3f} m/s: {implied:+.3f} N (a friction excess would give a positive amplitude).")
print(f"Learned residual at u = 0: largest |r_nn| {np.abs(r0).max():.3f} N at x_dot = {vv[peak_i]:+.3f} m/s; "
      f"along the hybrid trajectories |r_nn| up to {np.abs(r_traj).max():.3f} N (rms {np.sqrt(np.mean(r_traj**2)):.3f} N).")
print(f"Shape match of (physics law - F_c + r_nn) with the fitted Stribeck excess for 0 < x_dot <= {2 * v_s:.3f} m/s (cosine similarity): {cos:+.2f} "
      f"(+1: same shape and sign, -1: opposite sign, ~0: unrelated).")
pos, neg = vv > 0.02, vv < -0.02
even = float(np.mean(np.abs(r0[pos] - r0[neg][::-1])))
print(f"Symmetry: mean |r(x_dot) - r(-x_dot)| at u = 0 over |x_dot| > 0.02 m/s is {even:.4f} N against a mean |r| of "
      f"{float(np.mean(np.abs(r0[pos | neg]))):.4f} N (an odd, friction-like law would give about twice the mean |r|).")
xv = xs[:, 3].numpy()
edges = [0.0, 0.1, 0.5, 1.0, max(1.0, float(xv.max())) + 1e-9]
for lo_, hi_ in zip(edges[:-1], edges[1:]):
    sel = (xv > lo_) & (xv <= hi_)
    if sel.any():
        print(f"  along the trajectories, {lo_:.1f} < x_dot <= {hi_:.2f} m/s: mean r_nn {r_traj[sel].mean():+.3f} N "
              f"({sel.sum()} states); fitted Stribeck - Coulomb there {np.mean(np.interp(xv[sel], vv, excess)):+.3f} N")
print(f"Dependence on the command: largest |r_nn| over the grid ranges {min(amp.values()):.3f}-{max(amp.values()):.3f} N "
      f"across u = -3..3 N (spread {spread:.3f} N).")

# %% [markdown]
# **Reading.** A residual that is largest at small rotor speed, has the sign of the motion and
# hardly depends on the command is what unmodelled low-speed friction (a Stribeck / stick-slip
# excess over the Coulomb level) would produce; the printed cosine similarity and amplitudes say how
# close this run's network is to that picture. The launches only visit forward rotor motion
# (`x_dot > 0`), so the network is never told the sign rule of friction: the symmetry line says
# whether it learned an odd (friction-like) law or an even one that only acts as extra resistance
# on the forward side. The binned lines compare its mean size, along the trajectories, with the
# fitted Stribeck-minus-Coulomb difference in the same speed bands. The gate of `ResidualNet` forces `r_nn = 0` at rest
# and at high rotor speed, so the comparison is only meaningful in between. In QUICK mode the
# network has seen one epoch and its residual is close to zero: the numbers are a smoke test.
