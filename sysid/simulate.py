"""Command-line simulation of one catapult launch (a stable contract: scripts depend on it).

Usage::

    python -m sysid.simulate [--config configs/catapult.yaml] [--model {simple,rotor}]
        (--poly T_D N [--f0 F] | --knots F1,F2,... [--knot-dt 0.005])
        [--set key.path=value ...] [--trajectory out.csv] [--plot out.png]

Stdout is one JSON object: ``model, status, failure, launched, t_launch_s, omega_launch_rad_s,
theta_launch_rad, t_release_s, modes`` (``[[state, t_enter_s], ...]``), ``peak_tension_N,
min_tension_N, command_clipped`` (from :meth:`sysid.SimResult.summary`), ``flight`` (the ball's
flight from that launch, :func:`sysid.solver.flight.fly`: ``range_m, flight_time_s, t_arrival_s,
apex_m, launch_speed_m_s, launch_angle_rad, release_x_m, release_y_m``; null without a launch),
``f0_N`` (the
initial raw command: ``--f0`` or the model's default for ``--poly``, the first knot for
``--knots``), ``command`` (the command spec), ``config`` and ``overrides``. ``status`` is
``launched``, ``not_launched`` (no launch within the horizon) or ``failed`` (the simulation
broke down: a non-finite state, too many hybrid transitions, the step limit), with the reason in
``failure`` (else null); a failed simulation still prints its JSON (exit status 0) and a warning
line on stderr. A warning line also goes to stderr when the model clipped the command.

``--trajectory`` writes a CSV with columns ``t_s, theta_rad, theta_dot_rad_s``, (rotor:
``x_m, x_dot_m_s``), ``command_N, delivered_N, tension_N, state``; ``--plot`` draws the
Fig. 4(c)/(f) panel with the ball's flight beside it (:func:`sysid.plotting.launch.launch_figure`).
Both are written atomically,
and only after the simulation succeeded, to a new path or over a regular file: an existing
directory, FIFO, device node, socket or symbolic link, or the ``--config`` file itself, is
refused before the simulation runs (:func:`sysid._cli.check_output_path`).

Bad input (unparsable or non-finite numbers, ``t_d <= 0``, ``n <= 0``, a missing or invalid
config, an unknown ``--set`` key, a wrong knot count, an unknown model) exits with status 2
and one line on stderr (:func:`sysid._cli.run_cli`).

This module is a thin layer over the library: :func:`sysid.load_params`,
:meth:`sysid.CatapultParams.with_overrides`, :func:`sysid.make_model`,
:class:`sysid.PolyDecay` / :class:`sysid.Knots` and :func:`sysid.simulate`.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

from sysid._cli import ArgumentParser, AtomicOutputs, check_output_path, parse_float, parse_overrides, run_cli
from sysid._defaults import DEFAULT_KNOT_DT, DEFAULT_MODEL, MODEL_NAMES, default_config_path
from sysid._errors import InputError

__all__ = ["main", "build_parser", "MAX_KNOTS", "trajectory_csv"]

MAX_KNOTS = 1000  # --knots accepts 1..MAX_KNOTS values
PROG = "python -m sysid.simulate"

# CSV column -> trajectory column (Trajectory.row); rotor-only columns are skipped when absent
_CSV_COLUMNS = (
    ("t_s", "t"),
    ("theta_rad", "theta"),
    ("theta_dot_rad_s", "theta_dot"),
    ("x_m", "x"),
    ("x_dot_m_s", "x_dot"),
    ("command_N", "command"),
    ("delivered_N", "delivered"),
    ("tension_N", "tension"),
    ("state", "state"),
)


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.simulate``."""
    ap = ArgumentParser(
        prog=PROG,
        description="Simulate one launch of the grasshopper-leg catapult and print its summary as JSON.",
    )
    ap.add_argument("--config", default=None, metavar="PATH",
                    help=f"parameter file (default: {default_config_path()})")
    ap.add_argument("--model", default=DEFAULT_MODEL, metavar="{" + ",".join(MODEL_NAMES) + "}",
                    help=f"hybrid model: 'simple' (ideal actuator) or 'rotor' (rotordynamics; default {DEFAULT_MODEL})")
    cmd = ap.add_mutually_exclusive_group(required=True)
    cmd.add_argument("--poly", nargs=2, metavar=("T_D", "N"),
                     help="polynomial decay f0 (1 - (t/T_D)^N) for t < T_D [s], else 0 (eq. 7)")
    cmd.add_argument("--knots", metavar="F1,F2,...",
                     help=f"commanded force knots [N], comma-separated, 1 to {MAX_KNOTS} values, "
                          "linearly interpolated, the last one held")
    ap.add_argument("--f0", default=None, metavar="F",
                    help="initial force of --poly [N] (default: the model's, F_bal for simple, f_max for rotor)")
    ap.add_argument("--knot-dt", default=None, metavar="DT",
                    help=f"knot interval of --knots [s] (default {DEFAULT_KNOT_DT})")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                    help="override a parameter by its dotted name, e.g. actuator.mass=0.02 (repeatable)")
    ap.add_argument("--trajectory", default=None, metavar="CSV", help="write the dense trajectory as CSV")
    ap.add_argument("--plot", default=None, metavar="PNG", help="draw the force / angle / rate panel")
    return ap


# ----------------------------------------------------------------------------- input parsing
def _parse_poly(args) -> dict[str, Any]:
    t_text, n_text = args.poly
    t_d = parse_float(t_text, "--poly: t_d")
    n = parse_float(n_text, "--poly: n")
    if t_d <= 0:
        raise InputError(f"--poly: t_d must be > 0, got {t_text}")
    if n <= 0:
        raise InputError(f"--poly: n must be > 0, got {n_text}")
    if args.knot_dt is not None:
        raise InputError("--knot-dt applies to --knots only")
    spec: dict[str, Any] = {"kind": "poly", "t_d_s": t_d, "n": n}
    if args.f0 is not None:
        spec["f0_N"] = parse_float(args.f0, "--f0")
    return spec


def _parse_knots(args) -> dict[str, Any]:
    if args.f0 is not None:
        raise InputError("--f0 applies to --poly only")
    text = args.knots.strip()
    items = [s.strip() for s in text.split(",")] if text else []
    if not 1 <= len(items) <= MAX_KNOTS:
        raise InputError(f"--knots: expected 1 to {MAX_KNOTS} values, got {len(items)}")
    values = [parse_float(s, f"--knots: value {k + 1}") for k, s in enumerate(items)]
    knot_dt = DEFAULT_KNOT_DT if args.knot_dt is None else parse_float(args.knot_dt, "--knot-dt")
    if knot_dt <= 0:
        raise InputError(f"--knot-dt must be > 0, got {args.knot_dt}")
    return {"kind": "knots", "knot_dt_s": knot_dt, "n_knots": len(values), "values_N": values}


def _inputs(args) -> dict[str, Path]:
    """The files the command reads, by option (outputs must not be one of them)."""
    return {"--config": Path(args.config) if args.config is not None else default_config_path()}


def _check_output_paths(args) -> None:
    paths = {}
    for opt, value in (("--trajectory", args.trajectory), ("--plot", args.plot)):
        if value is None:
            continue
        if not value.strip():
            raise InputError(f"{opt}: empty path")
        p = Path(value)
        if p.is_dir():
            raise InputError(f"{opt}: {value!r} is a directory")
        check_output_path(p, opt, _inputs(args))
        paths[opt] = p.resolve()
    if len(paths) == 2 and paths["--trajectory"] == paths["--plot"]:
        raise InputError("--trajectory and --plot name the same file")
    if args.plot is not None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fmt = _plot_format(args.plot)
        supported = FigureCanvasAgg.get_supported_filetypes()
        if fmt not in supported:
            raise InputError(f"--plot: unsupported file type {fmt!r} (use one of {', '.join(sorted(supported))})")


def _plot_format(path: str) -> str:
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix or "png"


# ----------------------------------------------------------------------------- outputs
def trajectory_csv(row: dict, fmt=repr) -> str:
    """CSV text of one trajectory row (:meth:`sysid.Trajectory.row`), header first; floats via ``fmt``
    (default ``repr``: the shortest text that reads back to the same float)."""
    cols = [(name, key) for name, key in _CSV_COLUMNS if key in row]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([name for name, _ in cols])
    n = len(row["t"])
    data = [row[key] for _, key in cols]
    for i in range(n):
        w.writerow([str(c[i]) if name == "state" else fmt(float(c[i])) for (name, _), c in zip(cols, data)])
    return buf.getvalue()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.simulate`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from sysid import Knots, PolyDecay, load_params, make_model   # torch: after the arguments parsed
    from sysid.solver.simulator import simulate


    # --- everything the user typed is checked before anything runs or is written
    model = make_model(args.model)
    spec = _parse_poly(args) if args.poly is not None else _parse_knots(args)
    overrides = parse_overrides(args.overrides)
    _check_output_paths(args)
    config = Path(args.config) if args.config is not None else default_config_path()
    params = load_params(config)
    if overrides:
        params = params.with_overrides(overrides, source="--set")

    # --- the library does the work
    if spec["kind"] == "poly":
        f0 = spec.get("f0_N")
        if f0 is None:
            f0 = float(model.default_f0(params))
            spec["f0_N"] = f0
        profile = PolyDecay(f0, spec["t_d_s"], spec["n"])
    else:
        f0 = spec["values_N"][0]
        profile = Knots(spec["values_N"], knot_dt=spec["knot_dt_s"])
    dense = args.trajectory is not None or args.plot is not None
    result = simulate(model, params, profile, dense=dense, throw=False)

    summary = result.summary(0)
    from sysid.solver.flight import fly

    flight = fly(result.omega_launch.detach(), result.theta_launch.detach(), result.t_launch.detach(), params,
                 trajectory=args.plot is not None)
    summary["flight"] = flight.summary(0)
    summary["f0_N"] = float(f0)
    summary["command"] = spec
    summary["config"] = str(config)
    summary["overrides"] = overrides

    # --- outputs: staged, then moved into place together
    if dense:
        with AtomicOutputs(inputs=_inputs(args)) as out:
            if args.trajectory is not None:
                text = trajectory_csv(result.trajectory.row(0))
                out.stage(args.trajectory, lambda tmp: tmp.write_text(text), what="--trajectory")
            if args.plot is not None:
                from sysid.plotting.launch import launch_figure

                fig = launch_figure(result, model, params, profile, flight=flight)
                out.stage(args.plot, lambda tmp: fig.savefig(tmp, format=_plot_format(args.plot), dpi=120),
                          what="--plot")

    if summary["command_clipped"]:
        lo, hi = (float(v) for v in model.command_limits(params))
        limits = f"[{lo:g}, {hi:g}] N" if hi < float("inf") else f">= {lo:g} N"
        sys.stderr.write(f"warning: the {model.name} model clipped the command to {limits}\n")
    if summary["status"] == "failed":
        sys.stderr.write(f"warning: the simulation failed: {summary['failure']}\n")
    sys.stdout.write(json.dumps(summary, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
