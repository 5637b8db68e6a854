"""The inverse model against the shooting solver, over a grid of targets.

For every target, on the model the checkpoint was trained for (:func:`compare`):

* the inverse model's knots (one batched forward pass, timed over repeats) and their simulated outcome;
* the shooting solver's knots from its own seeds (*cold*), and again warm-started from the inverse
  model's knots (``ShootingProblem(initial_knots=..., library_first=False)``: the library seeds
  are used only for the targets the warm start does not solve). The seed library is simulated once
  before either solve and its time is reported apart, so both solves are timed alike (``warm_speedup``,
  the criterion, is this batched ratio with the library cached);
* per target, one at a time (``per_target`` targets spread over the grid; 0: none,
  :func:`per_target_times`): cold and warm solve times with the seed library cached, and again with
  the in-process library cache cleared before every solve (what a fresh process, e.g. one
  ``python -m sysid.shoot`` call, pays: the cold solve simulates the library, a warm start only where
  it fails). Medians and ratios are reported in ``warm_start.per_target``; they are not criteria.

The **reachable set** is the shooting solver's: the targets its cold solve reaches (within 0.5 rad/s
and 1 ms, full stroke). Statistics of the inverse model's errors are over those targets (a target
whose knots do not launch counts as an infinite error). The reachability head is scored against the
same verdicts (accuracy, false positives/negatives, Brier score); :data:`CRITERIA` are the acceptance
thresholds over the reachable targets.

The report (``targets``, ``inverse``, ``shooting``, ``warm_start``, ``reachability``, ``timing``,
``criteria``) is a JSON-ready dict; :func:`write_comparison` writes ``report.json``, ``targets.csv``
(one row per target, :func:`targets_csv`) and ``errors.png`` (error maps side by side,
:func:`errors_figure`) atomically. The command is ``python -m learned.compare_inverse``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from sysid._cli import AtomicOutputs, json_ready
from sysid._threads import torch_threads
from sysid.control.seeds import build_library, clear_library_cache
from sysid.control.shooting import ShootingProblem
from sysid.model.hybrid import full_stroke

from learned.inversion.network import InversePolicy

__all__ = ["CRITERIA", "compare", "errors_figure", "per_target_times", "targets_csv", "write_comparison"]

#: acceptance thresholds over the reachable targets: the knots alone, not refined, land within a
#: fraction of the shooting solver's tolerance (0.5 rad/s, 1 ms) in the median and within it at the 95th percentile
CRITERIA = {"median_abs_domega_rad_s": 0.15, "median_abs_dt_s": 3e-4, "p95_abs_domega_rad_s": 0.5,
            "p95_abs_dt_s": 1e-3, "inference_time_per_target_s": 1e-3, "warm_speedup": 2.0}


def _stats(dw: np.ndarray, dt: np.ndarray) -> dict[str, Any]:
    if dw.size == 0:
        return {"n": 0}
    return {"n": int(dw.size), "median_abs_domega_rad_s": float(np.median(dw)), "median_abs_dt_s": float(np.median(dt)),
            "p95_abs_domega_rad_s": float(np.percentile(dw, 95)), "p95_abs_dt_s": float(np.percentile(dt, 95)),
            "max_abs_domega_rad_s": float(np.max(dw)), "max_abs_dt_s": float(np.max(dt))}


def _abs_err(omega, t, launched, targets) -> tuple[np.ndarray, np.ndarray]:
    dw = np.where(launched, np.abs(omega - targets[:, 0]), np.inf)
    dt = np.where(launched, np.abs(t - targets[:, 1]), np.inf)
    return np.nan_to_num(dw, nan=np.inf), np.nan_to_num(dt, nan=np.inf)


def per_target_times(policy: InversePolicy, targets: np.ndarray, knots: np.ndarray, picks: np.ndarray) -> dict[str, Any]:
    """Cold and warm solve times of the targets ``picks``, one at a time, library cached and cleared.

    Every solve is timed from the construction of its :class:`ShootingProblem` to its result. "fresh"
    clears the in-process seed-library cache before each solve (the library is cached again after).
    """
    kw = dict(knot_dt=policy.knot_dt, horizon=(policy.n_knots - 1) * policy.knot_dt)
    times: dict[str, list[float]] = {f"{m}_{c}": [] for c in ("cached", "fresh") for m in ("cold", "warm")}
    conv = {k: 0 for k in times}
    libs = {k: 0 for k in times}
    for fresh in (False, True):
        for i in picks:
            for mode in ("cold", "warm"):
                extra = {} if mode == "cold" else {"initial_knots": knots[i], "library_first": False}
                if fresh:
                    clear_library_cache()
                else:
                    build_library(policy.model, policy.params, policy.knot_dt, policy.n_knots)
                t0 = time.perf_counter()
                r = ShootingProblem(policy.model, policy.params, targets[i], **kw, **extra).solve()
                key = f"{mode}_{'fresh' if fresh else 'cached'}"
                times[key].append(time.perf_counter() - t0)
                conv[key] += int(r.converged[0])
                libs[key] += int(r.library_time_s > 0)
    build_library(policy.model, policy.params, policy.knot_dt, policy.n_knots)
    out: dict[str, Any] = {"n": int(len(picks)), "indices": [int(i) for i in picks]}
    for k, v in times.items():
        out[k] = {"median_s": float(np.median(v)), "mean_s": float(np.mean(v)), "max_s": float(np.max(v)),
                  "converged": conv[k], "library_built": libs[k]}
    for c in ("cached", "fresh"):
        out[f"speedup_{c}"] = out[f"cold_{c}"]["median_s"] / max(out[f"warm_{c}"]["median_s"], 1e-12)
    return out


def compare(policy: InversePolicy, targets: np.ndarray, *, progress: bool = True, repeats: int = 20,
            per_target: int = 25) -> dict[str, Any]:
    """Inverse model vs shooting solver over ``targets`` ``(N, 2)`` (see the module notes)."""
    N = targets.shape[0]
    theta_k = float(policy.params.extensor.theta_k)
    with torch_threads(1):
        # inverse model: batched forward pass, best of `repeats`
        policy.predict(targets)
        t_inf = math.inf
        for _ in range(int(repeats)):
            t0 = time.perf_counter()
            pred = policy.predict(targets)
            t_inf = min(t_inf, time.perf_counter() - t0)
        knots_inv = pred["knots_N"]
        out = policy.simulate(knots_inv)
        full = full_stroke(out["launched"], out["theta_launch_rad"], theta_k)
        dw_inv, dt_inv = _abs_err(out["omega_launch_rad_s"], out["t_launch_s"], full, targets)
        # shooting: library first (timed apart), then cold and warm solves
        prob = lambda **kw: ShootingProblem(policy.model, policy.params, targets, knot_dt=policy.knot_dt,  # noqa: E731
                                            horizon=(policy.n_knots - 1) * policy.knot_dt, **kw)
        t0 = time.perf_counter()
        build_library(policy.model, policy.params, policy.knot_dt, policy.n_knots)
        t_lib = time.perf_counter() - t0
        cold = prob().solve(progress=progress)
        warm = prob(initial_knots=knots_inv, library_first=False).solve(progress=progress)
        picks = np.unique(np.linspace(0, N - 1, min(int(per_target), N)).round().astype(int)) if per_target > 0 else []
        one = per_target_times(policy, targets, knots_inv, np.asarray(picks, dtype=int)) if len(picks) else None
    reach = cold.converged
    dw_sh, dt_sh = _abs_err(cold.omega, cold.t_launch, cold.admissible & cold.launched, targets)
    dw_wm, dt_wm = _abs_err(warm.omega, warm.t_launch, warm.admissible & warm.launched, targets)
    p = pred["p_reachable"]
    pr = p >= 0.5
    inv_stats = _stats(dw_inv[reach], dt_inv[reach])
    per_target_inf = t_inf / N
    per_target_cold = cold.wall_time_s / N
    speedup = cold.wall_time_s / max(warm.wall_time_s, 1e-12)
    report = {
        "model": policy.kind, "model_hash": policy.model_hash(), "n_targets": N,
        "n_reachable": int(reach.sum()),
        "inverse": {**inv_stats, "launched_full_stroke": int(full[reach].sum()),
                    "within_shooting_tolerance": int(((dw_inv <= 0.5) & (dt_inv <= 1e-3))[reach].sum())},
        "shooting": {**_stats(dw_sh[reach], dt_sh[reach]), "converged": int(reach.sum()),
                     "solve_time_s": cold.wall_time_s, "time_per_target_s": per_target_cold},
        "warm_start": {"solve_time_s": warm.wall_time_s, "converged": int(warm.converged.sum()),
                       "converged_on_reachable": int(warm.converged[reach].sum()),
                       "speedup": speedup, "library_used": bool(warm.info.get("library_size", 0) > 0),
                       "iterations_max": int(warm.iterations.max()), "cold_iterations_max": int(cold.iterations.max()),
                       # sequential batched simulations of each solve (its wall time), the final re-simulation apart
                       "calls": {m: {k: r.info[f"n_{k}_calls"] for k in ("jacobian", "trial")} | {"passes": r.info["n_passes"]}
                                 for m, r in (("cold", cold), ("warm", warm))},
                       **{f"warm_{k}": v for k, v in _stats(dw_wm[reach], dt_wm[reach]).items()}},
        "reachability": {"accuracy": float(np.mean(pr == reach)), "false_positives": int(np.sum(pr & ~reach)),
                         "false_negatives": int(np.sum(~pr & reach)),
                         "brier": float(np.mean((p - reach.astype(float)) ** 2))},
        "timing": {"inference_batch_s": t_inf, "inference_time_per_target_s": per_target_inf,
                   "shooting_time_per_target_s": per_target_cold, "library_time_s": t_lib,
                   "ratio_shooting_over_inference": per_target_cold / max(per_target_inf, 1e-12)},
    }
    crit = {}
    for key in ("median_abs_domega_rad_s", "median_abs_dt_s", "p95_abs_domega_rad_s", "p95_abs_dt_s"):
        v = inv_stats.get(key, math.inf)
        crit[key] = {"value": v, "limit": CRITERIA[key], "pass": bool(v <= CRITERIA[key])}
    crit["inference_time_per_target_s"] = {"value": per_target_inf, "limit": CRITERIA["inference_time_per_target_s"],
                                           "pass": bool(per_target_inf <= CRITERIA["inference_time_per_target_s"])}
    crit["warm_speedup"] = {"value": speedup, "limit": CRITERIA["warm_speedup"], "pass": bool(speedup >= CRITERIA["warm_speedup"])}
    report["criteria"] = crit
    if one is not None:
        report["warm_start"]["per_target"] = one
    rows = []
    for i in range(N):
        rows.append({"omega_target_rad_s": targets[i, 0], "t_target_s": targets[i, 1], "reachable": bool(reach[i]),
                     "p_reachable": float(p[i]), "inverse_omega_rad_s": float(out["omega_launch_rad_s"][i]),
                     "inverse_t_s": float(out["t_launch_s"][i]), "inverse_abs_domega_rad_s": float(dw_inv[i]),
                     "inverse_abs_dt_s": float(dt_inv[i]), "shooting_omega_rad_s": float(cold.omega[i]),
                     "shooting_t_s": float(cold.t_launch[i]), "shooting_abs_domega_rad_s": float(dw_sh[i]),
                     "shooting_abs_dt_s": float(dt_sh[i]), "warm_converged": bool(warm.converged[i])})
    report["targets"] = rows
    return report


def targets_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def errors_figure(report: dict, shape: tuple[int, int], extent: tuple[float, float, float, float]):
    """Error maps (|d omega|, |d t|) of the inverse model and the shooting solver, side by side."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nt, nw = shape
    rows = report["targets"]
    fig = Figure(figsize=(11, 8), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    reach = np.array([r["reachable"] for r in rows]).reshape(nt, nw)
    for j, (src, name) in enumerate((("inverse", "inverse model"), ("shooting", "shooting solver"))):
        for i, (key, unit, scale, vmax) in enumerate((("abs_domega_rad_s", "|Δω| [rad/s]", 1.0, 3.0),
                                                        ("abs_dt_s", "|Δt| [ms]", 1e3, 5.0))):
            v = np.array([r[f"{src}_{key}"] for r in rows]).reshape(nt, nw) * scale
            v = np.where(reach, np.minimum(v, 10 * vmax), np.nan)
            ax = axes[i, j]
            im = ax.imshow(v, origin="lower", aspect="auto", extent=extent, vmin=0, vmax=vmax, cmap="viridis")
            fig.colorbar(im, ax=ax, label=unit)
            ax.set_title(f"{name}: {unit} (white: unreachable)", fontsize=10)
            if i == 1:
                ax.set_xlabel("target launch rate ω* [rad/s]")
            if j == 0:
                ax.set_ylabel("target launch time t* [s]")
    fig.suptitle(f"inverse ({report['model']}) vs shooting over {report['n_reachable']} reachable targets")
    fig.tight_layout()
    return fig


def write_comparison(report: dict, out: Path, shape: tuple[int, int], extent: tuple[float, float, float, float]) -> list[Path]:
    """Write ``report.json``, ``targets.csv`` and ``errors.png`` into ``out``, all or none (atomic).

    ``shape`` is the grid's ``(n_t, n_omega)``, ``extent`` ``(omega_lo, omega_hi, t_lo, t_hi)``
    (:func:`errors_figure`). Returns the three paths.
    """
    fig = errors_figure(report, shape, extent)
    with AtomicOutputs() as files:
        files.stage(out / "report.json", lambda p: p.write_text(json.dumps(json_ready(report), indent=1, sort_keys=True) + "\n"))
        files.stage(out / "targets.csv", lambda p: p.write_text(targets_csv(report["targets"])))
        files.stage(out / "errors.png", lambda p: fig.savefig(p, format="png"))
    return [out / "report.json", out / "targets.csv", out / "errors.png"]
