"""``python -m learned.compare_inverse``: the inverse model against the shooting solver.

Usage::

    python -m learned.compare_inverse --checkpoint CKPT --grid W_LO W_HI NW T_LO T_HI NT --out RUN_DIR
        [--per-target M] [--force] [--no-progress]

Compares, over the ``NW x NT`` grid of targets (rad/s x s), the knots of the inverse model in
``CKPT`` with the shooting solver's, cold and warm-started from them, on the model the checkpoint
was trained for (:func:`learned.inversion.compare.compare`); ``--per-target M`` also times ``M``
targets one at a time (default 25; 0: none). Writes ``RUN_DIR/report.json``,
``RUN_DIR/targets.csv`` and ``RUN_DIR/errors.png`` atomically; ``RUN_DIR`` must not exist unless
``--force``. The summary (with the ratios) is printed. Bad input exits 2 with one line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

from sysid import InputError
from sysid._cli import ArgumentParser, parse_target_grid, run_cli

__all__ = ["main", "build_parser"]

PROG = "python -m learned.compare_inverse"
MAX_PER_TARGET = 10_000   # targets timed one at a time (each a shooting solve)


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG, description="Compare the inverse model's knots with the shooting solver's.")
    ap.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint of python -m learned.train_inverse")
    ap.add_argument("--grid", nargs=6, required=True, metavar=("W_LO", "W_HI", "NW", "T_LO", "T_HI", "NT"),
                    help="NW target rates in [W_LO, W_HI] rad/s times NT launch times in [T_LO, T_HI] s")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="output folder (created; see --force)")
    ap.add_argument("--per-target", type=int, default=25, metavar="M",
                    help="also time M targets one at a time, cold vs warm, library cached and cleared (0: skip)")
    ap.add_argument("--force", action="store_true", help="write into an existing RUN_DIR")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    W, T = parse_target_grid(args.grid, max_targets=10_000, max_count=100)
    w_lo, w_hi, nw, t_lo, t_hi, nt = W[0], W[-1], len(W), T[0], T[-1], len(T)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise InputError(f"--out: {out} exists (use --force to write into it)")
    if not 0 <= args.per_target <= MAX_PER_TARGET:
        raise InputError(f"--per-target must be between 0 and {MAX_PER_TARGET}, got {args.per_target}")
    from sysid.control.targets import grid_targets   # the library (torch): after the arguments parsed

    from learned.inversion.compare import compare, write_comparison
    from learned.inversion.network import load_inverse

    try:
        policy = load_inverse(args.checkpoint)
    except InputError as exc:
        raise InputError(f"--checkpoint: {exc}") from None
    targets = grid_targets(W, T, fastest="omega")
    report = compare(policy, targets, progress=not args.no_progress, per_target=args.per_target)
    report["grid"] = {"omega_rad_s": [w_lo, w_hi, nw], "t_launch_s": [t_lo, t_hi, nt]}
    report["checkpoint"] = str(args.checkpoint)
    write_comparison(report, out, (nt, nw), (w_lo, w_hi, t_lo, t_hi))
    inv, tm, ws = report["inverse"], report["timing"], report["warm_start"]
    print(f"{report['n_reachable']} of {report['n_targets']} targets reachable (shooting, cold)")
    if inv.get("n"):
        print(f"inverse model: median |dω| {inv['median_abs_domega_rad_s']:.3f} rad/s, |dt| {1e3 * inv['median_abs_dt_s']:.2f} ms; "
              f"p95 {inv['p95_abs_domega_rad_s']:.3f} rad/s, {1e3 * inv['p95_abs_dt_s']:.2f} ms")
    print(f"inference {1e3 * tm['inference_time_per_target_s']:.4f} ms per target (batched) vs shooting "
          f"{1e3 * tm['shooting_time_per_target_s']:.1f} ms: ratio {tm['ratio_shooting_over_inference']:.0f}x")
    print(f"warm-started shooting {ws['solve_time_s']:.1f} s vs cold {report['shooting']['solve_time_s']:.1f} s: "
          f"{ws['speedup']:.2f}x faster (batched, library cached: the criterion)")
    pt = ws.get("per_target")
    if pt:
        for c, what in (("cached", "library cached"), ("fresh", "library cache cleared before each solve")):
            print(f"one at a time ({pt['n']} targets, {what}): median warm {pt[f'warm_{c}']['median_s']:.2f} s "
                  f"vs cold {pt[f'cold_{c}']['median_s']:.2f} s: {pt[f'speedup_{c}']:.2f}x faster")
    ra = report["reachability"]
    print(f"reachability head: accuracy {ra['accuracy']:.3f}, {ra['false_positives']} false positives, "
          f"{ra['false_negatives']} false negatives, Brier {ra['brier']:.3f}")
    failed = [k for k, c in report["criteria"].items() if not c["pass"]]
    print("criteria: " + ("all met" if not failed else "NOT met: " + ", ".join(failed)))
    print(f"wrote {out / 'report.json'}, {out / 'targets.csv'}, {out / 'errors.png'}")
    return 0


if __name__ == "__main__":
    run_cli(main)
