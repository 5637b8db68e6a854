"""``python -m learned.inverse``: force knots for a launch target from a trained inverse model.

Usage::

    python -m learned.inverse --checkpoint CKPT --target OMEGA T_LAUNCH [--json]

Prints the knots (``knots_N``, every ``knot_dt_s``; within ``+-f_max`` by construction), the
reachability verdict (``predicted_reachable``, ``p_reachable``: the network's estimate of the
shooting solver reaching the target), and the launch outcome of those knots simulated with the
model the checkpoint was trained for (``outcome``: ``launched, omega_launch_rad_s, t_launch_s,
theta_launch_rad``, and the errors against the target). Re-simulating the knots with
``python -m sysid.simulate --model rotor --knots ... --knot-dt ...`` (physics-only checkpoints)
gives the same outcome. Bad input exits with status 2 and one line on stderr.
"""

from __future__ import annotations

import json
import sys
from typing import Optional, Sequence

from sysid import InputError
from sysid._cli import ArgumentParser, json_ready, parse_float, run_cli

__all__ = ["main", "build_parser"]

PROG = "python -m learned.inverse"


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG, description="Force knots for a target launch from a trained inverse model.")
    ap.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint of python -m learned.train_inverse")
    ap.add_argument("--target", nargs=2, required=True, metavar=("OMEGA", "T_LAUNCH"),
                    help="target launch rate [rad/s] and launch time [s] from the command start")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    omega = parse_float(args.target[0], "--target: OMEGA")
    t_launch = parse_float(args.target[1], "--target: T_LAUNCH")
    if omega <= 0:
        raise InputError(f"--target: OMEGA must be > 0 rad/s, got {omega:g}")
    if t_launch <= 0:
        raise InputError(f"--target: T_LAUNCH must be > 0 s, got {t_launch:g}")
    from learned.inversion.network import load_inverse   # torch: after the arguments parsed

    try:
        policy = load_inverse(args.checkpoint)
    except InputError as exc:
        raise InputError(f"--checkpoint: {exc}") from None
    res = policy.query(omega, t_launch)
    if args.json:
        sys.stdout.write(json.dumps(json_ready(res)) + "\n")
        return 0
    o = res["outcome"]
    print(f"target           {omega:.3f} rad/s at {t_launch:.4f} s  ({res['model']} model)")
    print(f"predicted_reachable {res['predicted_reachable']} (p = {res['p_reachable']:.3f})")
    print(f"knot_dt_s        {res['knot_dt_s']:g}")
    print("knots_N          " + ",".join(f"{v:.4f}" for v in res["knots_N"]))
    if o["launched"]:
        print(f"outcome          {o['omega_launch_rad_s']:.3f} rad/s at {o['t_launch_s']:.5f} s "
              f"(error {o['error_omega_rad_s']:+.3f} rad/s, {1e3 * o['error_t_s']:+.2f} ms)")
    else:
        print("outcome          no launch within the simulated horizon")
    return 0


if __name__ == "__main__":
    run_cli(main)
