"""Inverse model vs shooting solver: time per target, batched and one at a time, and warm starts.

Side by side in one process, on the model a checkpoint of ``python -m learned.train_inverse`` was
trained for, over a target grid (default the 15 x 15 grid 80.5-98.5 rad/s x 0.06-0.2 s, inside the
rotordynamics model's reachable set):

* **inverse, batched**: one forward pass over all targets (best of 20), time / target;
* **shooting, batched (cold)**: :class:`sysid.shooting.ShootingProblem` from its seed library
  (built once beforehand, its time reported apart);
* **shooting, batched (warm)**: the same, started from the inverse model's knots only
  (``library_first=False``);
* **one at a time** (5 targets spread over the grid): cold vs warm solve per target (median).

Prints a table with the ratios against cold batched shooting, then one JSON line. Usage::

    python benchmarks/bench_inverse.py --checkpoint CKPT [--grid W_LO W_HI NW T_LO T_HI NT]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from learned.compare_inverse import compare
from learned.inverse_data import grid_targets
from learned.inverse_net import load_inverse
from sysid.shooting import ShootingProblem, torch_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--grid", nargs=6, type=float, default=[80.5, 98.5, 15, 0.06, 0.2, 15])
    args = ap.parse_args()
    w_lo, w_hi, nw, t_lo, t_hi, nt = args.grid
    pol = load_inverse(args.checkpoint)
    tg = grid_targets((w_lo, w_hi, t_lo, t_hi), int(nw), int(nt))
    rep = compare(pol, tg, progress=False)
    tm, sh, ws = rep["timing"], rep["shooting"], rep["warm_start"]
    one = np.linspace(0, len(tg) - 1, 5).round().astype(int)
    kn = pol.predict(tg)["knots_N"]
    t1 = {"cold": [], "warm": []}
    with torch_threads(1):
        for i in one:
            for name, kw in (("cold", {}), ("warm", {"initial_knots": kn[i], "library_first": False})):
                t0 = time.perf_counter()
                ShootingProblem(pol.model, pol.params, tg[i], **kw).solve()
                t1[name].append(time.perf_counter() - t0)
    base = sh["time_per_target_s"]
    rows = [("inverse, batched forward pass", tm["inference_time_per_target_s"]),
            ("shooting, batched, cold (library seeds)", base),
            ("shooting, batched, warm (inverse knots)", ws["solve_time_s"] / len(tg)),
            ("shooting, one at a time, cold (median)", float(np.median(t1["cold"]))),
            ("shooting, one at a time, warm (median)", float(np.median(t1["warm"])))]
    print(f"{len(tg)} targets, {rep['n_reachable']} reachable; model {rep['model']}; "
          f"seed library {tm['library_time_s']:.2f} s (once, not counted)")
    print(f"{'method':45s} {'s / target':>12s} {'x cold batched':>15s}")
    for name, v in rows:
        print(f"{name:45s} {v:12.3g} {base / v:15.2f}")
    inv = rep["inverse"]
    print(f"inverse errors over reachable targets: median {inv['median_abs_domega_rad_s']:.3f} rad/s, "
          f"{1e3 * inv['median_abs_dt_s']:.2f} ms; p95 {inv['p95_abs_domega_rad_s']:.3f} rad/s, "
          f"{1e3 * inv['p95_abs_dt_s']:.2f} ms; within the shooting tolerance: {inv['within_shooting_tolerance']}")
    print(json.dumps({"rows": dict(rows), "inverse": {k: v for k, v in inv.items() if "max" not in k},
                      "criteria": {k: c["pass"] for k, c in rep["criteria"].items()}}))


if __name__ == "__main__":
    main()
