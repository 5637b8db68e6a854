"""``python -m sysid.check``: what the loader sees in a recording session, before anything is fitted.

Usage::

    python -m sysid.check DIR [--config configs/catapult.yaml] [--profile ID] [--json]

Loads the dataset ``DIR`` (:func:`sysid.data.dataset.load_dataset`) and preprocesses every usable
trial (:func:`sysid.data.preprocess.process_trials`), then prints one line per trial: frames and
duration, frames filled in, the rest angle (against ``leg.theta0`` of ``--config``), the motion
onset, the launch (time, rate, angle) and what the loader did; then every trial it skipped and why,
and the warnings (a rest angle far from ``theta0``, a stuck trial). ``--json`` prints the same as
one JSON object instead.

Exit status: 0 when every listed trial is usable and launches, 1 when some trial was skipped,
does not launch, or rests far from ``theta0`` (the lines say which), 2 on bad input (no dataset,
a malformed manifest: one line on stderr). Nothing is written.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from typing import Optional, Sequence

from sysid._cli import ArgumentParser, json_ready, run_cli

__all__ = ["main", "build_parser", "check_dataset"]

PROG = "python -m sysid.check"


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG, description="Check a dataset: what the loader sees per trial, and what it skips.")
    ap.add_argument("dataset", metavar="DIR", help="dataset folder (manifest.csv and the trial tables)")
    ap.add_argument("--config", default=None, metavar="PATH",
                    help="parameter file whose leg.theta0 the rest angles are checked against (default configs/catapult.yaml)")
    ap.add_argument("--profile", default=None, metavar="ID", help="check only this profile's trials")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    return ap


def check_dataset(root, theta0: float, profile_id: Optional[str] = None) -> dict:
    """Per-trial facts of dataset ``root`` (module notes), as a JSON-ready dict.

    ``trials``: one dict per usable trial; ``rejected``: ``{trial_id, file, reason}``; ``problems``:
    one line per finding that makes the exit status 1.
    """
    from sysid.data.dataset import DatasetWarning, load_dataset
    from sysid.data.orientation import OrientationLimits, check_orientation
    from sysid.data.preprocess import process_trials

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        ds = load_dataset(root, profile_id=profile_id)
    done, failed = process_trials(ds.trials) if ds.trials else ([], [])
    kin = {k.trial_id: k for k in done}
    rows, problems = [], []
    for tr, why in failed:
        problems.append(f"{tr.file}: cannot be preprocessed: {why}")
    for tr in ds.trials:
        k = kin.get(tr.trial_id)
        if k is None:
            continue
        rest_note = None
        if tr.source == "markers":
            rest_note = check_orientation(tr.frames, theta0=theta0)
        elif abs(k.theta_rest_rad - theta0) > OrientationLimits().rest_tol_rad:
            rest_note = f"the leg rests at {k.theta_rest_rad:.3f} rad, not near theta0 = {theta0:.3f} rad"
        launched = math.isfinite(k.t_launch_s)
        rows.append({
            "trial_id": tr.trial_id, "profile_id": tr.profile_id, "file": str(tr.file), "frames": tr.n_frames,
            "duration_s": float(tr.t_s[-1] - tr.t_s[0]) if tr.n_frames else 0.0,
            "interpolated_frames": tr.n_interpolated, "theta_rest_rad": k.theta_rest_rad, "noise_rad": k.noise_rad,
            "t_onset_s": k.t_onset_s, "t_launch_s": k.t_launch_s, "omega_launch_rad_s": k.omega_launch_rad_s,
            "theta_launch_rad": k.theta_launch_rad, "status": k.status, "flags": list(tr.flags),
            "warning": rest_note,
        })
        if rest_note:
            problems.append(f"{tr.file}: {rest_note}")
        if not launched:
            problems.append(f"{tr.file}: {k.status}")
    for r in ds.rejected:
        problems.append(f"{r.file}: skipped: {r.reason}")
    return {"dataset": str(root), "theta0_rad": theta0, "n_listed": len(ds.trials) + len(ds.rejected),
            "n_usable": len(rows), "trials": rows,
            "rejected": [{"trial_id": r.trial_id, "file": r.file, "reason": r.reason} for r in ds.rejected],
            "problems": problems}


def _fmt(v: float, scale: float = 1.0, digits: int = 2) -> str:
    return "-" if not math.isfinite(v) else f"{v * scale:.{digits}f}"


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.check`` (module notes)."""
    args = build_parser().parse_args(argv)
    from sysid.model.params import load_params

    theta0 = float(load_params(args.config).leg.theta0)
    rep = check_dataset(args.dataset, theta0, args.profile)
    if args.json:
        print(json.dumps(json_ready(rep), indent=2, allow_nan=False))
    else:
        print(f"{rep['dataset']}: {rep['n_usable']} of {rep['n_listed']} trials usable (theta0 {theta0:.3f} rad)")
        head = f"{'trial':<12} {'profile':<8} {'frames':>6} {'ms':>6} {'filled':>6} {'rest':>6} {'onset ms':>8} " \
               f"{'launch ms':>9} {'rad/s':>7} {'theta':>6}  status / what the loader did"
        print(head)
        for r in rep["trials"]:
            what = "; ".join([r["status"], *r["flags"]] + ([r["warning"]] if r["warning"] else []))
            print(f"{r['trial_id']:<12} {r['profile_id']:<8} {r['frames']:>6} {_fmt(r['duration_s'], 1e3, 1):>6} "
                  f"{r['interpolated_frames']:>6} {_fmt(r['theta_rest_rad'], 1, 3):>6} {_fmt(r['t_onset_s'], 1e3, 1):>8} "
                  f"{_fmt(r['t_launch_s'], 1e3, 1):>9} {_fmt(r['omega_launch_rad_s']):>7} "
                  f"{_fmt(r['theta_launch_rad'], 1, 3):>6}  {what}")
        for r in rep["rejected"]:
            print(f"skipped: {r['file']}: {r['reason']}")
        if rep["problems"]:
            print(f"{len(rep['problems'])} problem(s):", file=sys.stderr)
            for p in rep["problems"]:
                print(f"  {p}", file=sys.stderr)
    return 1 if rep["problems"] else 0


if __name__ == "__main__":
    run_cli(main)
