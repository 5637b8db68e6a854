"""``python -m sysid.sweep``: sweep the polynomial force decay over ``(t_d, n)`` (the paper's Fig. 4).

Usage::

    python -m sysid.sweep [--config configs/catapult.yaml] [--model {simple,rotor}]
        [--td-range LO HI] [--n-range LO HI] [--points NT NN] [--f0 F] [--set key=value ...]
        --out DIR [--no-progress]

Simulates the grid in one batched call (:func:`sysid.control.sweep.sweep_poly`) and writes
``DIR/sweep.csv`` (columns ``t_d_s, n, launched, t_launch_s, omega_launch_rad_s``; empty launch
fields where the leg did not launch), ``DIR/sweep.png`` (heat maps of launch time and launch rate
over ``t_d`` and ``n``, :func:`sysid.plotting.sweep.sweep_figure`) and ``DIR/summary.json`` (the
ranges), atomically. The grid has at most :data:`MAX_POINTS` points. Bad input exits with status 2
and one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from sysid._cli import (ArgumentParser, AtomicOutputs, check_out_dir, check_output_files, parse_count, parse_float,
                        parse_overrides, parse_range, run_cli)
from sysid._defaults import (DEFAULT_MODEL, DEFAULT_N_RANGE, DEFAULT_SWEEP_POINTS, DEFAULT_TD_RANGE, MODEL_NAMES,
                             default_config_path)
from sysid._errors import InputError

__all__ = ["main", "build_parser", "MAX_POINTS"]

PROG = "python -m sysid.sweep"
# NT * NN limit of the command line: one batched simulation of 10 000 points takes a few seconds
# and ~0.3 GB; 100 000 is the largest grid that stays within minutes and a few GB
MAX_POINTS = 100_000
OUTPUTS = ("sweep.csv", "sweep.png", "summary.json")


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.sweep``."""
    ap = ArgumentParser(prog=PROG, description="Sweep the polynomial force decay over (t_d, n) in one batched "
                                               "simulation; write sweep.csv, sweep.png and summary.json.")
    ap.add_argument("--config", default=None, metavar="PATH",
                    help=f"parameter file (default: {default_config_path()})")
    ap.add_argument("--model", default=DEFAULT_MODEL, metavar="{" + ",".join(MODEL_NAMES) + "}",
                    help=f"hybrid model: 'simple' (ideal actuator) or 'rotor' (rotordynamics; default {DEFAULT_MODEL})")
    ap.add_argument("--td-range", nargs=2, metavar=("LO", "HI"), default=None,
                    help=f"decay-time range [s] (default {DEFAULT_TD_RANGE[0]} {DEFAULT_TD_RANGE[1]})")
    ap.add_argument("--n-range", nargs=2, metavar=("LO", "HI"), default=None,
                    help=f"exponent range (default {DEFAULT_N_RANGE[0]} {DEFAULT_N_RANGE[1]})")
    ap.add_argument("--points", nargs=2, metavar=("NT", "NN"), default=None,
                    help=f"sweep points in t_d and n (default {DEFAULT_SWEEP_POINTS[0]} {DEFAULT_SWEEP_POINTS[1]}), "
                         "linearly spaced")
    # the old spelling of --points (--grid is a grid of launch targets in shoot, export, compare-inverse)
    ap.add_argument("--grid", nargs=2, dest="old_grid", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--f0", default=None, metavar="F",
                    help="initial force [N] (default: the model's, F_bal for simple, f_max for rotor)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                    help="override a parameter by its dotted name, e.g. actuator.mass=0.02 (repeatable)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _grid_values(lo: float, hi: float, count: int, what: str) -> np.ndarray:
    from sysid.control.targets import linear_axis

    if count > 1 and hi == lo:
        raise InputError(f"{what}: LO and HI are equal; use 1 point or a wider range")
    return linear_axis(lo, hi, count)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.sweep`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    if args.old_grid is not None:
        if args.points is not None:
            raise InputError("--grid is the old spelling of --points: give one of them")
        sys.stderr.write("warning: sweep --grid NT NN is now --points NT NN (--grid is deprecated here)\n")
        args.points = args.old_grid
    from sysid import load_params, make_model   # torch: after the arguments parsed
    from sysid.control.sweep import sweep_poly
    from sysid.plotting.sweep import sweep_figure

    model = make_model(args.model)
    td_lo, td_hi = parse_range(args.td_range, DEFAULT_TD_RANGE, "--td-range")
    n_lo, n_hi = parse_range(args.n_range, DEFAULT_N_RANGE, "--n-range")
    if args.points is None:
        nt, nn = DEFAULT_SWEEP_POINTS
    else:
        nt = parse_count(args.points[0], "--points: NT", hi=MAX_POINTS)
        nn = parse_count(args.points[1], "--points: NN", hi=MAX_POINTS)
    if nt * nn > MAX_POINTS:
        raise InputError(f"--points: NT * NN must be at most {MAX_POINTS}, got {nt * nn}")
    td = _grid_values(td_lo, td_hi, nt, "--td-range")
    n = _grid_values(n_lo, n_hi, nn, "--n-range")
    f0 = None if args.f0 is None else parse_float(args.f0, "--f0")
    overrides = parse_overrides(args.overrides)
    out_dir = check_out_dir(args.out)
    config = Path(args.config) if args.config is not None else default_config_path()
    inputs = {"--config": config}
    check_output_files(out_dir, OUTPUTS, "--out", inputs)
    params = load_params(config)
    if overrides:
        params = params.with_overrides(overrides, source="--set")

    result = sweep_poly(model, params, td, n, f0=f0, progress=not args.no_progress)
    result.meta.update(config=str(config), overrides=overrides)
    summary = result.summary()
    fig = sweep_figure(result)
    csv_text = result.csv_text()
    json_text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    with AtomicOutputs(inputs=inputs) as out:
        out.stage(out_dir / "sweep.csv", lambda tmp: tmp.write_text(csv_text), what="--out")
        out.stage(out_dir / "sweep.png", lambda tmp: fig.savefig(tmp, format="png", dpi=120), what="--out")
        out.stage(out_dir / "summary.json", lambda tmp: tmp.write_text(json_text), what="--out")
    om, tl = summary["omega_launch_rad_s"], summary["t_launch_s"]
    if om["min"] is None:
        sys.stdout.write(f"{model.name}: no launch on the grid; wrote {out_dir}\n")
    else:
        sys.stdout.write(f"{model.name}: omega {om['min']:.3f}-{om['max']:.3f} rad/s (spread {om['spread']:.3f}), "
                         f"t_launch {tl['min']:.5f}-{tl['max']:.5f} s, {summary['n_launched']}/{summary['n_points']} "
                         f"launched; wrote {out_dir}/sweep.csv, sweep.png, summary.json\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
