"""``python -m learned.export``: export launch profiles for the Arduino player.

Usage::

    python -m learned.export (--checkpoint CKPT | --shoot-grid) [--config configs/catapult.yaml] [--model rotor]
        [--grid W_LO W_HI NW T_LO T_HI NT | --land-grid R_LO R_HI NR T_LO T_HI NT] [--refine]
        [--pwm-hz 62500] [--supply-v V] [--tol-omega 1.5] [--tol-range 0.01] [--tol-t 0.003]
        [--out DIR] [--force] [--no-progress]

For a grid of targets ``(omega* [rad/s], t_launch* [s])`` (default ``--grid 80 98 15 0.06 0.19 15``,
inside the rotordynamics model's full-stroke reachable set, 79.8-99.0 rad/s from 0.06 s on) the
force knots [N] come from

* the shooting solver alone (``--shoot-grid``: :func:`learned.deploy.sources.shooting_source`,
  source ``"shooting"``), or
* the inverse model (``--checkpoint``: :func:`learned.inversion.network.load_inverse` and
  :func:`learned.deploy.sources.inverse_source`, source ``"inverse"``), optionally refined by the
  shooting solver warm-started from its knots (``--refine``, source ``"inverse+shooting"``).

A landing grid (``--land-grid``: ``NR`` ranges from ``R_LO`` to ``R_HI`` m times ``NT`` arrival
times from ``T_LO`` to ``T_HI`` s) keys the table by landing targets instead (``PROFILES_KEY 1``;
the firmware's ``L <range_mm> <t_10us>`` command, ``python -m learned.play --land``): each landing
target becomes its full-stroke launch target (:func:`sysid.control.landing.launch_for_landing`),
which the source solves (the shooting solver with the launch tolerances of
:func:`sysid.control.landing.launch_tolerances`), and a profile is kept when its quantised knots,
re-simulated and flown, land within ``--tol-range`` [m] (default 0.01) and ``--tol-t`` [s] (default
0.001 with ``--land-grid``) of the landing target (:func:`learned.deploy.export.export_table`, "Landing-keyed tables").

Hardware limits: the force limit ``actuator.f_max`` and the driver values behind ``count_max``
are those of ``--config`` (default ``configs/catapult.yaml``), never the checkpoint's; a
checkpoint whose ``actuator.f_max`` or knot ``bounds`` exceed them is refused
(:func:`learned.deploy.export.check_checkpoint_limits`). Without ``--config`` the model that
re-simulates the knots is the checkpoint's own parameter set.

The table is built and checked by :func:`learned.deploy.export.export_table` (which targets are
kept, the safety checks and ``model_hash`` are described there; the calibration in
:mod:`learned.deploy.calibration`) and written to ``DIR`` (default ``out/export``):
``profiles.h``, ``profiles.csv``, ``profiles.json`` and ``report.txt``, atomically and
byte-identical when the command is run twice. An existing ``DIR`` needs ``--force``.
``--tol-omega`` [rad/s] and ``--tol-t`` [s] are the largest misses of a kept, quantised profile.

Bad input exits with status 2 and one line on stderr (``error: ...``) and writes no files.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from sysid._cli import ArgumentParser, parse_float, parse_target_grid, run_cli
from sysid._errors import InputError

from sysid._defaults import DEFAULT_MODEL, MODEL_NAMES

from learned._defaults import DEFAULT_EXPORT_GRID as DEFAULT_GRID
from learned._defaults import DEFAULT_LANDING_TOLERANCES, DEFAULT_TOLERANCES, MAX_TARGETS, OUTPUT_FILES

__all__ = ["main", "build_parser"]

PROG = "python -m learned.export"


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m learned.export``."""
    ap = ArgumentParser(prog=PROG, description="Export launch profiles (signed PWM duty counts) for the Arduino "
                                               "player: C header, CSV, JSON and a budget report.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", default=None, metavar="CKPT", help="inverse-model checkpoint (learned.inverse_net)")
    src.add_argument("--shoot-grid", action="store_true", help="solve every target with the shooting solver")
    ap.add_argument("--config", default=None, metavar="PATH",
                    help="parameter file of the hardware (and, with --checkpoint, of the model; default: "
                         "configs/catapult.yaml, and the checkpoint's model)")
    ap.add_argument("--model", default=None, metavar="{" + ",".join(MODEL_NAMES) + "}",
                    help=f"hybrid model: 'simple' (ideal actuator) or 'rotor' (rotordynamics; default {DEFAULT_MODEL}; "
                         "with --checkpoint: the checkpoint's)")
    grids = ap.add_mutually_exclusive_group()
    grids.add_argument("--grid", nargs=6, default=None, metavar=("W_LO", "W_HI", "NW", "T_LO", "T_HI", "NT"),
                       help="targets: NW rates in [W_LO, W_HI] rad/s times NT launch times in [T_LO, T_HI] s "
                            "(default 80 98 15 0.06 0.19 15)")
    grids.add_argument("--land-grid", nargs=6, default=None, metavar=("R_LO", "R_HI", "NR", "T_LO", "T_HI", "NT"),
                       help="landing targets: NR ranges in [R_LO, R_HI] m times NT arrival times in [T_LO, T_HI] s "
                            "(a landing-keyed table)")
    ap.add_argument("--refine", action="store_true", help="--checkpoint: refine with the shooting solver")
    ap.add_argument("--pwm-hz", default=None, metavar="HZ", help="PWM frequency [Hz] (default: driver.pwm_hz)")
    ap.add_argument("--supply-v", default=None, metavar="V", help="driver supply [V] (default: driver.supply_voltage)")
    ap.add_argument("--tol-omega", default=None, metavar="RAD_S",
                    help=f"keep a quantised profile within this of the target rate (default {DEFAULT_TOLERANCES[0]})")
    ap.add_argument("--tol-range", default=None, metavar="M",
                    help=f"--land-grid: keep a profile whose flown landing is within this of the target range [m] "
                         f"(default {DEFAULT_LANDING_TOLERANCES[0]})")
    ap.add_argument("--tol-t", default=None, metavar="S",
                    help=f"... and within this of the target time [s] (launch time, default {DEFAULT_TOLERANCES[1]}; "
                         f"with --land-grid the arrival time, default {DEFAULT_LANDING_TOLERANCES[1]})")
    ap.add_argument("--robust-friction", default=None, metavar="SCALE",
                    help="re-solve every profile that no longer makes a full stroke with SCALE times the model's "
                         "friction, from its robust neighbours' knots (launch grids; default 0: off; the pipeline "
                         "uses export.robust_friction_scale 1.2)")
    ap.add_argument("--out", default="out/export", metavar="DIR", help="output folder (default out/export)")
    ap.add_argument("--force", action="store_true", help="replace the files of an existing --out folder")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def _parse_grid(items: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    return parse_target_grid(items, MAX_TARGETS)


def _load_inverse(path: Path):
    try:
        from learned.inversion.network import load_inverse
    except ImportError as exc:
        raise InputError(f"--checkpoint: the inverse model (learned.inverse_net) is not available ({exc})") from None
    return load_inverse(path)


def _landing_shooting_tolerances(land, params, tol_r: float, tol_ta: float) -> dict:
    """The shooting source's launch tolerances for a landing grid: half of the landing budget each
    (:func:`sysid.control.landing.launch_tolerances`), so that quantisation has the other half."""
    from sysid.control.landing import launch_for_landing, launch_tolerances
    from sysid.control.targets import grid_targets

    tg = grid_targets(*land)
    lt = launch_for_landing(tg[:, 0], tg[:, 1], params)
    w, t = launch_tolerances(lt.omega_rad_s[lt.ok], params, range_tol=0.5 * tol_r, t_tol=0.5 * tol_ta)
    return {"omega_tol": w, "t_tol": t}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m learned.export`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from sysid import load_params, make_model   # torch: after the arguments parsed
    from sysid._threads import torch_threads
    from sysid._defaults import DEFAULT_KNOT_DT, default_config_path
    from sysid.shoot import parse_land_grid

    from learned.deploy.export import check_checkpoint_limits, export_table
    from learned.deploy.sources import inverse_source, robust_source, shooting_source

    land = parse_land_grid(args.land_grid, max_targets=MAX_TARGETS) if args.land_grid is not None else None
    W, T = (None, None) if land is not None else _parse_grid(args.grid if args.grid is not None
                                                             else [str(v) for v in DEFAULT_GRID])
    pwm_hz = None if args.pwm_hz is None else parse_float(args.pwm_hz, "--pwm-hz")
    supply_v = None if args.supply_v is None else parse_float(args.supply_v, "--supply-v")
    if pwm_hz is not None and pwm_hz <= 0:
        raise InputError(f"--pwm-hz must be > 0, got {args.pwm_hz}")
    if supply_v is not None and supply_v <= 0:
        raise InputError(f"--supply-v must be > 0, got {args.supply_v}")
    tol_w = DEFAULT_TOLERANCES[0] if args.tol_omega is None else parse_float(args.tol_omega, "--tol-omega")
    tol_t = DEFAULT_TOLERANCES[1] if args.tol_t is None else parse_float(args.tol_t, "--tol-t")
    if tol_w <= 0 or tol_t <= 0:
        raise InputError("--tol-omega and --tol-t must be > 0")
    if land is None and args.tol_range is not None:
        raise InputError("--tol-range applies to --land-grid only")
    if land is not None and args.tol_omega is not None:
        raise InputError("--tol-omega applies to launch grids only (--land-grid: --tol-range and --tol-t)")
    tol_r = DEFAULT_LANDING_TOLERANCES[0] if args.tol_range is None else parse_float(args.tol_range, "--tol-range")
    if tol_r <= 0:
        raise InputError("--tol-range must be > 0")
    tol_ta = DEFAULT_LANDING_TOLERANCES[1] if args.tol_t is None else tol_t
    if args.refine and args.checkpoint is None:
        raise InputError("--refine applies to --checkpoint only")
    robust = 0.0 if args.robust_friction is None else parse_float(args.robust_friction, "--robust-friction")
    if not (robust == 0.0 or 1.0 <= robust <= 10.0):
        raise InputError(f"--robust-friction must be 0 (off) or from 1 to 10, got {args.robust_friction}")
    if robust and land is not None:
        raise InputError("--robust-friction applies to launch grids only (not --land-grid)")
    if not args.out.strip():
        raise InputError("--out: empty path")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {args.out!r} exists and is not a folder")
    if out.exists() and not args.force:
        raise InputError(f"--out: {args.out!r} exists (use --force to replace its files)")
    progress = not args.no_progress
    ckpt = None
    if args.checkpoint is not None:
        ckpt = Path(args.checkpoint)
        if not ckpt.is_file():
            raise InputError(f"--checkpoint: no such file {args.checkpoint!r}")
    hw_file = Path(args.config) if args.config is not None else default_config_path()
    hardware = load_params(hw_file)                       # the hardware limits: never a checkpoint's
    t0 = time.perf_counter()
    with torch_threads(1):
        if ckpt is None:
            model = make_model(args.model or DEFAULT_MODEL)
            params = hardware
            kind, knot_dt, n_knots = "shooting", DEFAULT_KNOT_DT, 41
            kw = {} if land is None else _landing_shooting_tolerances(land, params, tol_r, tol_ta)
            fn = shooting_source(model, params, knot_dt=knot_dt, n_knots=n_knots, progress=progress, **kw)
        else:
            policy = _load_inverse(ckpt)
            model = policy.model
            if args.model is not None and args.model != model.name:
                raise InputError(f"--model {args.model}: the checkpoint's model is {model.name!r}")
            check_checkpoint_limits(policy, hardware, ckpt, str(hw_file))
            params = policy.params if args.config is None else hardware
            knot_dt, n_knots = float(policy.knot_dt), int(policy.n_knots)
            kind = "inverse+shooting" if args.refine else "inverse"
            fn = inverse_source(policy, refine=args.refine, model=model, params=params, progress=progress)
        if robust:
            fn = robust_source(fn, model, params, knot_dt=knot_dt, n_knots=n_knots, friction_scale=robust,
                               progress=progress)
        res = export_table(kind, fn, model, params, W, T, pwm_hz=pwm_hz, supply_v=supply_v,
                           tolerances=(tol_w, tol_t), progress=progress, knot_dt=knot_dt, n_knots=n_knots,
                           checkpoint=ckpt, hardware=hardware, hardware_source=str(hw_file), landing_grid=land,
                           landing_tolerances=(tol_r, tol_ta))
        res.write(out, force=args.force, what="--out")
    doc = res.doc
    wall = time.perf_counter() - t0
    b = doc["budget"]
    sys.stdout.write(f"{len(doc['profiles'])}/{doc['n_targets']} targets exported ({len(doc['left_out'])} left out), "
                     f"source {kind}, {doc['bits']}-bit counts (count_max {doc['count_max']}, "
                     f"{doc['newtons_per_count']:.6g} N/count), table {b['table_bytes']} B, flash "
                     f"{b['flash_total_bytes']}/{b['flash_bytes']} B; model_hash {doc['model_hash']}; "
                     f"{wall:.1f} s; wrote {', '.join(OUTPUT_FILES)} in {out}\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
