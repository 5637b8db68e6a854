"""``python -m sysid.rig``: write a virtual-rig dataset (the library is :mod:`sysid.synth`).

Command line::

    python -m sysid.rig --config configs/catapult.yaml --profiles SPEC --trials 5 --seed S --out DIR
        [--table-format csv.gz|csv|parquet] [--kappa K] [--lam L] [--sync] [--post-launch NAME[:V...]]
    python -m sysid.rig --plan RUN/export/record [--truth DATASET/truth.json] --seed S --out DIR [--trials N]

``SPEC`` is ``v1`` or ``v2`` (the 20 and 30 profiles of ``datasets/virtual-rig-v1``, ``-v2``), a
YAML file (a list of ``{id, kind: poly, f0_N, t_d_s, n}`` / ``{id, kind: knots, knot_dt_s,
knots_N: [...]}``), or an inline list ``poly:T_D:N[:F0],knots:F1;F2;...[@DT]``
(:func:`sysid.synth.profile_sets.parse_profiles`). ``--sync`` writes each trial's command start in
camera time as the manifest's ``t_trigger_s`` (a synchronised trigger); ``--post-launch`` chooses what
the unloaded arm does after the launch (:func:`sysid.synth.post_launch.parse_post_launch`). ``DIR`` receives ``manifest.csv``,
``trials/<trial_id>.csv.gz``, ``README.md`` and ``truth.json`` (the rig's true parameters: no
fitter or network may read it). All files are written atomically; the same command reproduces
them byte for byte (fixed seed, fixed float formatting, gzip with ``mtime=0``) on a machine with
the same library versions. ``--kappa`` and ``--lam`` set the film of the rig's friction law
(:class:`sysid.model.friction.LowSpeedFriction`; ``datasets/virtual-rig-v2``: 2.5 and 14).

``DIR`` may be new, empty or an earlier rig dataset; any other dataset is refused. Regenerating
removes only the earlier run's trial tables (``trials/<name>.<ext>`` listed by its manifest, in a
folder holding the rig's ``README.md`` and ``truth.json``) that the new run does not write; other
manifest entries (absolute paths, ``..``, other folders, symbolic links) are left alone
(:func:`sysid.synth.writer.check_destination`).

Every input is checked before the simulation; an error is one line on stderr, exit status 2.
``--plan DIR`` records a recording plan (an export's ``record/`` folder: its manifest lists the
table's profiles and the trials to record, :mod:`learned.deploy.record_plan`) instead of
``--profiles``: on the rig of ``--truth`` (a rig dataset's ``truth.json``: the rig that made it,
which the pipeline's closed loop replays tables on) or else of ``--config``/``--kappa``/``--lam``,
with the trigger synchronised, and ``plan.csv`` copied beside the manifest
(:func:`sysid.synth.plan.record_plan`).

``--trials`` is at most 10 000 and profiles x trials at most 100 000 (a manifest's limit,
:data:`sysid.data.format.MAX_TRIALS`), so that no command line can run for days.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Optional

from sysid._cli import ArgumentParser, parse_count, parse_float, run_cli
from sysid._defaults import MAX_TRIALS, TRIAL_FORMATS, default_config_path
from sysid._errors import InputError

__all__ = ["main", "build_parser"]

PROG = "python -m sysid.rig"
MAX_TRIALS_PER_PROFILE = 10_000   # --trials; profiles x trials is bounded by a manifest's MAX_TRIALS too
MAX_SEED = 2**63 - 1


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.rig``."""
    ap = ArgumentParser(prog=PROG, description="Virtual rig: write synthetic camera-tracking trials as a dataset.")
    ap.add_argument("--config", default=None, metavar="PATH", help=f"parameter file (default: {default_config_path()})")
    ap.add_argument("--profiles", default=None, metavar="SPEC",
                    help="v1, v2, a YAML list of profiles, or poly:T_D:N[:F0],knots:F1;F2;...[@DT]")
    ap.add_argument("--plan", default=None, metavar="DIR",
                    help="record a recording plan (RUN/export/record: its manifest's profiles) instead of --profiles")
    ap.add_argument("--truth", default=None, metavar="FILE",
                    help="with --plan: the rig of this truth.json (a rig dataset's; default: --config, --kappa, --lam)")
    ap.add_argument("--trials", default=None, metavar="N", help="trials per profile (default 5; --plan: the plan's)")
    ap.add_argument("--seed", required=True, metavar="S", help="random seed (an integer >= 0)")
    ap.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    ap.add_argument("--sync", action="store_true",
                    help="synchronise the trigger: write each trial's command start (camera time) as t_trigger_s")
    ap.add_argument("--post-launch", default=None, metavar="NAME[:V...]",
                    help="what the unloaded arm does after the launch: gentle (default), hard-stop[:STOP_S], "
                         "bounce[:GAP:RESTITUTION...], free[:DECEL]")
    ap.add_argument("--table-format", default=None, metavar="{" + ",".join(TRIAL_FORMATS) + "}",
                    help="format of the trial tables written (default csv.gz)")
    # the old spelling of --table-format (--format is the tracker's file format read by import-tracks)
    ap.add_argument("--format", dest="old_format", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--kappa", default=None, metavar="K",
                    help="film drag in units of actuator.damping (default 5; datasets/virtual-rig-v2: 2.5)")
    ap.add_argument("--lam", default=None, metavar="L",
                    help="film thinning speed in units of friction.stribeck_velocity (default 3; v2: 14)")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.rig`` (module notes): parse, check, simulate, write, summarise."""
    args = build_parser().parse_args(argv)
    if args.old_format is not None:
        if args.table_format is not None:
            raise InputError("--format is the old spelling of --table-format: give one of them")
        sys.stderr.write("warning: rig --format is now --table-format (--format is deprecated here)\n")
    args.format = args.table_format or args.old_format or "csv.gz"
    if (args.profiles is None) == (args.plan is None):
        raise InputError("give one of --profiles SPEC and --plan DIR")
    if args.plan is not None:
        return _record_plan(args)
    if args.truth is not None:
        raise InputError("--truth goes with --plan (a --profiles run is made on the rig of --config, --kappa, --lam)")
    from sysid.model.hybrid import FULL_STROKE_EPS   # torch: after the arguments parsed
    from sysid.model.params import load_params
    from sysid.synth.profile_sets import parse_profiles
    from sysid.synth.rig import run_rig
    from sysid.synth.settings import RigSettings
    from sysid.synth.writer import check_destination, parquet_available, write_dataset

    trials = parse_count(args.trials or "5", "--trials", lo=1, hi=MAX_TRIALS_PER_PROFILE)
    seed = parse_count(args.seed, "--seed", lo=0, hi=MAX_SEED)
    if args.format not in TRIAL_FORMATS:
        raise InputError(f"--table-format must be csv.gz, csv or parquet, got {args.format!r}")
    if not args.out.strip():
        raise InputError("--out: empty path")
    profiles = parse_profiles(args.profiles, what="--profiles")
    if len(profiles) * trials > MAX_TRIALS:
        raise InputError(f"--trials: {len(profiles)} profiles x {trials} trials = {len(profiles) * trials} trials, "
                         f"more than the limit of {MAX_TRIALS} per dataset")
    config = Path(args.config) if args.config is not None else default_config_path()
    params = load_params(config)
    out = Path(args.out)
    check_destination(out, what="--out")  # refuse early, before simulating
    if args.format == "parquet" and not parquet_available():
        raise InputError("--table-format parquet needs pyarrow (pip install pyarrow)")
    settings = _settings(args, RigSettings())        # one-line error for kappa < 0 or lam <= 0
    run = run_rig(params, profiles, trials, seed, settings, progress=True)
    parts = [PROG, "--config", str(args.config if args.config is not None else "configs/catapult.yaml"),
             "--profiles", args.profiles, "--trials", str(trials), "--seed", str(seed), "--out", args.out]
    if args.format != "csv.gz":
        parts += ["--table-format", args.format]
    if args.kappa is not None:
        parts += ["--kappa", args.kappa]
    if args.lam is not None:
        parts += ["--lam", args.lam]
    if args.post_launch is not None:
        parts += ["--post-launch", args.post_launch]
    if args.sync:
        parts += ["--sync"]
    written = write_dataset(out, run, fmt=args.format, command=" ".join(parts), progress=True, what="--out",
                            sync=args.sync)
    theta_k = float(params.extensor.theta_k)
    n_full = sum(1 for t in run.trials if t.result["launched"] and t.result["theta_launch_rad"] >= theta_k - FULL_STROKE_EPS)
    size = sum(p.stat().st_size for p in written)
    sys.stdout.write(f"wrote {out}: {len(run.trials)} trials of {len(profiles)} profiles ({n_full} full-stroke "
                     f"launches, {len(run.trials) - n_full} stuck or fizzled), {size / 1e6:.2f} MB\n")
    return 0


def _settings(args, settings):
    """``settings`` (a :class:`sysid.synth.settings.RigSettings`) with ``--kappa``, ``--lam`` and
    ``--post-launch`` applied (one-line errors)."""
    if args.kappa is not None or args.lam is not None:
        kappa = parse_float(args.kappa, "--kappa") if args.kappa is not None else settings.kappa
        lam = parse_float(args.lam, "--lam") if args.lam is not None else settings.lam
        settings = dataclasses.replace(settings, kappa=kappa, lam=lam)
    if args.post_launch is not None:
        from sysid.synth.post_launch import parse_post_launch

        settings = dataclasses.replace(settings, post_launch=parse_post_launch(args.post_launch, "--post-launch"))
    return settings


def _record_plan(args) -> int:
    """``--plan DIR``: record the plan's trials on the rig (:func:`sysid.synth.plan.record_plan`)."""
    from sysid.model.params import load_params   # torch: after the arguments parsed
    from sysid.synth.plan import read_plan, record_plan, rig_from_truth
    from sysid.synth.settings import RigSettings
    from sysid.synth.writer import check_destination

    seed = parse_count(args.seed, "--seed", lo=0, hi=MAX_SEED)
    profiles, n = read_plan(args.plan, "--plan")
    trials = parse_count(args.trials, "--trials", lo=1, hi=MAX_TRIALS_PER_PROFILE) if args.trials else n
    if len(profiles) * trials > MAX_TRIALS:
        raise InputError(f"--trials: {len(profiles)} profiles x {trials} trials = {len(profiles) * trials} trials, "
                         f"more than the limit of {MAX_TRIALS} per dataset")
    if args.format != "csv.gz":
        raise InputError("--plan records csv.gz trials (the plan's manifest names them so): no --table-format")
    if not args.out.strip():
        raise InputError("--out: empty path")
    if args.truth is not None:
        if args.config is not None:
            raise InputError("--truth and --config both name the rig's parameters; give one")
        params, settings = rig_from_truth(args.truth, "--truth")
    else:
        config = Path(args.config) if args.config is not None else default_config_path()
        params, settings = load_params(config), RigSettings()
    settings = _settings(args, settings)
    out = Path(args.out)
    check_destination(out, what="--out")
    parts = [PROG, "--plan", args.plan, "--seed", str(seed), "--out", args.out]
    for flag, v in (("--truth", args.truth), ("--config", args.config), ("--trials", args.trials),
                    ("--kappa", args.kappa), ("--lam", args.lam), ("--post-launch", args.post_launch)):
        if v is not None:
            parts += [flag, v]
    written = record_plan(args.plan, out, params=params, settings=settings, seed=seed, trials=trials,
                          command=" ".join(parts), progress=True, what="--out")
    sys.stdout.write(f"wrote {out}: {len(profiles) * trials} trials of {len(profiles)} planned profiles "
                     f"({len(written)} files, trigger synchronised)\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
