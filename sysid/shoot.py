"""Command-line direct single shooting: force knots for a target launch, or a whole target map.

Usage::

    python -m sysid.shoot [--config configs/catapult.yaml] [--model rotor]
        (--target OMEGA T_LAUNCH | --land RANGE_M T_ARRIVAL_S | --grid W_LO W_HI NW T_LO T_HI NT --out DIR
         | --land-grid R_LO R_HI NR T_LO T_HI NT --out DIR)
        [--knot-dt 0.005] [--horizon 0.2] [--allow-fizzle | --min-theta RAD]
        [--max-iter N] [--restarts N] [--set key=value ...] [--json] [--plot PNG]

One target (``--target``, rad/s and s): solves it (:func:`sysid.control.shooting.solve_shooting`) and prints
a short summary, or with ``--json`` one JSON object: ``target, achieved: {omega_launch_rad_s,
t_launch_s, theta_launch_rad}, error, distance, knots_N, knot_dt_s, converged, solve_time_s,
peak_tension_N, min_tension_N, full_stroke, ...``. Re-simulating ``knots_N`` with ``python -m
sysid.simulate --knots ... --knot-dt ...`` gives the same ``achieved`` values. ``--plot`` draws
the launch panel of the solution.

A landing target (``--land``, m and s): the full-stroke launch whose ball lands there then
(:func:`sysid.control.landing.solve_landings`: the range fixes the launch rate, the flight time
the launch time), solved as ``--target`` with launch tolerances derived from the landing's, 1 cm
and 1 ms; the JSON adds ``landing_target``, ``launch_target`` and ``flight`` (the achieved launch
flown again: ``range_m``, ``t_arrival_s``, ...) with the landing ``landing_error`` and
``landing_tolerance``; ``converged`` means the flown landing is within them. A landing that no
launch can give (too short, too far, too soon) is reported with ``converged: false`` and its
``reason``, exit status 0.

A landing map (``--land-grid``: ``NR`` ranges from ``R_LO`` to ``R_HI`` m times ``NT`` arrival times
from ``T_LO`` to ``T_HI`` s, one batched solve with the rules of ``--land``;
:func:`sysid.control.landing_map.solve_landing_map`) writes to ``DIR`` the files of ``--grid`` in
landing form: ``targets.csv`` (landing target, launch target, achieved launch and landing,
errors, converged, reachable, reason, knots), ``targets.png``, ``reachable.csv`` and
``reachable.png`` (the reachable set in landing form, range x arrival time, with the flown
``(t_d, n)`` families of the simple and rotordynamics models; ``--model simple`` draws the simple
model's set) and ``summary.json``. ``--reachable`` works as for ``--grid``.

A target map (``--grid``: ``NW`` launch rates from ``W_LO`` to ``W_HI`` rad/s times ``NT`` launch
times from ``T_LO`` to ``T_HI`` s, one batched solve) writes to ``DIR``: ``targets.csv`` (target,
achieved, error, converged, reachable, knots), ``targets.png`` (Fig. 5 a/b/c), ``reachable.csv``
and ``reachable.png`` (the reachable set, :func:`sysid.control.reachable.reachable_set`, against the
``(t_d, n)`` families of the simple and rotordynamics models, :func:`sysid.control.sweep.sweep_poly`) and
``summary.json`` (success rate over the reachable targets, timings, boundary); the library function
is :func:`sysid.control.target_map.solve_target_map`. ``--reachable``
chooses where the reachable set is searched: at the map's launch times and beyond, over the whole
range of launch times (``extend``, default), at the map's launch times only (``grid``), or not at
all (``off``: no ``reachable.*`` files, no success rate).

A target outside the reachable set is not an error: its closest point is reported with
``converged: false`` and its ``distance`` (exit status 0). Malformed input (unparsable or
non-finite numbers, ``OMEGA <= 0``, ``T_LAUNCH <= 0``, empty or reversed ranges, a horizon that
is not a multiple of the knot interval) exits with status 2 and one line on stderr.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from sysid._cli import (ArgumentParser, AtomicOutputs, check_out_dir, check_output_files, check_output_path,
                        parse_count, parse_float, parse_overrides, parse_target_grid, run_cli)
from sysid._defaults import (DEFAULT_HORIZON, DEFAULT_KNOT_DT, DEFAULT_MODEL, MODEL_NAMES, REACHABLE_MODES,
                             default_config_path)
from sysid._errors import InputError

__all__ = ["main", "build_parser", "parse_land_grid", "MAX_TARGETS"]

PROG = "python -m sysid.shoot"
MAX_TARGETS = 10_000
MAX_KNOTS = 1000
MAP_OUTPUTS = ("targets.csv", "targets.png", "reachable.csv", "reachable.png", "summary.json")


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.shoot``."""
    ap = ArgumentParser(prog=PROG, description="Direct single shooting over force knots: hit a target launch "
                                               "rate and time, or map a grid of targets and the reachable set.")
    ap.add_argument("--config", default=None, metavar="PATH", help=f"parameter file (default: {default_config_path()})")
    ap.add_argument("--model", default=DEFAULT_MODEL, metavar="{" + ",".join(MODEL_NAMES) + "}",
                    help=f"hybrid model: 'simple' (ideal actuator) or 'rotor' (rotordynamics; default {DEFAULT_MODEL})")
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--target", nargs=2, metavar=("OMEGA", "T_LAUNCH"),
                      help="target launch rate [rad/s] and launch time [s] (from the command start)")
    what.add_argument("--land", nargs=2, metavar=("RANGE_M", "T_ARRIVAL_S"),
                      help="landing target: the ball lands RANGE_M [m] from the knee at T_ARRIVAL_S [s] after the "
                           "command start (a full-stroke launch; the flight of the launcher group)")
    what.add_argument("--grid", nargs=6, metavar=("W_LO", "W_HI", "NW", "T_LO", "T_HI", "NT"),
                      help="target map: NW rates in [W_LO, W_HI] rad/s times NT times in [T_LO, T_HI] s")
    what.add_argument("--land-grid", nargs=6, metavar=("R_LO", "R_HI", "NR", "T_LO", "T_HI", "NT"),
                      help="landing map: NR ranges in [R_LO, R_HI] m times NT arrival times in [T_LO, T_HI] s")
    ap.add_argument("--out", default=None, metavar="DIR", help="output folder of --grid and --land-grid")
    ap.add_argument("--knot-dt", default=None, metavar="DT", help=f"knot interval [s] (default {DEFAULT_KNOT_DT})")
    ap.add_argument("--horizon", default=None, metavar="T",
                    help=f"time of the last knot [s] (default {DEFAULT_HORIZON}: 41 knots at 5 ms)")
    ang = ap.add_mutually_exclusive_group()
    ang.add_argument("--allow-fizzle", action="store_true",
                     help="accept launches before the spring's end (theta < theta_k: the fizzle branch); "
                          "default: require a full stroke")
    ang.add_argument("--min-theta", default=None, metavar="RAD", help="require a launch angle >= RAD [rad]")
    ap.add_argument("--max-iter", default=None, metavar="N", help="Levenberg-Marquardt iterations per pass (default 30)")
    ap.add_argument("--restarts", default=None, metavar="N", help="further starts per failed target (default 4)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                    help="override a parameter by its dotted name, e.g. actuator.f_max=4 (repeatable)")
    ap.add_argument("--reachable", default="extend", choices=REACHABLE_MODES,
                    help="--grid, --land-grid: search the reachable set at the map's launch times and beyond, over its "
                         "whole time range (extend, default), at the map's launch times only (grid), or not at all (off)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ap.add_argument("--plot", default=None, metavar="PNG", help="--target: draw the launch panel of the solution")
    ap.add_argument("--threads", default="1", metavar="N",
                    help="torch intra-op threads (default 1: the batched tensors are small)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


# ----------------------------------------------------------------------------- parsing
def _count(text: str, what: str, hi: int) -> int:
    return parse_count(text, what, lo=1, hi=hi)


def _positive_pair(items: Sequence[str], flag: str, names: tuple[str, str], units: tuple[str, str]) -> tuple[float, float]:
    """Two numbers of ``flag``, each > 0, or a one-line :class:`~sysid.InputError` naming the flag and the value."""
    out = []
    for text, name, unit in zip(items, names, units):
        v = parse_float(text, f"{flag}: {name}")
        if v <= 0:
            raise InputError(f"{flag}: {name} must be > 0 {unit}, got {text}")
        out.append(v)
    return out[0], out[1]


def _parse_target(items: Sequence[str]) -> tuple[float, float]:
    return _positive_pair(items, "--target", ("OMEGA", "T_LAUNCH"), ("rad/s", "s"))


def _parse_land(items: Sequence[str]) -> tuple[float, float]:
    return _positive_pair(items, "--land", ("RANGE_M", "T_ARRIVAL_S"), ("m", "s"))


def _landing_row(land: tuple[float, float], row: dict, params, lr) -> dict:
    """The landing part of a ``--land`` result: the targets, the achieved launch flown again, the verdict."""
    import torch

    from sysid.solver.flight import fly

    ach = row["achieved"]
    out = {"landing_target": {"range_m": land[0], "t_arrival_s": land[1]},
           "launch_target": dict(row["target"]), "flight": None, "landing_error": None,
           "landing_tolerance": {"range_m": lr.tolerances["range_m"], "t_arrival_s": lr.tolerances["t_arrival_s"]},
           "converged": bool(lr.converged[0])}
    if not lr.converged[0]:
        out["reason"] = lr.reasons[0]
    if ach["omega_launch_rad_s"] is not None:
        f = fly(torch.tensor([ach["omega_launch_rad_s"]], dtype=torch.float64),
                torch.tensor([ach["theta_launch_rad"]], dtype=torch.float64),
                torch.tensor([ach["t_launch_s"]], dtype=torch.float64), params)
        out["flight"] = f.summary(0)
        if out["flight"] is not None:
            out["landing_error"] = {"range_m": out["flight"]["range_m"] - land[0],
                                    "t_arrival_s": out["flight"]["t_arrival_s"] - land[1]}
    return out


def parse_land_grid(items: Sequence[str], flag: str = "--land-grid", max_targets: int = MAX_TARGETS,
                    max_count: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """``R_LO R_HI NR T_LO T_HI NT`` of ``flag`` as its axes ``(ranges (NR,) [m], arrival times (NT,) [s])``.

    One-line :class:`~sysid.InputError` naming the flag and the field, with the rules of ``--grid``
    (:func:`sysid._cli.parse_target_grid`): numbers, ``R_LO > 0`` and ``T_LO > 0``, ordered ends,
    counts in ``[1, max_count]``, at most ``max_targets`` targets.
    """
    names = {"W_LO": "R_LO", "W_HI": "R_HI", "NW": "NR", "rad/s": "m"}
    try:
        return parse_target_grid(items, max_targets, max_count)
    except InputError as exc:
        msg = str(exc).replace("--grid", flag)
        for a, b in names.items():
            msg = msg.replace(a, b)
        raise InputError(msg) from None


def _parse_grid(items: Sequence[str]) -> np.ndarray:
    from sysid.control.targets import grid_targets

    W, T = parse_target_grid(items, MAX_TARGETS)
    return grid_targets(W, T)


def _plot_path(text: str) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not text.strip():
        raise InputError("--plot: empty path")
    p = Path(text)
    if p.is_dir():
        raise InputError(f"--plot: {text!r} is a directory")
    fmt = p.suffix.lower().lstrip(".") or "png"
    if fmt not in FigureCanvasAgg.get_supported_filetypes():
        raise InputError(f"--plot: unsupported file type {fmt!r}")
    return p


# ----------------------------------------------------------------------------- outputs
def _text_summary(row: dict) -> str:
    tg, ach, err = row["target"], row["achieved"], row["error"]
    status = "converged" if row["converged"] else "NOT reached (closest point found)"
    lines = [f"target   omega {tg['omega_launch_rad_s']:.4f} rad/s, t_launch {tg['t_launch_s']:.5f} s",
             f"achieved omega {ach['omega_launch_rad_s']:.4f} rad/s, t_launch {ach['t_launch_s']:.5f} s"
             f" (error {err['omega_rad_s']:+.4f} rad/s, {err['t_s'] * 1e3:+.4f} ms; distance {row['distance']:.4g})"
             if ach["omega_launch_rad_s"] is not None else "achieved: no launch",
             f"status   {status}, {'full stroke' if row['full_stroke'] else 'launch before theta_k'}, "
             f"{row['iterations']} iterations, {row['attempts']} starts, {row['solve_time_s']:.2f} s",
             f"tension  {row['min_tension_N']:.3f} to {row['peak_tension_N']:.3f} N" if row["min_tension_N"] is not None
             else "tension  -",
             "knots_N  " + ",".join(repr(v) for v in row["knots_N"]) + f"  (every {row['knot_dt_s']:g} s)"]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.shoot`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from sysid import load_params, make_model   # torch: after the arguments parsed
    from sysid.control.shooting import ShootingProblem
    from sysid.control.target_map import solve_target_map
    from sysid.control.evaluation import n_knots_for
    from sysid._threads import torch_threads

    model = make_model(args.model)
    land = _parse_land(args.land) if args.land is not None else None
    if (args.land is not None or args.land_grid is not None) and (args.allow_fizzle or args.min_theta is not None):
        flag = "--land" if args.land is not None else "--land-grid"
        raise InputError(f"{flag} needs a full-stroke launch (the launch angle is theta_k): drop --allow-fizzle/--min-theta")
    land_axes = parse_land_grid(args.land_grid) if args.land_grid is not None else None
    targets = (np.array([_parse_target(args.target)]) if args.target is not None else
               np.array([[1.0, 1.0]]) if (land is not None or land_axes is not None) else _parse_grid(args.grid))
    knot_dt = DEFAULT_KNOT_DT if args.knot_dt is None else parse_float(args.knot_dt, "--knot-dt")
    if knot_dt <= 0:
        raise InputError(f"--knot-dt must be > 0, got {args.knot_dt}")
    horizon = DEFAULT_HORIZON if args.horizon is None else parse_float(args.horizon, "--horizon")
    if horizon < 0:
        raise InputError(f"--horizon must be >= 0, got {args.horizon}")
    try:
        n_knots = n_knots_for(horizon, knot_dt)
    except InputError as exc:
        raise InputError(f"--horizon/--knot-dt: {exc}".replace("shooting: ", "")) from None
    if n_knots > MAX_KNOTS:
        raise InputError(f"--horizon/--knot-dt: at most {MAX_KNOTS} knots, got {n_knots}")
    min_theta = None if args.min_theta is None else parse_float(args.min_theta, "--min-theta")
    kw: dict[str, Any] = {}
    if args.max_iter is not None:
        kw["max_iter"] = _count(args.max_iter, "--max-iter", 10_000)
    if args.restarts is not None:
        kw["restarts"] = parse_count(args.restarts, "--restarts", lo=0, hi=100)
    threads = _count(args.threads, "--threads", 256)
    overrides = parse_overrides(args.overrides)
    if args.grid is not None or args.land_grid is not None:
        flag = "--grid" if args.grid is not None else "--land-grid"
        if args.out is None:
            raise InputError(f"{flag} needs --out DIR")
        if args.plot is not None:
            raise InputError(f"--plot applies to --target and --land only ({flag} writes its figures to --out)")
        out_dir = check_out_dir(args.out)
    elif args.out is not None:
        raise InputError("--out applies to --grid and --land-grid only")
    plot = _plot_path(args.plot) if args.plot is not None else None
    config = Path(args.config) if args.config is not None else default_config_path()
    inputs = {"--config": config}
    if args.grid is not None or args.land_grid is not None:
        check_output_files(out_dir, MAP_OUTPUTS, "--out", inputs)
    if plot is not None:
        check_output_path(plot, "--plot", inputs)
    params = load_params(config)
    if overrides:
        params = params.with_overrides(overrides, source="--set")
    progress = not args.no_progress
    if land_axes is not None:
        from sysid.control.landing_map import solve_landing_map

        with torch_threads(threads):
            lm = solve_landing_map(model, params, *land_axes, reachable=args.reachable, progress=progress,
                                   knot_dt=knot_dt, horizon=horizon, **kw)
            summary = lm.summary({"config": str(config), "overrides": overrides})
            lm.write(out_dir, summary, what="--out")
        if args.json:
            sys.stdout.write(json.dumps(summary, allow_nan=False) + "\n")
        else:
            sys.stdout.write(_land_map_text(lm, summary, out_dir))
        return 0
    landing = None
    if land is not None:
        from sysid.control.landing import solve_landings

        with torch_threads(threads):
            landing = solve_landings(model, params, [land], knot_dt=knot_dt, horizon=horizon, progress=progress, **kw)
        if not landing.launch.ok[0]:
            row = {"landing_target": {"range_m": land[0], "t_arrival_s": land[1]}, "converged": False,
                   "reason": landing.reasons[0], "model": model.name, "config": str(config), "overrides": overrides}
            sys.stdout.write(json.dumps(row, allow_nan=False) + "\n" if args.json else
                             f"landing target ({land[0]:g} m, {land[1]:g} s) cannot be reached: {landing.reasons[0]}\n")
            return 0
        targets = np.array([[float(landing.launch.omega_rad_s[0]), float(landing.launch.t_launch_s[0])]])

    with torch_threads(threads):
        problem = ShootingProblem(model, params, targets, knot_dt=knot_dt, horizon=horizon,
                                  full_stroke=not args.allow_fizzle, min_theta=min_theta, **kw)
        if args.target is not None or land is not None:
            result = problem.solve(progress=progress) if landing is None else landing.shooting
            row = result.row(0)
            row.update(model=model.name, config=str(config), overrides=overrides)
            if land is not None:
                row.update(_landing_row(land, row, params, landing))
            if plot is not None:
                import torch

                from sysid.plotting.launch import launch_figure
                from sysid.model.profiles import Knots
                from sysid.solver.simulator import simulate

                prof = Knots(torch.as_tensor(result.knots[:1]), knot_dt)
                sim = simulate(model, params, prof, dense=True, throw=False)
                fig = launch_figure(sim, model, params, prof, title=(
                    f"shooting: target ({targets[0, 0]:g} rad/s, {targets[0, 1]:g} s) -> "
                    f"({row['achieved']['omega_launch_rad_s'] or float('nan'):.3f} rad/s, "
                    f"{row['achieved']['t_launch_s'] or float('nan'):.5f} s)"))
                with AtomicOutputs(inputs=inputs) as out:
                    out.stage(plot, lambda tmp: fig.savefig(tmp, format=plot.suffix.lstrip(".") or "png", dpi=120),
                              what="--plot")
            sys.stdout.write(json.dumps(row, allow_nan=False) + "\n" if args.json else _text_summary(row))
            return 0
        tm = solve_target_map(problem, reachable=args.reachable, progress=progress)
        summary = tm.summary({"config": str(config), "overrides": overrides})
        tm.write(out_dir, summary, what="--out")
    if args.json:
        sys.stdout.write(json.dumps({k: v for k, v in summary.items() if k not in ("sweeps",)}, allow_nan=False) + "\n")
    else:
        sys.stdout.write(_map_text(tm, summary, out_dir))
    return 0


def _land_map_text(lm, summary: dict, out_dir: Path) -> str:
    """The one-line report of ``--land-grid`` on stdout."""
    n, tol = summary["n_targets"], summary["tolerance"]
    text = (f"{summary['n_converged']}/{n} landing targets hit within {tol['range_m'] * 100:g} cm and "
            f"{tol['t_arrival_s'] * 1e3:g} ms ({summary['n_without_launch']} without a launch); map "
            f"{summary['map_wall_time_s']:.1f} s, total {summary['total_wall_time_s']:.1f} s")
    ls = summary["landing_set"]
    if ls is not None:
        text += (f"; {summary['n_reachable_converged']}/{summary['n_reachable']} of the reachable ones; reachable "
                 f"ranges {ls['range_min_m']:.3f}-{ls['range_max_m']:.3f} m, arrival {ls['t_arrival_min_s']:.3f}-"
                 f"{ls['t_arrival_max_s']:.3f} s")
    names = ", ".join(sorted(p.name for p in out_dir.iterdir() if p.suffix in (".csv", ".png", ".json")))
    return text + f"; wrote {names} in {out_dir}\n"


def _map_text(tm, summary: dict, out_dir: Path) -> str:
    """The one-line report of ``--grid`` on stdout."""
    rate, t_map, n = summary["success_rate_reachable"], summary["map_wall_time_s"], summary["n_targets"]
    text = (f"{summary['n_converged']}/{n} targets converged; map {t_map:.1f} s "
            f"({summary['time_per_target_s']:.3f} s per target), total {summary['total_wall_time_s']:.1f} s")
    rs = tm.reachable_set
    if rs is not None:
        rsum = summary["reachable"]
        text += (f"; {summary['n_reachable_converged']}/{summary['n_reachable']} of the reachable ones "
                 f"({(rate or 0) * 100:.1f} %); reachable omega "
                 f"{rsum['omega_min_rad_s']:.3f}-{rsum['omega_max_rad_s']:.3f} rad/s, t_launch "
                 f"{rs.t_fastest:.4f}-{rs.t_latest:.4f} s")
    names = ", ".join(sorted(p.name for p in out_dir.iterdir() if p.suffix in (".csv", ".png", ".json")))
    return text + f"; wrote {names} in {out_dir}\n"


if __name__ == "__main__":
    run_cli(main)
