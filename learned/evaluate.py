"""``python -m learned.evaluate``: physics-only against hybrid model, per profile.

Usage::

    python -m learned.evaluate --checkpoint CKPT --dataset DIR [--dataset DIR2 ...] --out RUN_DIR [--force]

This module parses the arguments and calls the library,
:func:`learned.residual.evaluate.evaluate_checkpoint` (the method and the report are described
there), then :meth:`~learned.residual.evaluate.EvaluationReport.write`: ``RUN_DIR/report.json``
and ``RUN_DIR/errors.png``, together. ``RUN_DIR`` must be new or empty unless ``--force``; the
dataset folder is never written. Several ``--dataset`` folders are evaluated together (ids
``FOLDER/ID``, :func:`sysid.data.sources.load_datasets`). Bad input: one line on stderr, exit status 2.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from sysid._cli import ArgumentParser, check_run_folder, flag_names, run_cli

__all__ = ["build_parser", "main"]

#: Library parameter names -> the flags that set them (for error messages).
FLAGS = {"dataset": "--dataset", "out_dir": "--out", "checkpoint": "--checkpoint"}


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m learned.evaluate``."""
    ap = ArgumentParser(prog="python -m learned.evaluate",
                        description="Per-profile Fig. 6 errors of the physics-only and the hybrid model.")
    ap.add_argument("--checkpoint", required=True, help="a checkpoint written by python -m learned.train")
    ap.add_argument("--dataset", required=True, action="append",
                    help="dataset folder (manifest.csv); repeat it for several (ids become FOLDER/ID)")
    ap.add_argument("--out", required=True, help="run folder for report.json and errors.png")
    ap.add_argument("--force", action="store_true", help="overwrite an existing run folder's files")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m learned.evaluate`` (module notes)."""
    args = build_parser().parse_args(argv)
    import torch   # the library: after the arguments parsed

    from learned.residual.evaluate import evaluate_checkpoint

    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    from sysid.data.sources import dataset_roots

    out = Path(args.out)
    folders = dataset_roots(args.dataset, "--dataset")
    with flag_names(FLAGS):
        for dataset_dir in folders:
            check_run_folder(out, dataset_dir, force=args.force, tool="evaluation")
        rep = evaluate_checkpoint(args.checkpoint, folders[0] if len(folders) == 1 else list(folders))
        summary = rep.summary()                 # before writing: a report is written only when all of it works
        rep.write(out, force=args.force)
    sys.stdout.write(f"wrote {out}: {summary}\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
