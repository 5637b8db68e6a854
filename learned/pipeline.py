"""``python -m learned.pipeline``: dataset to firmware in one resumable run.

Usage::

    python -m learned.pipeline --dataset DIR [--config configs/catapult.yaml] --out RUN_DIR
        [--resume] [--force] [--settings configs/pipeline.yaml] [--preset tiny] [--no-progress]
        [--dataset DIR2 ...] [--rounds N]

Runs the stages of :mod:`learned.orchestration.stages` (data, fit, residual, reachable, export,
firmware, closed_loop; inverse, inverse_physics and export_physics where the settings ask for the
inverse models or the physics-only table), each in its own folder of
``RUN_DIR``, with the content-hash resume of :mod:`learned.orchestration.engine`, then writes
``RUN_DIR/report.json`` and ``RUN_DIR/report.html`` (:mod:`learned.orchestration.report`).
Settings: :mod:`learned.orchestration.settings` (``--settings`` file, ``--preset`` in it).

Several ``--dataset`` folders are one dataset (:func:`sysid.data.sources.load_datasets`: ids
``FOLDER/ID``; the report lists what came from where). A folder that records an exported table
(its ``plan.csv``: ``python -m sysid.rig --plan RUN/export/record``, or the lab's films of it) makes
the run a round of the recording loop: the targets are the plan's, each corrected from its recorded
outcome (:mod:`learned.orchestration.rounds`). Every run writes its table's recording plan,
``RUN_DIR/export/record/``. ``--rounds N`` runs the whole loop N times against the base data's
virtual rig (``RUN_DIR/round<k>/``, ``RUN_DIR/recordings/round<k>/``, and the loop's
``RUN_DIR/report.json`` / ``report.html``: :mod:`learned.orchestration.round_report`).

``--resume`` skips a stage whose inputs, settings and outputs are unchanged; without it a
non-empty ``RUN_DIR`` is refused unless ``--force`` (then every stage reruns).

Bad input (missing dataset, unreadable settings, unknown setting, a size beyond the bounds of
:mod:`learned.orchestration.settings`): exit status 2 and one line ``error: ...`` naming the file
or field (:func:`sysid._cli.run_cli`), checked before anything is written. When the run starts,
the previous run's ``report.json`` / ``report.html`` become ``report.stale.*``
(:func:`learned.orchestration.report.retire_report`): a failed stage leaves no report that looks
current.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from sysid._cli import ArgumentParser, run_cli
from sysid._errors import InputError

from learned.orchestration.settings import DEFAULT_SETTINGS_FILE, load_settings

__all__ = ["main", "build_parser"]

PROG = "python -m learned.pipeline"
MAX_ROUNDS = 20


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m learned.pipeline``."""
    ap = ArgumentParser(prog=PROG, description="dataset -> fit -> residual -> inverse -> export -> firmware, "
                                               "resumable (learned/pipeline.py)")
    ap.add_argument("--dataset", required=True, action="append", metavar="DIR",
                    help="dataset folder (manifest.csv); repeat it for several (ids become FOLDER/ID)")
    ap.add_argument("--config", default=None, metavar="PATH", help="start parameters (default configs/catapult.yaml)")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder")
    ap.add_argument("--resume", action="store_true", help="skip stages whose inputs and outputs are unchanged")
    ap.add_argument("--force", action="store_true", help="run into an existing run folder (rerunning every stage)")
    ap.add_argument("--settings", default=str(DEFAULT_SETTINGS_FILE), metavar="PATH",
                    help="pipeline settings (default configs/pipeline.yaml)")
    ap.add_argument("--preset", default=None, metavar="NAME", help="a preset of the settings file (e.g. tiny)")
    ap.add_argument("--rounds", default=None, metavar="N",
                    help="run the recording loop N times against the base data's virtual rig (RUN_DIR/round<k>)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m learned.pipeline`` (module notes)."""
    args = build_parser().parse_args(argv)
    from sysid._defaults import default_config_path   # the library (torch, pandas): after the arguments parsed
    from sysid.data.sources import dataset_roots
    from sysid.model.params import load_params

    from learned.orchestration.engine import Pipeline
    from learned.orchestration.report import retire_report, write_report
    from learned.orchestration.stages import build_stages

    settings = load_settings(args.settings, args.preset)
    datasets = tuple(p.resolve() for p in dataset_roots(args.dataset, "--dataset"))
    config = Path(args.config).resolve() if args.config is not None else default_config_path()
    load_params(config)                                   # ConfigError names the key
    run_dir = Path(args.out).resolve()
    for dataset in datasets:
        if run_dir == dataset or dataset in run_dir.parents:
            raise InputError(f"--out: {args.out} is inside the dataset folder {dataset}; the pipeline never writes "
                             "into it")
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"--out: {args.out} exists and is not a folder")
    if run_dir.is_dir() and any(run_dir.iterdir()) and not (args.resume or args.force):
        raise InputError(f"--out: {args.out} exists; pass --resume to continue it or --force to redo it")
    if args.rounds is not None:
        return _rounds(args, datasets, config, settings, run_dir)
    dataset = datasets[0] if len(datasets) == 1 else list(datasets)
    stages = build_stages(dataset, config, settings)
    pipeline = Pipeline(stages, run_dir, resume=args.resume, progress=not args.no_progress)
    retire_report(run_dir)
    t0 = time.perf_counter()
    results = pipeline.run()
    total = time.perf_counter() - t0
    write_report(run_dir, results, settings=settings, dataset=dataset, config=config, total_wall_s=total)
    lines = ", ".join(f"{r.name} {r.status} {r.wall_time_s:.1f}s" for r in results)
    sys.stdout.write(f"wrote {run_dir}: {lines}; total {total:.1f} s\n")
    return 0


def _rounds(args, datasets, config: Path, settings: dict, run_dir: Path) -> int:
    """``--rounds N``: :func:`learned.orchestration.rounds.run_rounds`, then the loop's report."""
    from sysid._cli import parse_count

    from learned.orchestration.report import retire_report
    from learned.orchestration.round_report import write_round_report
    from learned.orchestration.rounds import run_rounds

    n = parse_count(args.rounds, "--rounds", lo=1, hi=MAX_ROUNDS)
    retire_report(run_dir)
    t0 = time.perf_counter()
    rounds = run_rounds(list(datasets), run_dir, config, settings, n, resume=args.resume,
                        progress=not args.no_progress, log=lambda m: sys.stderr.write(m + "\n"))
    rep = write_round_report(run_dir, rounds, settings=settings, total_wall_s=time.perf_counter() - t0)
    parts = []
    for r in rep["rounds"]:
        m = ((r.get("closed_loop") or {}).get("hybrid") or {}).get("all") or {}
        if m.get("median_abs_domega_rad_s") is not None:
            parts.append(f"round {r['round']} median |dω| {m['median_abs_domega_rad_s']:.3f} rad/s, "
                         f"|dt| {1e3 * (m.get('median_abs_dt_s') or float('nan')):.2f} ms")
    sys.stdout.write(f"wrote {run_dir}: {n} rounds; " + "; ".join(parts) + "\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
