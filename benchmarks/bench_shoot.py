"""Direct single shooting: time per target and success rate, against an SLSQP + finite-difference baseline.

A fixed set of 25 reachable targets (launch rates 82, 86, 90, 94, 98 rad/s times launch times
0.06, 0.09, 0.12, 0.15, 0.18 s; rotordynamics model, ``configs/catapult.yaml``, 41 knots at
5 ms within +-3 N, full stroke), solved side by side by

* **ours, batched**: :class:`sysid.control.shooting.ShootingProblem` with all 25 targets at once
  (batched Levenberg-Marquardt, exact gradients through the differentiable simulator); the time
  per target is the batch's wall time / 25;
* **ours, one at a time**: the same solver called once per target (median of the 25 times; the
  seed library is built once beforehand and its time reported separately);
* **baseline**: what a MATLAB-``fmincon`` user would do: :func:`scipy.optimize.minimize`
  (``method="SLSQP"``, bounds +-3 N, finite-difference gradients with a 1e-5 N step) of the same
  cost ``(omega - omega*)^2 + ((t - t*)/1 ms)^2 + smoothness`` over the scipy ``solve_ivp``
  reference model (:func:`sysid.solver.reference.simulate_reference`, one trajectory per call), started
  from the same library seed as ours (which favours the baseline).

A target succeeds if the solution (re-simulated by the solver's own model) is within 0.5 rad/s and
1 ms. Prints a table, then, last, one JSON line with the figures. Usage::

    python benchmarks/bench_shoot.py [--baseline-targets N] [--quick] [--threads 1]

``--baseline-targets N`` runs the (slow: about a minute per target) baseline on N targets evenly
spread over the 25 (default all 25); ``--quick``: N = 3 and ours one-at-a-time on 5 targets.
SLSQP runs with scipy's default tolerances (``ftol`` 1e-6, at most 100 iterations).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy.optimize import minimize

from sysid import RotorModel, load_params
from sysid.solver.reference import RefCommand, simulate_reference
from sysid._threads import torch_threads
from sysid.control.seeds import build_library
from sysid.control.shooting import SMOOTH_WEIGHT, ShootingProblem

OMEGAS = (82.0, 86.0, 90.0, 94.0, 98.0)
TIMES = (0.06, 0.09, 0.12, 0.15, 0.18)
TARGETS = np.array([[w, t] for w in OMEGAS for t in TIMES])
KNOT_DT, N_KNOTS = 0.005, 41
OMEGA_TOL, T_TOL = 0.5, 1e-3


def ours_batched(model, params):
    t0 = time.perf_counter()
    r = ShootingProblem(model, params, TARGETS).solve()
    wall = time.perf_counter() - t0
    return r, wall


def ours_one_at_a_time(model, params, idx):
    times, ok = [], []
    for i in idx:
        t0 = time.perf_counter()
        r = ShootingProblem(model, params, TARGETS[i]).solve()
        times.append(time.perf_counter() - t0)
        ok.append(bool(r.converged[0]))
    return np.array(times), np.array(ok)


def baseline_one(params, target, x0, maxiter=100):
    """SLSQP with finite differences over the solve_ivp reference; returns (converged, time, n_sims, omega, t)."""
    n_sim = 0
    tk = np.arange(N_KNOTS) * KNOT_DT
    f_ref = 3.0

    def run(u):
        nonlocal n_sim
        n_sim += 1
        cmd = RefCommand(lambda t, u=np.array(u): float(np.interp(t, tk, u)), tuple(float(s) for s in tk[1:]))
        try:
            out = simulate_reference("rotor", params, cmd)
        except Exception:  # noqa: BLE001 - a failed simulation is a bad point for the optimiser
            return None
        return out if out["launched"] else None

    def cost(u):
        out = run(u)
        if out is None:
            return 1e6
        e_w = out["omega_launch_rad_s"] - target[0]
        e_t = (out["t_launch_s"] - target[1]) / 1e-3
        smooth = SMOOTH_WEIGHT * float(np.sum((np.diff(u) / f_ref) ** 2))
        return 0.5 * (e_w * e_w + e_t * e_t + smooth)

    t0 = time.perf_counter()
    res = minimize(cost, x0, method="SLSQP", bounds=[(-3.0, 3.0)] * N_KNOTS,
                   options={"maxiter": maxiter, "eps": 1e-5})
    wall = time.perf_counter() - t0
    out = run(res.x)
    if out is None:
        return False, wall, n_sim, math.nan, math.nan
    w, t = out["omega_launch_rad_s"], out["t_launch_s"]
    ok = abs(w - target[0]) <= OMEGA_TOL and abs(t - target[1]) <= T_TOL and out["theta_launch_rad"] >= 2.0 - 1e-9
    return ok, wall, n_sim, w, t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-targets", type=int, default=len(TARGETS))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    n_base = 3 if args.quick else max(0, min(args.baseline_targets, len(TARGETS)))
    idx_seq = range(5) if args.quick else range(len(TARGETS))
    params = load_params()
    model = RotorModel()
    with torch_threads(args.threads):
        t0 = time.perf_counter()
        lib = build_library(model, params, KNOT_DT, N_KNOTS)
        t_lib = time.perf_counter() - t0
        rb, wall_b = ours_batched(model, params)
        wall_b += t_lib  # the batched figure pays for the library
        seq_times, seq_ok = ours_one_at_a_time(model, params, idx_seq)
        # baseline starts from the same library seeds
        seeds = ShootingProblem(model, params, TARGETS).seeds(lib, np.arange(len(TARGETS)), 1)[:, 0]
        base = []
        base_idx = np.unique(np.round(np.linspace(0, len(TARGETS) - 1, n_base)).astype(int)) if n_base else []
        for i in base_idx:
            ok, wall, n_sim, w, t = baseline_one(params, TARGETS[i], lib.knots[seeds[i]])
            base.append((ok, wall, n_sim, w, t))
            print(f"  baseline target {TARGETS[i].tolist()}: {'ok ' if ok else 'FAIL'} {wall:7.2f} s, "
                  f"{n_sim} simulations -> ({w:.3f} rad/s, {t:.5f} s)", flush=True)
    per_target_batched = wall_b / len(TARGETS)
    seq_median = float(np.median(seq_times))
    print(f"seed library: {lib.knots.shape[0]} profiles in {t_lib:.2f} s (once per process; included in 'batched', "
          f"not in 'one at a time')")
    print(f"ours, batched     : {int(rb.converged.sum())}/{len(TARGETS)} converged, {wall_b:.2f} s total, "
          f"{per_target_batched:.3f} s per target, {rb.n_simulations} trajectories")
    print(f"ours, one at a time: {int(seq_ok.sum())}/{len(seq_ok)} converged, median {seq_median:.3f} s per target")
    figures = {
        "n_targets": len(TARGETS),
        "ours_batched_success_rate": float(rb.converged.mean()),
        "ours_batched_wall_s": wall_b,
        "ours_batched_time_per_target_s": per_target_batched,
        "ours_sequential_success_rate": float(seq_ok.mean()),
        "ours_sequential_median_time_per_target_s": seq_median,
        "ours_median_abs_error_omega_rad_s": float(np.median(np.abs(rb.error_omega))),
        "ours_median_abs_error_t_s": float(np.median(np.abs(rb.error_t))),
        "library_time_s": t_lib,
        "threads": args.threads,
    }
    if base:
        ok = np.array([b[0] for b in base])
        times = np.array([b[1] for b in base])
        b_median = float(np.median(times))
        print(f"baseline SLSQP+FD+solve_ivp: {int(ok.sum())}/{len(base)} converged, median {b_median:.2f} s per "
              f"target, median {int(np.median([b[2] for b in base]))} simulations per target")
        figures.update({
            "baseline_targets": len(base),
            "baseline_success_rate": float(ok.mean()),
            "baseline_median_time_per_target_s": b_median,
            "baseline_median_simulations_per_target": float(np.median([b[2] for b in base])),
            "speedup_batched_vs_baseline": b_median / per_target_batched,
            "speedup_sequential_vs_baseline": b_median / seq_median,
        })
        print(f"speed-up per target: batched {figures['speedup_batched_vs_baseline']:.1f}x, "
              f"one at a time {figures['speedup_sequential_vs_baseline']:.1f}x")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
