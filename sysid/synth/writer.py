"""Writing a rig run as a dataset folder (``datasets/README.md``), atomically and byte for byte.

The folder receives ``manifest.csv``, ``trials/<trial_id>.<ext>``, ``README.md`` and
``truth.json`` (the rig's true parameters: no fitter or network may read it). Reproducibility:
fixed float formatting (:data:`FLOAT_FORMATS`), gzip with ``mtime=0``, JSON with fixed indent.
"""

from __future__ import annotations

import gzip
import io
import json
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

from sysid._cli import AtomicOutputs
from sysid._defaults import TRIAL_FORMATS
from sysid._errors import InputError
from sysid.data.format import MANIFEST, MANIFEST_COLUMNS, MARKER_COLUMNS, TIME_COLUMN
from sysid.synth.post_launch import GentleStop
from sysid.synth.rig import RigRun

__all__ = ["FLOAT_FORMATS", "TRIAL_FORMATS", "trial_csv", "manifest_csv", "readme_text", "write_dataset",
           "check_destination", "parquet_available"]

FLOAT_FORMATS = {TIME_COLUMN: "%.7f", **{c: "%.4f" for c in MARKER_COLUMNS}}


def trial_csv(table: pd.DataFrame) -> str:
    """CSV text of a trial table with the format's fixed float formatting (empty cell for NaN)."""
    cols = []
    for c in table.columns:
        v = table[c].to_numpy()
        s = np.char.mod(FLOAT_FORMATS[c], v).astype(object)
        s[np.isnan(v)] = ""
        cols.append(s)
    lines = [",".join(table.columns)]
    lines.extend(",".join(r) for r in zip(*cols))
    return "\n".join(lines) + "\n"


def _gzip(text: str) -> bytes:
    return gzip.compress(text.encode("ascii"), compresslevel=9, mtime=0)


def parquet_available() -> bool:
    """Whether the ``parquet`` trial format can be written (pyarrow is installed)."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def _parquet_bytes(text: str) -> bytes:
    if not parquet_available():
        raise InputError("the parquet format needs pyarrow (pip install pyarrow)")
    df = pd.read_csv(io.StringIO(text))
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def manifest_csv(run: RigRun, files: Sequence[str], *, sync: bool = False) -> str:
    """The manifest text of a rig run (``notes`` marks every row synthetic).

    ``sync``: add the ``t_trigger_s`` column, each trial's command start in camera time, as a
    trigger line to the camera would give it (to 0.1 us; its uncertainty is the default frame).
    """
    buf = io.StringIO()
    import csv

    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*MANIFEST_COLUMNS, "notes", *(["t_trigger_s"] if sync else [])])
    note = f"synthetic: virtual rig (python -m sysid.rig, seed {run.seed}); not a recording"
    for tr, f in zip(run.trials, files):
        mf = tr.spec.manifest_fields()
        w.writerow([tr.trial_id, tr.profile_id, f, _fps_text(run), tr.spec.kind,
                    mf["f0_N"], mf["t_d_s"], mf["n"], mf["knot_dt_s"], mf["knots_N"], note,
                    *([f"{tr.trigger_offset_s:.7f}"] if sync else [])])
    return buf.getvalue()


def _fps_text(run: RigRun) -> str:
    return f"{run.truth['settings']['fps']:g}"


def _post_launch_text(run: RigRun) -> str:
    """The README's sentences on the post-launch motion (the bundled datasets' wording for the default)."""
    if isinstance(run.post_launch, GentleStop):
        return ("After the launch the unloaded arm is continued kinematically (it\n"
                "decelerates uniformly to rest at theta_max): a rig approximation. Trials that never launch\n"
                "(stuck releases) are part of the data.")
    text = (f"After the launch the unloaded arm is continued kinematically ({run.post_launch.describe()}): "
            "a rig approximation. Trials that never launch (stuck releases) are part of the data.")
    return "\n".join(textwrap.wrap(text, 96))


def readme_text(run: RigRun, command: str) -> str:
    """The dataset's README: how it was made and how to regenerate it (no true parameter values)."""
    n_prof = len({t.profile_id for t in run.trials})
    return f"""# Virtual-rig dataset (synthetic)

Synthetic camera-tracking recordings of the grasshopper-leg catapult, made by the virtual rig
(`sysid/rig.py`), **not** recordings of the lab's catapult. {n_prof} force profiles x
{run.truth['trials_per_profile']} trials = {len(run.trials)} trials, in the dataset format of
`datasets/README.md` (`manifest.csv` + one `trials/<trial_id>.<ext>` table per trial, 6000 fps,
markers in mm in a rotated and offset image frame).

How it was made: every trial was simulated (one batched run of the rotordynamics model) with the
parameters of the config file, but with the rig's own rotor friction (a low-speed effect that the
plain model does not have), small trial-to-trial variations of the parameters, an unsynchronised
trigger (the command starts 5-25 ms after the first frame), marker noise (~0.05 mm) and tracking
dropouts (empty cells). {_post_launch_text(run)}

`truth.json` holds the rig's true parameters and per-trial values. It is there to score
identification methods against: **no fitter or network may read it.**

Regenerate (byte for byte, with the same library versions):

    {command}
"""


def write_dataset(out: Path, run: RigRun, *, fmt: str = "csv.gz", command: str = "", progress: bool = False,
                  what: str = "out", sync: bool = False) -> list[Path]:
    """Write a rig run as a dataset folder, atomically (all files or none).

    Parameters
    ----------
    out
        Dataset folder (created if missing).
    run
        :func:`sysid.synth.rig.run_rig`'s result.
    fmt
        Trial table format: ``csv.gz`` (default), ``csv`` or ``parquet``.
    command
        The command line recorded in ``README.md``.
    progress
        tqdm progress bar over the trial tables.
    what
        How error messages name ``out`` (a command line passes its option's name).
    sync
        Synchronise the trigger: the manifest's ``t_trigger_s`` column (:func:`manifest_csv`).

    Returns
    -------
    list of pathlib.Path
        The written files. Trial tables of an earlier rig run in ``out/trials`` that the new
        manifest does not list are removed; only those :func:`check_destination` returns
        (the rig's own trial files inside ``out``), nothing else.

    Raises
    ------
    InputError
        Unknown ``fmt``, or ``out`` refused (:func:`check_destination`) or not writable.
    """
    if fmt not in TRIAL_FORMATS:
        raise InputError(f"fmt must be csv.gz, csv or parquet, got {fmt!r}")
    out = Path(out)
    old = check_destination(out, what)
    files = [f"trials/{tr.trial_id}.{fmt}" for tr in run.trials]
    items = list(zip(run.trials, files))
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="writing trials", unit="trial", leave=False, file=sys.stderr, disable=None)
    with AtomicOutputs() as ao:
        for tr, f in items:
            text = trial_csv(tr.table)
            if fmt == "csv.gz":
                data = _gzip(text)
            elif fmt == "parquet":
                data = _parquet_bytes(text)
            else:
                data = text.encode("ascii")
            ao.stage(out / f, lambda tmp, d=data: tmp.write_bytes(d), what=what)
        man = manifest_csv(run, files, sync=sync)
        ao.stage(out / MANIFEST, lambda tmp: tmp.write_text(man), what=what)
        truth = json.dumps(run.truth, indent=1, allow_nan=True) + "\n"
        ao.stage(out / "truth.json", lambda tmp: tmp.write_text(truth), what=what)
        readme = readme_text(run, command)
        ao.stage(out / "README.md", lambda tmp: tmp.write_text(readme), what=what)
    written = [out / f for f in files] + [out / MANIFEST, out / "truth.json", out / "README.md"]
    keep = {p.resolve() for p in written}
    for p in old:
        if p.resolve() not in keep and p.is_file() and not p.is_symlink():
            p.unlink()
    return written


RIG_README_TITLE = "# Virtual-rig dataset (synthetic)"


def check_destination(out: Path, what: str = "out") -> list[Path]:
    """Trial tables of an earlier rig run in ``out`` (those a regeneration may delete); refuses other data.

    A listed file is returned only when all of these hold, so that a regeneration never deletes
    what the rig did not write in this folder:

    * the folder is the rig's own: its ``README.md`` opens with the rig's title and it holds
      ``truth.json`` (besides every manifest row's ``notes`` naming the virtual rig);
    * the manifest's ``file`` is ``trials/<name>.<ext>`` with a trial format's extension
      (:data:`TRIAL_FORMATS`): not absolute, no ``..``, no other folder;
    * neither ``trials/`` nor the file is a symbolic link, and the file resolves inside ``out/trials``.

    Other entries (``/tmp/x``, ``../x``, ``notes.txt``, ...) are ignored, not refused: they are
    left in place, and the new manifest replaces the old one.

    Returns
    -------
    list of pathlib.Path
        The deletable trial tables (empty for a new or empty folder).

    Raises
    ------
    InputError
        ``out`` is not a directory, holds ``trials/`` without a manifest, an unreadable
        manifest, or a dataset the rig did not make (one line, ``out`` named by ``what``).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{what}: {str(out)!r} is not a directory")
    man = out / MANIFEST
    if not man.is_file():
        if out.is_dir() and (out / "trials").is_dir() and any((out / "trials").iterdir()):
            raise InputError(f"{what}: {str(out)!r} holds trials/ but no manifest.csv (refusing to mix datasets)")
        return []
    try:
        df = pd.read_csv(man, dtype=str, keep_default_na=False)
    except Exception:  # noqa: BLE001
        raise InputError(f"{what}: {str(man)!r} is not a readable manifest (refusing to overwrite)") from None
    notes = df["notes"] if "notes" in df.columns else pd.Series([], dtype=str)
    if len(df) and not notes.str.contains("virtual rig").all():
        raise InputError(f"{what}: {str(out)!r} holds a dataset that the virtual rig did not make (refusing to overwrite)")
    if not _made_by_rig(out):
        return []
    return [p for p in (_rig_trial_file(out, f) for f in df.get("file", pd.Series([], dtype=str)).tolist())
            if p is not None]


def _made_by_rig(out: Path) -> bool:
    """Whether ``out`` holds the rig's README (its title on the first line) and ``truth.json``."""
    readme, truth = out / "README.md", out / "truth.json"
    if not (readme.is_file() and truth.is_file()) or readme.is_symlink() or truth.is_symlink():
        return False
    try:
        with open(readme, encoding="utf-8") as fh:
            first = fh.readline(len(RIG_README_TITLE) + 2)
    except (OSError, UnicodeDecodeError):
        return False
    return first.rstrip("\n") == RIG_README_TITLE


def _rig_trial_file(out: Path, entry: str) -> "Path | None":
    """``out / entry`` when ``entry`` names a trial table the rig writes (``trials/<name>.<ext>``), else None."""
    parts = PurePosixPath(entry).parts if entry else ()
    if len(parts) != 2 or parts[0] != "trials" or parts[1] in (".", ".."):
        return None
    if not any(parts[1].endswith("." + ext) for ext in TRIAL_FORMATS):
        return None
    folder = out / "trials"
    path = folder / parts[1]
    if folder.is_symlink() or path.is_symlink() or path.resolve().parent != folder.resolve():
        return None
    return path

