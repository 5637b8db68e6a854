"""Rotordynamics launches per second: the batched torch simulator against scipy ``solve_ivp``.

Runs side by side in one process (machines are noisy: read the ratios):

* the batched simulator (:func:`sysid.simulator.simulate`, RK4, default step) at batch sizes
  1, 64, 1024, 8192 on the CPU;
* scipy ``solve_ivp`` one trajectory at a time (:func:`sysid.reference.simulate_reference`)
  with RK45 and Radau, at tolerances that give an accuracy comparable to the batched
  simulator's (|d omega| well under the 0.05 rad/s target);
* accuracy of every method against the tight reference (RK45, rtol 1e-10) on a fixed sample.

Profiles: a fixed, seeded mix of polynomial decays (t_d in [0.01, 0.2] s, n in [0.5, 8],
f0 = 3 N) and random 41-knot profiles (5 ms, +-3 N, starting at +3 N).

Prints a table, then, last, one JSON line with the figures and the ratio at batch 1024.
Usage: ``python benchmarks/bench_simulate.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from sysid import Knots, PolyDecay, RotorModel, load_params
from sysid.reference import RefCommand, simulate_reference
from sysid.simulator import DEFAULT_DT, simulate


def make_profiles(n: int, seed: int = 0):
    """``n`` rotor profiles: half polynomial decays, half random knots (two batched profiles)."""
    g = torch.Generator().manual_seed(seed)
    n_poly = n // 2
    td = 0.01 + 0.19 * torch.rand(n_poly, generator=g, dtype=torch.float64)
    nn = 0.5 + 7.5 * torch.rand(n_poly, generator=g, dtype=torch.float64)
    k = torch.rand(n - n_poly, 41, generator=g, dtype=torch.float64) * 6 - 3
    k[:, :6] = 3.0
    return PolyDecay(3.0, td, nn), Knots(k)


def run_batched(p, profs, dt):
    t0 = time.perf_counter()
    res = [simulate(RotorModel(), p, pr, dt=dt) for pr in profs if pr.batch > 0]
    el = time.perf_counter() - t0
    w = torch.cat([r.omega_launch for r in res])
    t = torch.cat([r.t_launch for r in res])
    return el, w.numpy(), t.numpy()


def run_scipy(p, profs, method, rtol, atol):
    t0 = time.perf_counter()
    w, t = [], []
    for pr in profs:
        for i in range(pr.batch):
            out = simulate_reference("rotor", p, RefCommand.from_profile(pr, i), method=method, rtol=rtol, atol=atol)
            w.append(np.nan if out["omega_launch_rad_s"] is None else out["omega_launch_rad_s"])
            t.append(np.nan if out["t_launch_s"] is None else out["t_launch_s"])
    return time.perf_counter() - t0, np.array(w), np.array(t)


def err(a, b):
    d = np.abs(np.nan_to_num(a, nan=1e9) - np.nan_to_num(b, nan=1e9))
    return float(d.max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller samples (smoke run)")
    ap.add_argument("--dt", type=float, default=DEFAULT_DT, help="batched simulator step [s]")
    args = ap.parse_args()
    torch.set_default_dtype(torch.float64)
    p = load_params()
    n_acc = 16 if args.quick else 48
    n_scipy = 16 if args.quick else 64
    batches = [1, 64, 1024] if args.quick else [1, 64, 1024, 8192]
    baselines = {"RK45": (1e-6, 1e-9), "Radau": (1e-6, 1e-9)}

    # ---- accuracy against the tight reference, same sample for every method
    acc_profs = make_profiles(n_acc, seed=1)
    _, w_ref, t_ref = run_scipy(p, acc_profs, "RK45", 1e-10, 1e-12)
    _, w_b, t_b = run_batched(p, acc_profs, args.dt)
    acc = {"batched": (err(w_b, w_ref), err(t_b, t_ref))}
    for m, (rt, at) in baselines.items():
        _, w, t = run_scipy(p, acc_profs, m, rt, at)
        acc[m] = (err(w, w_ref), err(t, t_ref))

    # ---- throughput
    rows = []
    scipy_rate = {}
    for m, (rt, at) in baselines.items():
        profs = make_profiles(n_scipy, seed=2)
        el, _, _ = run_scipy(p, profs, m, rt, at)
        scipy_rate[m] = n_scipy / el
        rows.append((f"solve_ivp {m} rtol={rt:g}", 1, el, n_scipy / el, acc[m]))
    simulate(RotorModel(), p, make_profiles(64, seed=9)[0], dt=args.dt)  # warm-up
    batched_rate = {}
    for B in batches:
        profs = make_profiles(B, seed=3)
        reps = 3 if B <= 64 else 1
        best = min(run_batched(p, profs, args.dt)[0] for _ in range(reps))
        batched_rate[B] = B / best
        rows.append((f"batched RK4 dt={args.dt:g}", B, best, B / best, acc["batched"]))

    print(f"{'method':34s} {'batch':>6s} {'time [s]':>10s} {'launches/s':>12s} {'max|dw| [rad/s]':>16s} {'max|dt| [s]':>12s} "
          f"{'x RK45':>8s}")
    for name, B, el, rate, (ew, et) in rows:
        print(f"{name:34s} {B:6d} {el:10.3f} {rate:12.1f} {ew:16.2e} {et:12.2e} {rate / scipy_rate['RK45']:8.1f}")
    b_ratio = max(batches) if 1024 not in batched_rate else 1024
    summary = {
        "dt": args.dt,
        "launches_per_s": {str(B): round(r, 1) for B, r in batched_rate.items()},
        "scipy_launches_per_s": {m: round(r, 2) for m, r in scipy_rate.items()},
        "ratio_vs_rk45": {str(B): round(r / scipy_rate["RK45"], 1) for B, r in batched_rate.items()},
        "ratio_vs_radau": {str(B): round(r / scipy_rate["Radau"], 1) for B, r in batched_rate.items()},
        "max_abs_domega_rad_s": {k: v[0] for k, v in acc.items()},
        "max_abs_dt_s": {k: v[1] for k, v in acc.items()},
        "ratio_at_1024_vs_rk45": round(batched_rate[b_ratio] / scipy_rate["RK45"], 1),
        "target_ratio": 100.0,
        "accuracy_target": {"domega_rad_s": 0.05, "dt_s": 1e-4},
        "torch_threads": torch.get_num_threads(),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
