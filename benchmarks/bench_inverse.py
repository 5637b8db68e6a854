"""Inverse model vs shooting solver: time per target, batched and one at a time, and warm starts.

Side by side in one process, on the model a checkpoint of ``python -m learned.train_inverse`` was
trained for, over a target grid (default the 15 x 15 grid 80.5-98.5 rad/s x 0.06-0.2 s, inside the
rotordynamics model's reachable set):

* **inverse, batched**: one forward pass over all targets (best of 20), time / target;
* **shooting, batched (cold)**: :class:`sysid.shooting.ShootingProblem` from its seed library
  (built once beforehand, its time reported apart);
* **shooting, batched (warm)**: the same, started from the inverse model's knots only
  (``library_first=False``);
* **one at a time** (``--per-target M`` targets spread over the grid, default 25): cold vs warm
  solve time per target (median), with the seed library cached and with the in-process library
  cache cleared before every solve (a fresh process's cost; see :mod:`learned.compare_inverse`).

Prints a table with the ratios against cold batched shooting, then one JSON line. Usage::

    python benchmarks/bench_inverse.py --checkpoint CKPT [--grid W_LO W_HI NW T_LO T_HI NT] [--per-target M]
"""

from __future__ import annotations

import argparse
import json

from learned.compare_inverse import compare
from learned.inverse_data import grid_targets
from learned.inverse_net import load_inverse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--grid", nargs=6, type=float, default=[80.5, 98.5, 15, 0.06, 0.2, 15])
    ap.add_argument("--per-target", type=int, default=25)
    args = ap.parse_args()
    w_lo, w_hi, nw, t_lo, t_hi, nt = args.grid
    pol = load_inverse(args.checkpoint)
    tg = grid_targets((w_lo, w_hi, t_lo, t_hi), int(nw), int(nt))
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
    print(json.dumps({"rows": dict(rows), "inverse": {k: v for k, v in inv.items() if "max" not in k},
                      "speedup": {"batched_cached": ws["speedup"],
                                  **({f"one_at_a_time_{c}": pt[f"speedup_{c}"] for c in ("cached", "fresh")} if pt else {})},
                      "criteria": {k: c["pass"] for k, c in rep["criteria"].items()}}))


if __name__ == "__main__":
    main()
