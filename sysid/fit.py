"""``python -m sysid.fit``: fit rotor mass, damping and friction to camera-tracking trials.

Command line::

    python -m sysid.fit --dataset DIR [--dataset DIR2 ...] [--config configs/catapult.yaml]
        [--fit actuator.mass,actuator.damping,friction.coulomb,friction.static]
        [--friction {coulomb,stribeck}] [--exclude-below OMEGA] [--bounds NAME=LO:HI,...]
        [--starts N] --out RUN_DIR [--force]

This module parses the arguments and calls the library: :func:`sysid.identify.fit_dataset`
(the method is :mod:`sysid.identify.trial_fit`), then :meth:`sysid.identify.FitOutcome.write`.
``RUN_DIR`` gets ``params.yaml``, ``report.json``, ``tracking.png`` and ``trials.png`` together; it
must be new or empty unless ``--force``, and outside the dataset. Several ``--dataset`` folders are
fitted together (:func:`sysid.data.sources.load_datasets`: trial ids become ``FOLDER/ID``, the
report's ``sources`` says what came from where; the same folder twice is refused). Exit status 0 when the fit
converged, 3 when it did not (the files are written); bad input: one line on stderr, exit 2.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Optional

from sysid._cli import ArgumentParser, check_output_files, check_run_folder, flag_names, parse_float, run_cli
from sysid._defaults import DEFAULT_FIT, FRICTION_LAWS, default_config_path
from sysid._errors import InputError

__all__ = ["build_parser", "main"]

PROG = "python -m sysid.fit"
OUTPUTS = ("params.yaml", "report.json", "tracking.png", "trials.png")   # FitOutcome.write
MAX_STARTS = 100   # --starts: each start is a full least-squares fit
#: Library parameter names -> the flags that set them (for error messages).
FLAGS = {"fit": "--fit", "friction": "--friction", "exclude_below": "--exclude-below", "bounds": "--bounds",
         "dataset_dir": "--dataset", "out_dir": "--out", "n_starts": "--starts"}


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.fit``."""
    ap = ArgumentParser(prog=PROG, description="Fit rotor mass, damping and friction to camera-tracking trials.")
    ap.add_argument("--dataset", required=True, action="append", metavar="DIR",
                    help="dataset folder (manifest.csv); repeat it to fit several (ids become FOLDER/ID)")
    ap.add_argument("--config", default=None, metavar="PATH", help=f"start parameters (default {default_config_path()})")
    ap.add_argument("--fit", default=",".join(DEFAULT_FIT), metavar="NAMES", help="comma-separated dotted names")
    ap.add_argument("--friction", default=None, metavar="{" + ",".join(FRICTION_LAWS) + "}",
                    help="friction law (default: the parameter file's friction.law)")
    ap.add_argument("--exclude-below", default=None, metavar="OMEGA",
                    help="leave out profiles whose recorded launch rate is below OMEGA [rad/s]")
    ap.add_argument("--bounds", default=None, metavar="NAME=LO:HI,...", help="bounds (default start/5 .. start*5)")
    ap.add_argument("--starts", default="2", metavar="N", help="optimiser starts (default 2)")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder to create")
    ap.add_argument("--force", action="store_true", help="overwrite an existing run folder's files")
    return ap


def parse_bounds(text: Optional[str]) -> dict[str, tuple[float, float]]:
    """``--bounds NAME=LO:HI,...`` as ``{name: (lo, hi)}`` (one-line :class:`~sysid.InputError`)."""
    out = {}
    if not text:
        return out
    for item in text.split(","):
        name, eq, rng = item.partition("=")
        lo, colon, hi = rng.partition(":")
        if not eq or not colon:
            raise InputError(f"--bounds: expected NAME=LO:HI, got {item!r}")
        out[name.strip()] = (parse_float(lo, f"--bounds {name.strip()} lo"), parse_float(hi, f"--bounds {name.strip()} hi"))
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.fit`` (module notes)."""
    args = build_parser().parse_args(argv)
    from sysid.identify.runner import FitOptions, fit_dataset   # torch: after the arguments parsed
    from sysid.model.params import load_params

    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    exclude = parse_float(args.exclude_below, "--exclude-below") if args.exclude_below is not None else None
    try:
        starts = int(args.starts)
    except ValueError:
        raise InputError(f"--starts must be an integer >= 1, got {args.starts!r}") from None
    if starts > MAX_STARTS:
        raise InputError(f"--starts must be at most {MAX_STARTS}, got {args.starts}")
    config = Path(args.config) if args.config is not None else default_config_path()
    params = load_params(config)
    options = FitOptions(fit=names, friction=args.friction, exclude_below=exclude, bounds=parse_bounds(args.bounds),
                         n_starts=starts, progress=True)
    out = Path(args.out)
    with flag_names(FLAGS):
        from sysid.data.sources import dataset_roots

        options.fitter(params)                       # bad settings fail before anything is read
        folders = dataset_roots(args.dataset, "--dataset")
        for dataset_dir in folders:
            check_run_folder(out, dataset_dir, force=args.force, tool="fit")
        check_output_files(out, OUTPUTS, "--out", {"--config": config})
        outcome = fit_dataset(args.dataset[0] if len(folders) == 1 else folders, params, options, config=config)
        for w in outcome.warnings[:5]:
            sys.stderr.write(f"warning: {w}\n")
        if len(outcome.warnings) > 5:
            sys.stderr.write(f"warning: ... and {len(outcome.warnings) - 5} more rejected trials\n")
        outcome.write(out, force=args.force)
    sys.stdout.write(f"wrote {out}: {outcome.summary()}\n")
    if not outcome.converged:
        sys.stderr.write(f"error: the fit did not converge ({outcome.report['message']}); report written to {out}\n")
        return 3
    return 0


if __name__ == "__main__":
    run_cli(main)
