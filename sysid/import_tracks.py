"""``python -m sysid.import_tracks``: turn a tracker's files into a dataset of the project's format.

Usage::

    python -m sysid.import_tracks --format {dlc,dltdv,tracker,csv} --src DIR --out DIR
        [--mm-per-px S] [--unit mm|cm|m] [--markers pivot=NAME,base=NAME,arm=NAME]
        [--min-likelihood P] [--y-down | --y-up] [--fps F] [--time COLUMN] [--force]

``--src`` holds a ``manifest.csv`` in the dataset format (``datasets/README.md``) whose ``file``
column names the tracker's files (relative to ``--src``, inside it). Each file is read by its
format (:mod:`sysid.data.tracks`: DeepLabCut CSV, DLTdv8 xypts, an Open Source Physics Tracker
export of the three tracks, or a plain CSV), converted to millimetres in the project's frame (x
right, y up) and written as ``trials/<trial_id>.csv.gz`` of a new dataset ``--out`` with the
manifest's rows (profiles, ids, frame rates and notes kept; ``file`` points at the new tables).

* Pixel formats (``dlc``, ``dltdv``) need ``--mm-per-px``; Tracker needs ``--unit`` (the unit of
  its calibration); a plain CSV is in millimetres unless ``--unit`` or ``--mm-per-px`` says otherwise.
* ``--y-down`` / ``--y-up`` override the format's image orientation (DeepLabCut: y down; DLTdv,
  Tracker, CSV: y up). A mirrored import makes every trial run backwards: the loader's
  orientation check then names the trial and the likely cause.
* Formats without a time column take frame ``i`` at ``i / fps``, ``fps`` from the manifest row
  unless ``--fps`` is given (which also replaces the manifest's ``fps`` in the output).
* DeepLabCut positions below ``--min-likelihood`` (default 0.6) become missing frames.

The new dataset is loaded by :func:`sysid.data.dataset.load_dataset` before it is put in place;
trials the loader would skip are listed (``warning: ...``). The output is written atomically: a
temporary folder beside ``--out``, renamed when complete. An existing ``--out`` is refused unless it
is a dataset this command wrote and ``--force`` is given. Bad input exits with status 2 and one
line on stderr, and writes nothing.
"""

from __future__ import annotations

import gzip
import io
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Optional, Sequence

from sysid._cli import ArgumentParser, parse_float, run_cli
from sysid._errors import InputError

__all__ = ["main", "build_parser", "import_tracks", "README_TITLE"]

PROG = "python -m sysid.import_tracks"
README_TITLE = "# Dataset imported from tracker files"
FLOAT_FORMATS = {"t_s": "{:.7f}", "mm": "{:.6f}"}  # frame times to 0.1 us (as sysid.rig writes them), positions to 1 nm


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG, description="Import a tracker's files (DeepLabCut, DLTdv8, Tracker, CSV) as a dataset.")
    ap.add_argument("--format", required=True, choices=("dlc", "dltdv", "tracker", "csv"),
                    help="the tracker's file format")
    ap.add_argument("--src", required=True, metavar="DIR", help="folder with manifest.csv naming the tracker files")
    ap.add_argument("--out", required=True, metavar="DIR", help="the new dataset folder")
    ap.add_argument("--mm-per-px", default=None, metavar="S", help="millimetres per pixel (pixel formats)")
    ap.add_argument("--unit", default=None, choices=("mm", "cm", "m"), help="length unit of a calibrated file")
    ap.add_argument("--markers", default=None, metavar="pivot=NAME,base=NAME,arm=NAME",
                    help="the file's names of the three markers (default: pivot, base, arm; DLTdv: pt1, pt2, pt3)")
    ap.add_argument("--min-likelihood", default="0.6", metavar="P",
                    help="DeepLabCut: positions below this likelihood are missing (default 0.6)")
    orient = ap.add_mutually_exclusive_group()
    orient.add_argument("--y-down", dest="y_down", action="store_const", const=True, default=None,
                        help="the file's y grows downwards (image coordinates)")
    orient.add_argument("--y-up", dest="y_down", action="store_const", const=False, help="the file's y grows upwards")
    ap.add_argument("--fps", default=None, metavar="F", help="frame rate [1/s] (default: the manifest's)")
    ap.add_argument("--time", default=None, metavar="COLUMN", help="csv: the time column [s] (default: t_s, t, time...)")
    ap.add_argument("--force", action="store_true", help="replace an --out that this command wrote before")
    return ap


def _markers(text: Optional[str]) -> dict[str, str]:
    if text is None:
        return {}
    out: dict[str, str] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise InputError(f"--markers: expected pivot=NAME,base=NAME,arm=NAME, got {item.strip()!r}")
        if key in out:
            raise InputError(f"--markers: {key!r} given twice")
        out[key] = value
    return out


def _inside(root: Path, entry: str, where: str) -> Path:
    p = Path(entry)
    if p.is_absolute():
        raise InputError(f"{where}: file {entry!r} is an absolute path (name it relative to --src)")
    full = (root / p).resolve()
    if not full.is_relative_to(root.resolve()):
        raise InputError(f"{where}: file {entry!r} leaves the --src folder")
    return root / p


def import_tracks(fmt, src: Path, out_tmp: Path, options, fps_override: Optional[float] = None,
                  command: str = "") -> tuple[list[str], dict[str, str]]:
    """Read every trial of ``src``'s manifest with ``fmt`` and write the dataset into ``out_tmp``.

    Returns the manifest's trial ids in order and, by trial id, a warning for each trial that
    :func:`sysid.data.orientation.check_orientation` finds the wrong way round (the loader skips
    those; this message adds the import's own hint). Raises :class:`~sysid.data.format.DatasetError` on
    the first unreadable manifest row or tracker file (one line naming it).
    """
    import pandas as pd

    from sysid.data.format import MANIFEST, MANIFEST_COLUMNS, DatasetError, parse_manifest_row, read_manifest

    man = read_manifest(src)
    name = man.attrs["name"]
    ids, files, seen = [], [], {}
    rows = []
    for k, (_, row) in enumerate(man.iterrows()):
        line = k + 2
        trial_id, _, entry, fps, _, _ = parse_manifest_row(row, line, name)
        where = f"{name}: line {line}"
        if trial_id in seen:
            raise DatasetError(f"{where}: trial_id {trial_id!r} repeats line {seen[trial_id]}")
        if not all(c.isalnum() or c in "-_." for c in trial_id):
            raise DatasetError(f"{where}: trial_id {trial_id!r} must be letters, digits, '-', '_' or '.' "
                               "(it names the output file)")
        seen[trial_id] = line
        path = _inside(src, entry, where)
        if not path.is_file():
            raise DatasetError(f"{where}: file {entry!r} not found in {src}")
        rows.append((row, line, trial_id, path, fps_override or fps))
    from sysid.data.orientation import check_orientation

    (out_tmp / "trials").mkdir(parents=True)
    problems: dict[str, str] = {}
    for row, line, trial_id, path, fps in rows:
        tracks = fmt.read(path, options, fps, label=str(path))
        why = check_orientation(tracks.table())
        if why is not None:
            flip = "--y-up" if (fmt.y_down if options.y_down is None else options.y_down) else "--y-down"
            problems[trial_id] = (f"{path}: skipped: {why} (this import read y "
                                  f"{'down' if flip == '--y-up' else 'up'}; try {flip}, or check --markers)")
        text = _csv_text(tracks.table())
        buf = io.BytesIO()
        with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0) as gz:
            gz.write(text.encode("utf-8"))
        rel = f"trials/{trial_id}.csv.gz"
        (out_tmp / rel).write_bytes(buf.getvalue())
        ids.append(trial_id)
        files.append(rel)
    out_man = man.copy()
    out_man["file"] = files
    if fps_override:
        out_man["fps"] = f"{fps_override:g}"
    cols = list(MANIFEST_COLUMNS) + [c for c in man.columns if c not in MANIFEST_COLUMNS]
    pd.DataFrame(out_man[cols]).to_csv(out_tmp / MANIFEST, index=False, lineterminator="\n")
    (out_tmp / "README.md").write_text(
        f"{README_TITLE}\n\nWritten by `{command or PROG}` from the {fmt.name} files of `{src}` "
        f"({len(ids)} trials). The manifest's rows are the source's, with `file` pointing at the tables of\n"
        "this folder; the tables hold the markers in millimetres, x right, y up (`datasets/README.md`).\n\n"
        "| trial_id | source file |\n| --- | --- |\n"
        + "".join(f"| {t} | `{p.relative_to(src)}` |\n" for (_, _, t, p, _) in rows), encoding="utf-8")
    return ids, problems


def _csv_text(table) -> str:
    """The trial table as CSV: fixed decimals per column, missing positions as empty cells."""
    import numpy as np

    cols = []
    for c in table.columns:
        fmt = FLOAT_FORMATS["t_s" if c == "t_s" else "mm"]
        v = table[c].to_numpy(dtype=float)
        cols.append([fmt.format(x) if np.isfinite(x) else "" for x in v])
    lines = [",".join(table.columns)] + [",".join(r) for r in zip(*cols)]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.import_tracks`` (module notes)."""
    args = build_parser().parse_args(argv)
    from sysid.data.dataset import DatasetWarning, load_dataset
    from sysid.data.tracks import ImportOptions, format_from_name

    src = Path(args.src)
    if not src.is_dir():
        raise InputError(f"--src: {args.src!r} is not a folder")
    out = Path(args.out)
    if not args.out.strip():
        raise InputError("--out: empty path")
    if out.resolve() == src.resolve() or out.resolve().is_relative_to(src.resolve()):
        raise InputError("--out must lie outside --src")
    if out.exists() or out.is_symlink():
        readme = out / "README.md"
        ours = out.is_dir() and not out.is_symlink() and readme.is_file() and \
            readme.read_text(encoding="utf-8", errors="replace").startswith(README_TITLE)
        if not ours:
            raise InputError(f"--out: {args.out!r} exists and was not written by {PROG}; choose a new folder")
        if not args.force:
            raise InputError(f"--out: {args.out!r} exists (an earlier import); add --force to replace it")
    mm_per_px = parse_float(args.mm_per_px, "--mm-per-px") if args.mm_per_px is not None else None
    fps = parse_float(args.fps, "--fps") if args.fps is not None else None
    if fps is not None and not 0 < fps <= 1e6:
        raise InputError(f"--fps must be in (0, 1e6], got {args.fps!r}")
    options = ImportOptions(markers=_markers(args.markers), mm_per_px=mm_per_px, unit=args.unit, y_down=args.y_down,
                            min_likelihood=parse_float(args.min_likelihood, "--min-likelihood"))
    fmt = format_from_name(args.format, **({"time_column": args.time} if args.format == "csv" else {}))
    if args.time is not None and args.format != "csv":
        raise InputError("--time applies to --format csv only")

    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        ids, problems = import_tracks(fmt, src, tmp / "data", options, fps,
                                      command=" ".join([PROG, *(argv or sys.argv[1:])]))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DatasetWarning)
            ds = load_dataset(tmp / "data")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp / "data", out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for p in problems.values():
        print(f"warning: {p}", file=sys.stderr)
    rejected_here = {r.trial_id for r in ds.rejected if r.trial_id in problems}
    for w in caught:
        if issubclass(w.category, DatasetWarning) and not any(
                f"/trials/{t}.csv.gz: " in str(w.message) for t in rejected_here):
            print(f"warning: {str(w.message).replace(str(tmp / 'data'), str(out))}", file=sys.stderr)
    print(f"imported {len(ids)} trials ({len(ds.trials)} usable) from {args.format} files in {src} into {out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
