"""Rewrite (or check) the stored ``--help`` texts of the LightningCLI training tools.

    python scripts/training_help.py           # rewrite learned/help/train.txt, train_inverse.txt
    python scripts/training_help.py --check   # exit 1 when a stored text differs from the live parser's

The texts are what :func:`live_help` prints: the live LightningCLI parser (imported here, which
takes a while) with ``COLUMNS`` = :data:`learned._help.HELP_COLUMNS`, ``python -m learned.<tool>``
as the program name and the repository root as the working directory. ``python -m learned.train
--help`` prints the stored copy without importing torch or Lightning (:mod:`learned._help`). Rerun after changing a training tool's
LightningModule or LightningDataModule signature, its default settings file or ``learned/_lightning.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from importlib import import_module
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from learned._help import HELP_COLUMNS, TOOLS, help_path  # noqa: E402  (after the path)


def live_help(tool: str) -> str:
    """The help text of ``tool``'s live LightningCLI parser, as ``learned/help/<tool>.txt`` stores it.

    Built in this process with ``COLUMNS`` set to :data:`HELP_COLUMNS`, ``sys.argv[0]`` set to the
    program name and the repository root as the working directory (all three restored after).
    """
    module = import_module(TOOLS[tool])
    out = io.StringIO()
    old_argv0, old_cwd, old_cols = sys.argv[0], os.getcwd(), os.environ.get("COLUMNS")
    try:
        sys.argv[0] = f"python -m {TOOLS[tool]}"
        os.environ["COLUMNS"] = str(HELP_COLUMNS)
        os.chdir(ROOT)
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            module.cli_main(["--help"])
    finally:
        sys.argv[0] = old_argv0
        os.chdir(old_cwd)
        if old_cols is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old_cols
    return out.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a difference")
    args = ap.parse_args()
    status = 0
    for tool in TOOLS:
        text, path = live_help(tool), help_path(tool)
        if args.check:
            if not path.is_file() or path.read_text(encoding="utf-8") != text:
                print(f"{path}: differs from the live parser's help (run python scripts/training_help.py)")
                status = 1
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path} ({len(text.splitlines())} lines)")
    return status


if __name__ == "__main__":
    sys.exit(main())
