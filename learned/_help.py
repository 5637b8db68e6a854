"""``--help`` of the LightningCLI training tools without Lightning: the live parser's help, stored.

LightningCLI builds its parser from the signatures of the LightningModule and LightningDataModule,
so printing ``python -m learned.train --help`` from the live parser means importing torch and
Lightning (seconds). The two training tools therefore print a stored copy of that help text,
``learned/help/<tool>.txt``, when (and only when) the arguments ask for help and nothing else:
``--help``, ``-h``, ``fit --help``, ``validate -h``. Any other command line builds the real parser.

The stored text is what the live parser prints with ``COLUMNS=100`` (:data:`HELP_COLUMNS`), the
program name ``python -m learned.<tool>`` and the working directory at the repository root (the
default config file is shown relative to it). ``python scripts/training_help.py`` rewrites the
files from the live parsers; ``--check`` compares, and ``tests/test_flags.py`` runs it, so a stored
text cannot go stale.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["TOOLS", "HELP_COLUMNS", "is_help_request", "help_path", "stored_help", "print_help", "training_entry"]

#: training tool (module name under ``learned``) -> the module whose ``cli_main(args)`` builds its CLI
TOOLS = {"train": "learned.train", "train_inverse": "learned.train_inverse"}
#: terminal width of the stored texts
HELP_COLUMNS = 100
#: the subcommands that may precede ``--help`` (``learned._lightning.SUBCOMMANDS``, checked by a test)
_SUBCOMMANDS = ("fit", "validate")
_FOLDER = Path(__file__).resolve().parent / "help"


def is_help_request(argv: Sequence[str]) -> bool:
    """``argv`` is ``[-h | --help]`` or ``[fit | validate] [-h | --help]``: a request for help and nothing else."""
    args = list(argv)
    if args and args[0] in _SUBCOMMANDS:
        args = args[1:]
    return len(args) == 1 and args[0] in ("-h", "--help")


def help_path(tool: str) -> Path:
    """The stored help text of ``tool`` (``"train"`` or ``"train_inverse"``)."""
    return _FOLDER / f"{tool}.txt"


def stored_help(tool: str) -> str:
    """The stored help text of ``tool``."""
    return help_path(tool).read_text(encoding="utf-8")


def print_help(tool: str) -> int:
    """Write the stored help of ``tool`` to stdout; returns the exit status 0."""
    sys.stdout.write(stored_help(tool))
    sys.stdout.flush()
    return 0


def training_entry(tool: str, cli_main, argv: Sequence[str] | None) -> int:
    """The entry point of a training tool (``"train"``, ``"train_inverse"``): a request for help and
    nothing else (``--help``, ``fit -h``) prints the stored help of the live parser without importing
    torch or Lightning; anything else builds the CLI (:func:`learned._lightning.training_main`)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if is_help_request(args):
        return print_help(tool)
    from learned._lightning import training_main

    return training_main(cli_main, args)
