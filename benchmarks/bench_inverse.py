"""Inverse model vs shooting solver: time per target, batched and one at a time, and warm starts.

Side by side in one process, on the model a checkpoint of ``python -m learned.train_inverse`` was
trained for, over a target grid (default the 15 x 15 grid 80.5-98.5 rad/s x 0.06-0.2 s, inside the
rotordynamics model's reachable set):

* **inverse, batched**: one forward pass over all targets (best of 20), time / target;
* **shooting, batched (cold)**: :class:`sysid.control.shooting.ShootingProblem` from its seed library
  (built once beforehand, its time reported apart);
* **shooting, batched (warm)**: the same, started from the inverse model's knots only
  (``library_first=False``);
* **one at a time** (``--per-target M`` targets spread over the grid, default 25): cold vs warm
  solve time per target (median), with the seed library cached and with the in-process library
  cache cleared before every solve (a fresh process's cost; see :mod:`learned.inversion.compare`).

Prints a table with the ratios against cold batched shooting, then one JSON line.

``--floor`` adds why a warm start cannot halve the cold solve here (issue 7's last criterion):

* the cost of each kind of sequential batched simulation the solver makes, measured side by side
  (median of 5): with gradients over the ``N`` targets, trial steps over ``6 N`` rows (the parallel
  line search), the final re-simulation over ``N``, and over one row; and the calls each solve made.
  A warm start that needs one gradient simulation for one target of the batch costs at least
  ``gradient + trial + final`` as the solver is built (its first simulation takes gradients over the
  batch), and at least ``no-gradient check over N + gradient over 1 row + 2 x trial over 6 rows``
  for any solver; both bound its speed-up from above;
* a warm start that needs no gradient simulation must put every target within the solver's stopping
  tolerance (``inner_tol`` times the tolerances: 0.025 rad/s, 0.05 ms) without one. The experiment:
  secant (finite-difference) Newton iterations on the inverse model's *input*, ``tau <- tau - J^-1
  (outcome(net(tau)) - target)``, with ``J`` from two perturbed inputs simulated in the same batch
  (so one simulation without gradients per iteration). It prints how many targets are within that
  tolerance after each simulation.

Usage::

    python benchmarks/bench_inverse.py --checkpoint CKPT [--grid W_LO W_HI NW T_LO T_HI NT] [--per-target M] [--floor]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from learned.inversion.compare import compare
from learned.inversion.network import InversePolicy, load_inverse
from sysid.control.shooting import ShootingProblem
from sysid._threads import torch_threads
from sysid.control.targets import TargetGrid


def _median_time(fn, repeats: int = 5) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def call_costs(prob: ShootingProblem, knots: np.ndarray) -> dict[str, float]:
    """Median wall time [s] of the solver's batched simulations: with gradients, trial steps and the final
    re-simulation over the ``N`` targets (``6 N`` rows for the trials), and the first two over one row."""
    n_trial = len(ShootingProblem._MU_FACTORS)
    with torch_threads(1):
        return {"gradient_N": _median_time(lambda: prob.evaluate(knots, jacobian=True)),
                "trial_6N": _median_time(lambda: prob.evaluate(np.repeat(knots, n_trial, axis=0))),
                "final_N": _median_time(lambda: prob.evaluate(knots)),
                "gradient_1": _median_time(lambda: prob.evaluate(knots[:1], jacobian=True)),
                "trial_6": _median_time(lambda: prob.evaluate(np.repeat(knots[:1], n_trial, axis=0)))}


def input_secant(pol: InversePolicy, prob: ShootingProblem, iterations: int = 4, step=(0.1, 1e-4)) -> list[dict]:
    """Secant Newton on the inverse model's input (see the module notes); one row per simulation."""
    tg = prob.targets
    N = tg.shape[0]
    tol_w, tol_t = prob.inner_tol * prob.omega_tol, prob.inner_tol * prob.t_tol
    tau, d, rows = tg.copy(), np.asarray(step, dtype=float), []
    done = np.zeros(N, dtype=bool)
    with torch_threads(1):
        for it in range(iterations + 1):
            cand = np.concatenate([tau, tau + [d[0], 0.0], tau + [0.0, d[1]]])
            ev = prob.evaluate(pol.predict(cand)["knots_N"])
            # launched at full stroke: the solver's own admissibility rule
            ok = prob.admissible(ev.launched.numpy(), ev.theta.numpy(), np.tile(np.arange(N), 3)).reshape(3, N)
            w, t = ev.omega.numpy().reshape(3, N), ev.t.numpy().reshape(3, N)
            r = np.stack([w[0] - tg[:, 0], t[0] - tg[:, 1]], 1)
            close = ok[0] & (np.abs(r[:, 0]) <= tol_w) & (np.abs(r[:, 1]) <= tol_t)
            done |= close
            aw = np.where(ok[0], np.abs(r[:, 0]), np.inf)
            at = np.where(ok[0], np.abs(r[:, 1]), np.inf)
            rows.append({"simulations": it + 1, "within_stopping_tolerance": int(close.sum()),
                         "ever_within": int(done.sum()), "median_abs_domega_rad_s": float(np.median(aw)),
                         "median_abs_dt_ms": float(1e3 * np.median(at)), "not_full_stroke": int((~ok[0]).sum())})
            J = np.stack([np.stack([(w[1] - w[0]) / d[0], (w[2] - w[0]) / d[1]], 1),
                          np.stack([(t[1] - t[0]) / d[0], (t[2] - t[0]) / d[1]], 1)], 1)      # (N, 2, 2)
            good = ok.all(0) & np.isfinite(J).all((1, 2)) & (np.abs(np.linalg.det(np.nan_to_num(J))) > 1e-12)
            J = np.where(good[:, None, None], np.nan_to_num(J), np.eye(2))
            upd = -np.linalg.solve(J, np.nan_to_num(r)[:, :, None])[:, :, 0]
            tau = tau + np.where((done | ~ok[0])[:, None], 0.0, upd)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--grid", nargs=6, type=float, default=[80.5, 98.5, 15, 0.06, 0.2, 15])
    ap.add_argument("--per-target", type=int, default=25)
    ap.add_argument("--floor", action="store_true", help="also the simulation costs and the input-secant experiment")
    args = ap.parse_args()
    w_lo, w_hi, nw, t_lo, t_hi, nt = args.grid
    pol = load_inverse(args.checkpoint)
    tg = TargetGrid.from_box((w_lo, w_hi, t_lo, t_hi), int(nw), int(nt)).targets(fastest="omega")
    rep = compare(pol, tg, progress=False, per_target=args.per_target)
    tm, sh, ws = rep["timing"], rep["shooting"], rep["warm_start"]
    base = sh["time_per_target_s"]
    rows = [("inverse, batched forward pass", tm["inference_time_per_target_s"]),
            ("shooting, batched, cold (library seeds)", base),
            ("shooting, batched, warm (inverse knots)", ws["solve_time_s"] / len(tg))]
    pt = ws.get("per_target")
    if pt:
        for c, what in (("cached", "library cached"), ("fresh", "library cache cleared")):
            for m in ("cold", "warm"):
                rows.append((f"shooting, one at a time, {m}, {what} (median)", pt[f"{m}_{c}"]["median_s"]))
    print(f"{len(tg)} targets, {rep['n_reachable']} reachable; model {rep['model']}; "
          f"seed library {tm['library_time_s']:.2f} s (once, not counted)")
    print(f"{'method':64s} {'s / target':>12s} {'x cold batched':>15s}")
    for name, v in rows:
        print(f"{name:64s} {v:12.3g} {base / v:15.2f}")
    inv = rep["inverse"]
    print(f"inverse errors over reachable targets: median {inv['median_abs_domega_rad_s']:.3f} rad/s, "
          f"{1e3 * inv['median_abs_dt_s']:.2f} ms; p95 {inv['p95_abs_domega_rad_s']:.3f} rad/s, "
          f"{1e3 * inv['p95_abs_dt_s']:.2f} ms; within the shooting tolerance: {inv['within_shooting_tolerance']}")
    if pt:
        print(f"one at a time ({pt['n']} targets): warm/cold speedup {pt['speedup_cached']:.2f}x (library cached), "
              f"{pt['speedup_fresh']:.2f}x (library cache cleared before each solve)")
    print(f"batched warm/cold speedup (the criterion): {ws['speedup']:.2f}x")
    floor = None
    if args.floor:
        prob = ShootingProblem(pol.model, pol.params, tg, knot_dt=pol.knot_dt, horizon=(pol.n_knots - 1) * pol.knot_dt)
        kn = pol.predict(tg)["knots_N"]
        cc = call_costs(prob, kn)
        calls = ws["calls"]
        cold_s = sh["solve_time_s"]
        one_grad = cc["gradient_N"] + cc["trial_6N"] + cc["final_N"]
        print(f"\nsimulation costs ({len(tg)} targets, one thread, median of 5):")
        print(f"  with gradients over N: {cc['gradient_N']:.3f} s; trial steps over 6N: {cc['trial_6N']:.3f} s; "
              f"final over N: {cc['final_N']:.3f} s")
        for m in ("cold", "warm"):
            c = calls[m]
            print(f"  {m} solve: {c['jacobian']} with gradients + {c['trial']} trial + 1 final "
                  f"({c['passes']} passes)")
        # best case for any solver: all rows checked without gradients (that check is also the final
        # re-simulation of the rows it solves), then ONE row with gradients, one trial and its re-simulation
        best = cc["final_N"] + cc["gradient_1"] + 2 * cc["trial_6"]
        print(f"  with gradients over 1 row: {cc['gradient_1']:.3f} s; trial steps over 6 rows: {cc['trial_6']:.3f} s")
        print(f"  a warm start needing one gradient simulation costs >= {one_grad:.3f} s as implemented (gradients over "
              f"the batch): speed-up <= {cold_s / one_grad:.2f}x against this cold solve ({cold_s:.3f} s); if only one "
              f"target needed one (check all without gradients, one row with): >= {best:.3f} s, <= {cold_s / best:.2f}x")
        sec = input_secant(pol, prob)
        print(f"secant Newton on the inverse model's input (3 rows per target, no gradients); within the stopping "
              f"tolerance ({prob.inner_tol * prob.omega_tol:g} rad/s, {1e3 * prob.inner_tol * prob.t_tol:g} ms) of {len(tg)}:")
        for r in sec:
            print(f"  after {r['simulations']} simulation(s): {r['within_stopping_tolerance']:4d} "
                  f"(median |dω| {r['median_abs_domega_rad_s']:.4f} rad/s, |dt| {r['median_abs_dt_ms']:.4f} ms; "
                  f"{r['not_full_stroke']} not full stroke)")
        floor = {"costs_s": cc, "calls": calls, "speedup_bound_one_gradient": cold_s / one_grad,
                 "speedup_bound_one_row_gradient": cold_s / best, "input_secant": sec}
    print(json.dumps({"rows": dict(rows), "inverse": {k: v for k, v in inv.items() if "max" not in k},
                      "speedup": {"batched_cached": ws["speedup"],
                                  **({f"one_at_a_time_{c}": pt[f"speedup_{c}"] for c in ("cached", "fresh")} if pt else {})},
                      "criteria": {k: c["pass"] for k, c in rep["criteria"].items()},
                      **({"floor": floor} if floor else {})}))


if __name__ == "__main__":
    main()
