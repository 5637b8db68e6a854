"""Rewrite (or check) the stored ``--help`` texts of the LightningCLI training tools.

    python scripts/training_help.py           # rewrite learned/help/train.txt, train_inverse.txt
    python scripts/training_help.py --check   # exit 1 when a stored text differs from the live parser's

The texts are what :func:`learned._help.live_help` prints (the live LightningCLI parser, imported
here: this takes a while); ``python -m learned.train --help`` prints the stored copy without
importing torch or Lightning (:mod:`learned._help`). Rerun after changing a training tool's
LightningModule or LightningDataModule signature, its default settings file or ``learned/_lightning.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from learned._help import TOOLS, help_path, live_help  # noqa: E402  (after the path)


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
