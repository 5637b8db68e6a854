"""Plot the trials of a dataset: theta and theta_dot of every trial of a profile with their envelope.

Usage::

    python -m sysid.plot_trials --dataset DIR [--profile ID] --out FILE.png

One column of two panels per profile (all profiles without ``--profile``): theta [rad] and
theta_dot [rad/s] of each trial against the aligned time, with the envelope of the trials, the
onsets and the launches (:func:`sysid.plotting.trials.trials_figure`). A trial whose leg never
launches within the recording (a stuck release) is valid data: it is drawn dashed and labelled.

Rejected trials (files the loader could not trust) are named on stderr with the reason, one line
each (``warning: <file>: skipped: <why>``); the good ones are still plotted. Exit status 0 when any
trial was usable; 2 when none was (one line on stderr with the count and the first reason) or on
any other bad input (one line on stderr, no output file). The figure is written atomically.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Optional, Sequence

from sysid._cli import ArgumentParser, AtomicOutputs, check_output_path, run_cli
from sysid._errors import InputError

__all__ = ["main", "build_parser"]

PROG = "python -m sysid.plot_trials"


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.plot_trials``."""
    ap = ArgumentParser(prog=PROG, description="Plot theta and theta_dot of the trials of a dataset with their envelope.")
    ap.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (with manifest.csv)")
    ap.add_argument("--profile", default=None, metavar="ID", help="plot only this profile (default: all)")
    ap.add_argument("--out", required=True, metavar="FILE.png", help="figure to write")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.plot_trials`` (module notes)."""
    args = build_parser().parse_args(argv)
    from matplotlib.backends.backend_agg import FigureCanvasAgg   # the library: after the arguments parsed

    from sysid.data.dataset import DatasetWarning, load_dataset
    from sysid.data.format import DatasetError
    from sysid.data.preprocess import process_trials
    from sysid.plotting.trials import trials_figure

    out = args.out
    if not out.strip():
        raise InputError("--out: empty path")
    if Path(out).is_dir():
        raise InputError(f"--out: {out!r} is a directory")
    fmt = (Path(out).suffix.lower().lstrip(".") or "png")
    if fmt not in FigureCanvasAgg.get_supported_filetypes():
        raise InputError(f"--out: unsupported file type {fmt!r}")
    check_output_path(out, "--out")      # a symbolic link, FIFO or device is refused before any work
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)
            ds = load_dataset(args.dataset, profile_id=args.profile, progress=True)
    except DatasetError as exc:
        raise InputError(str(exc)) from None
    if args.profile is not None and args.profile not in ds.profile_ids:
        raise InputError(f"--profile: no profile {args.profile!r} in {args.dataset} "
                         f"(profiles: {', '.join(ds.profile_ids[:30])})")
    kin, failed = process_trials(ds.trials, progress=True)
    skipped = [str(rej) for rej in ds.rejected] + [f"{tr.file}: skipped: {why}" for tr, why in failed]
    if not kin:   # bad input: one line, with the first reason
        first = f"; first: {skipped[0]}" if skipped else ""
        raise InputError(f"no usable trial in {args.dataset} ({len(skipped)} rejected{first})")
    for line in skipped:
        sys.stderr.write(f"warning: {line}\n")
    groups = []
    for pid in ds.profile_ids:
        ks = [k for k in kin if k.profile_id == pid]
        if ks:
            spec = next(t.profile for t in ds.trials if t.profile_id == pid)
            groups.append((pid, spec.describe(), ks))
    fig = trials_figure(groups)
    with AtomicOutputs() as ao:
        ao.stage(out, lambda tmp: fig.savefig(tmp, format=fmt, dpi=110), what="--out")
    n_stuck = sum(1 for k in kin if not k.launched)
    sys.stdout.write(f"wrote {out}: {len(kin)} trials of {len(groups)} profile{'s' if len(groups) != 1 else ''} "
                     f"({n_stuck} without launch, {len(ds.rejected) + len(failed)} rejected)\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
