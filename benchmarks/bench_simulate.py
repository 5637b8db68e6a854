"""Rotordynamics launches per second: the batched torch simulator against scipy ``solve_ivp``.

Runs side by side in one process (machines are noisy: read the ratios):

* the batched simulator (:func:`sysid.solver.simulator.simulate`, RK4, default step) at batch sizes
  1, 64, 1024, 8192 on the CPU (batch 1: one launch at a time over 8 profiles of the mix, the
  time per launch);
* scipy ``solve_ivp`` one trajectory at a time (:func:`sysid.solver.reference.simulate_reference`)
  with RK45 and Radau, each at two tolerances picked from a ladder on the accuracy sample:
  "matched" (the loosest at least as accurate as the batched simulator) and "target" (the
  loosest meeting |d omega| < 0.05 rad/s and |d t| < 0.1 ms: the most generous baseline);
* accuracy of every method against the tight reference (RK45, rtol 1e-10) on a fixed sample.

Profiles: a fixed, seeded mix of polynomial decays (t_d in [0.01, 0.2] s, n in [0.5, 8],
f0 = 3 N) and random 41-knot profiles (5 ms, +-3 N, starting at +3 N).

Throughput is measured in ``--repeats`` rounds (default 5); in each round every batched timing is
one of a pair: the scipy baseline (RK45, matched tolerance, 64 launches, ~2 s) timed just before it,
so that both sides of a ratio see about the same load (a shared machine's load drifts within
seconds; with one baseline per round, timed before all eight batched timings, the rounds' ratios
swung by +-30 %). The table reports the median over the rounds of each rate and of each pair's
ratio; the JSON line also has every pair's ratio and the smallest.

Prints a table, then, last, one JSON line with the figures and the ratios at batch 1 and 1024.
Usage: ``python benchmarks/bench_simulate.py [--quick] [--repeats N] [--no-compile]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from sysid import Knots, PolyDecay, RotorModel, load_params
from sysid.solver.reference import RefCommand, simulate_reference
from sysid.solver.simulator import DEFAULT_DT, simulate


def make_profiles(n: int, seed: int = 0):
    """``n`` rotor profiles: half polynomial decays, half random knots (two batched profiles)."""
    g = torch.Generator().manual_seed(seed)
    n_poly = n // 2
    td = 0.01 + 0.19 * torch.rand(n_poly, generator=g, dtype=torch.float64)
    nn = 0.5 + 7.5 * torch.rand(n_poly, generator=g, dtype=torch.float64)
    k = torch.rand(n - n_poly, 41, generator=g, dtype=torch.float64) * 6 - 3
    k[:, :6] = 3.0
    return PolyDecay(3.0, td, nn), Knots(k)


def run_batched(p, profs, dt, compile=False):
    t0 = time.perf_counter()
    res = [simulate(RotorModel(), p, pr, dt=dt, compile=compile) for pr in profs if pr.batch > 0]
    el = time.perf_counter() - t0
    if not res:
        return el, np.zeros(0), np.zeros(0)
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


def singles(profs):
    """The rows of ``profs`` as one-row profiles (batch 1: one launch per call)."""
    return [pr.index(torch.tensor([i])) for pr in profs for i in range(pr.batch)]


def err(a, b):
    d = np.abs(np.nan_to_num(a, nan=1e9) - np.nan_to_num(b, nan=1e9))
    return float(d.max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller samples (smoke run)")
    ap.add_argument("--dt", type=float, default=DEFAULT_DT, help="batched simulator step [s]")
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile rows")
    ap.add_argument("--repeats", type=int, default=5, help="throughput rounds (medians are reported)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    torch.set_default_dtype(torch.float64)
    p = load_params()
    n_acc = 16 if args.quick else 48
    n_scipy = 16 if args.quick else 64
    batches = [1, 64, 1024] if args.quick else [1, 64, 1024, 8192]
    rtols = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    variants = [("eager", False)] + ([] if args.no_compile else [("compiled", True)])

    # ---- accuracy against the tight reference (RK45, rtol 1e-10), same sample for every method
    acc_profs = make_profiles(n_acc, seed=1)
    _, w_ref, t_ref = run_scipy(p, acc_profs, "RK45", 1e-10, 1e-12)
    _, w_b, t_b = run_batched(p, acc_profs, args.dt)
    acc_b = (err(w_b, w_ref), err(t_b, t_ref))
    acc_s = {}
    for m in ("RK45", "Radau"):
        for rt in rtols:
            _, w, t = run_scipy(p, acc_profs, m, rt, rt * 1e-3)
            acc_s[(m, rt)] = (err(w, w_ref), err(t, t_ref))

    def loosest(m, bound_w, bound_t):
        ok = [rt for rt in rtols if acc_s[(m, rt)][0] <= bound_w and acc_s[(m, rt)][1] <= bound_t]
        return max(ok) if ok else min(rtols)

    # baseline tolerances: "matched" = at least as accurate as the batched simulator;
    # "target" = the loosest meeting the target (|dw| < 0.05 rad/s, |dt| < 0.1 ms)
    chosen = {}
    for m in ("RK45", "Radau"):
        chosen[(m, "matched")] = loosest(m, acc_b[0], acc_b[1] if acc_b[1] > 0 else 1e-4)
        chosen[(m, "target")] = loosest(m, 0.05, 1e-4)

    # ---- throughput: the other baselines once; RK45 (matched) and the batched simulator in rounds
    rows = []
    scipy_rate = {}
    profs = make_profiles(n_scipy, seed=2)
    for (m, kind), rt in chosen.items():
        if (m, kind) == ("RK45", "matched"):
            continue
        el, _, _ = run_scipy(p, profs, m, rt, rt * 1e-3)
        scipy_rate[(m, kind)] = n_scipy / el
    one = singles(make_profiles(8, seed=3))
    bps = {B: make_profiles(B, seed=3) for B in batches if B > 1}
    # warm-up / compile: a graph per profile type, for batch 1 and batch > 1, and per event region
    # (locator, grazing zoom) a batch meets, so that every timed set is run once first
    for name, comp in variants:
        simulate(RotorModel(), p, make_profiles(64, seed=9)[0], dt=args.dt, compile=comp)
        simulate(RotorModel(), p, make_profiles(64, seed=9)[1], dt=args.dt, compile=comp)
        run_batched(p, bps[64], args.dt, comp)
        for pr in one:
            simulate(RotorModel(), p, pr, dt=args.dt, compile=comp)
    rt_m = chosen[("RK45", "matched")]
    base_rounds, rate_rounds, pair_base = [], {}, {}
    for _ in range(args.repeats):
        for name, comp in variants:
            for B in batches:
                # the pair: the scipy baseline, then this batch size at once (a shared machine's load
                # drifts within seconds; the ratio of the pair is what the table reports)
                el, _, _ = run_scipy(p, profs, "RK45", rt_m, rt_m * 1e-3)
                base_rounds.append(n_scipy / el)
                pair_base.setdefault((name, B), []).append(n_scipy / el)
                if B == 1:   # one launch per call: launches per second over the 8 singles
                    el = sum(run_batched(p, [pr], args.dt, comp)[0] for pr in one)
                    rate = len(one) / el
                else:
                    rate = B / run_batched(p, bps[B], args.dt, comp)[0]
                rate_rounds.setdefault((name, B), []).append(rate)
    med = statistics.median
    base = scipy_rate[("RK45", "matched")] = med(base_rounds)
    for (m, kind), rt in chosen.items():
        rows.append((f"solve_ivp {m} rtol={rt:g} ({kind})", 1, 1.0 / scipy_rate[(m, kind)], scipy_rate[(m, kind)],
                     acc_s[(m, rt)], None))
    batched_rate, ratio = {}, {}
    for (name, B), rates in rate_rounds.items():
        batched_rate[(name, B)] = med(rates)
        ratio[(name, B)] = med([r / b for r, b in zip(rates, pair_base[(name, B)])])
        rows.append((f"batched RK4 dt={args.dt:g} {name}", B, B / batched_rate[(name, B)], batched_rate[(name, B)],
                     acc_b, ratio[(name, B)]))

    print(f"{'method':40s} {'batch':>6s} {'time [s]':>10s} {'launches/s':>12s} {'max|dw| [rad/s]':>16s} "
          f"{'max|dt| [s]':>12s} {'x RK45m':>8s}")
    for name, B, el, rate, (ew, et), x in rows:
        x = rate / base if x is None else x   # batched rows: the median of the rounds' own ratios
        print(f"{name:40s} {B:6d} {el:10.4f} {rate:12.1f} {ew:16.2e} {et:12.2e} {x:8.2f}")
    best_1024 = max(r for (n, B), r in ratio.items() if B == 1024)
    summary = {
        "dt": args.dt,
        "launches_per_s": {f"{n}_{B}": round(r, 1) for (n, B), r in batched_rate.items()},
        "scipy_launches_per_s": {f"{m}_{k}_rtol{chosen[(m, k)]:g}": round(r, 2) for (m, k), r in scipy_rate.items()},
        "max_abs_domega_rad_s": {"batched": acc_b[0], **{f"{m}_rtol{rt:g}": v[0] for (m, rt), v in acc_s.items()}},
        "max_abs_dt_s": {"batched": acc_b[1], **{f"{m}_rtol{rt:g}": v[1] for (m, rt), v in acc_s.items()}},
        "ratio_vs_rk45_matched": {f"{n}_{B}": round(r, 2) for (n, B), r in ratio.items()},
        "ratio_rounds_vs_rk45_matched": {f"{n}_{B}": [round(r / b, 2) for r, b in zip(rs, pair_base[(n, B)])]
                                         for (n, B), rs in rate_rounds.items()},
        "min_ratio_vs_rk45_matched": {f"{n}_{B}": round(min(r / b for r, b in zip(rs, pair_base[(n, B)])), 2)
                                      for (n, B), rs in rate_rounds.items()},
        "ratio_at_1024_vs_rk45_matched": round(best_1024, 1),
        "ratio_at_1024_vs_rk45_target": round(best_1024 * base / scipy_rate[("RK45", "target")], 1),
        "ratio_at_1024_vs_radau_matched": round(best_1024 * base / scipy_rate[("Radau", "matched")], 1),
        "single_launch_ms": {n: round(1e3 / batched_rate[(n, 1)], 2) for n, _ in variants},
        "scipy_single_launch_ms": round(1e3 / base, 2),
        "target_ratio": {"batch_1": 1.0, "batch_1024": 150.0},
        "repeats": args.repeats,
        "torch_threads": torch.get_num_threads(),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
