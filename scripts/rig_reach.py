"""Where a virtual rig can launch at all: its own slowest and fastest full stroke at given launch times.

    python scripts/rig_reach.py datasets/virtual-rig-v1/truth.json --t-ms 66,88,110
    python scripts/rig_reach.py datasets/virtual-rig-v1/truth.json --table RUN/round2/export/profiles.json

**A diagnosis that reads the rig's truth** (``truth.json``: its true parameters and friction law), as
only the closed-loop check (:mod:`learned.deploy.closed_loop`) otherwise does; no fitter, network or
round of the pipeline runs it. It answers one question about a closed-loop miss: is the target inside
what the rig can do? It searches the boundary of the rig's reachable set
(:func:`sysid.control.reachable.reachable_set` on the truth's base parameters, the rotordynamics
model, full strokes only) at the launch times asked for, or at the launch times of a table's targets
below ``--below`` rad/s (default 80: the rows where the plain physics and the rig's stick-slip edge
meet); the table's own profiles join the search's starting points. The search is local (the seed
library, then Levenberg-Marquardt and continuation along the launch time), so ``omega_min`` is the
slowest full stroke it found: a target below it misses by about ``omega_min - target`` on that rig
unless some profile the search never tried goes lower (more launch times, closer together, tighten
it: the continuation carries solutions between neighbours).

Prints one line per launch time: ``t [ms]``, the rig's ``omega_min`` and ``omega_max`` [rad/s] and,
with ``--table``, the lowest target there and its least possible miss.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sysid._cli import ArgumentParser, run_cli  # noqa: E402  (after the path)
from sysid._errors import InputError  # noqa: E402

MAX_TIMES = 64          # launch times one call searches (each costs a few seconds)


def _times_ms(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--t-ms: {text!r} is not a comma-separated list of launch times in ms") from None
    if not vals or not all(0.0 < v < 1000.0 for v in vals):
        raise InputError(f"--t-ms: launch times must lie in (0, 1000) ms, got {text!r}")
    return vals


def _table_targets(path: Path, below: float) -> tuple[list[tuple[float, float]], list[list[float]]]:
    """``(omega, t)`` of the table's targets below ``below`` rad/s, and its profiles' ``knots_N`` (where given)."""
    try:
        table = json.loads(path.read_text())
        profiles = table["profiles"]
        targets = [(float(p["target_omega_rad_s"]), float(p["target_t_launch_s"])) for p in profiles]
        knots = [[float(v) for v in p["knots_N"]] for p in profiles if isinstance(p.get("knots_N"), list)]
    except FileNotFoundError:
        raise InputError(f"--table: {path} does not exist") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"--table: cannot read {path} ({exc})") from None
    except (KeyError, TypeError) as exc:
        raise InputError(f"--table: {path}: not a profile table (profiles[].target_omega_rad_s, "
                         f"target_t_launch_s: {exc})") from None
    return [(w, t) for w, t in targets if w < below], knots


def main(argv=None) -> int:
    ap = ArgumentParser(prog="python scripts/rig_reach.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("truth", type=Path, help="the virtual rig's truth.json")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--t-ms", help="launch times [ms], comma-separated")
    src.add_argument("--table", type=Path, help="a profiles.json: search at the launch times of its slow targets")
    ap.add_argument("--below", type=float, default=80.0, help="with --table: targets below this rate [rad/s]")
    args = ap.parse_args(argv)

    from learned.deploy.closed_loop import load_truth

    truth = load_truth(args.truth)
    targets: list[tuple[float, float]] = []
    knots: list[list[float]] = []
    if args.table is not None:
        targets, knots = _table_targets(args.table, args.below)
        times = sorted({t for _, t in targets})
        if not times:
            print(f"{args.table}: no target below {args.below:g} rad/s")
            return 0
    else:
        times = [v * 1e-3 for v in _times_ms(args.t_ms)]
    if len(times) > MAX_TIMES:
        raise InputError(f"{len(times)} launch times asked for; at most {MAX_TIMES} per call")

    import torch

    from sysid.control.reachable import reachable_set
    from sysid.model.rotor import RotorModel

    torch.set_num_threads(1)
    import numpy as np

    from sysid.control.shooting import DEFAULT_HORIZON
    from sysid.control.evaluation import n_knots_for
    from sysid.model.profiles import DEFAULT_KNOT_DT

    n = n_knots_for(DEFAULT_HORIZON, DEFAULT_KNOT_DT)          # the search's knot grid; a table's profiles on it join
    extra = np.array([k for k in knots if len(k) == n], dtype=float).reshape(-1, n)
    rs = reachable_set(RotorModel(), truth.params, times, fizzle=False, extend=False,
                       extra_knots=extra if len(extra) else None)
    print("t_ms  rig_omega_min  rig_omega_max" + ("  lowest_target  least_miss" if targets else ""))
    for t, lo, hi in zip(rs.t, rs.omega_min, rs.omega_max):
        line = f"{t * 1e3:6.1f}  {lo:13.3f}  {hi:13.3f}"
        here = [w for w, tt in targets if abs(tt - t) < 1e-9]
        if here:
            w = min(here)
            line += f"  {w:13.3f}  {max(lo - w, 0.0):10.3f}"
        print(line)
    return 0


if __name__ == "__main__":
    run_cli(main)
