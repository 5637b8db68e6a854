"""``python -m learned.train``: train the residual network with LightningCLI.

Usage (LightningCLI's own syntax)::

    python -m learned.train [fit | validate] [--settings configs/residual.yaml] [--data.dataset DIR] [--model.physics FILE]
        [--friction LAW] [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

``--settings`` (``-c``) is LightningCLI's ``--config``, spelt as the pipeline's settings file because
``--config`` is the catapult parameter file in every other tool (the old spelling still works, with
a warning). Without ``--settings`` the defaults are those of ``configs/residual.yaml`` (the bundled dataset,
``configs/catapult.yaml`` physics, CSV logs, checkpoints and early stopping on ``val/loss``).
``--model.physics`` is linked to ``--data.physics`` (theta0 and the onset-based trigger offsets), and
``--model.friction_law`` (replaces the file's ``friction.law``, e.g. ``stribeck``) to ``--data.friction_law``;
``--friction LAW`` sets both, as ``--friction`` does in ``sysid.fit``.
Several dataset folders train together as a list, ``--data.dataset "[DIR_A, DIR_B]"`` (ids
``FOLDER/ID``, :func:`sysid.data.sources.load_datasets`). ``--ckpt_path`` resumes from a checkpoint. Accelerator, devices and strategy are Lightning's
(``--trainer.accelerator gpu --trainer.devices 2``); there is no distribution code here.
The saved ``config.yaml`` (in the log folder) reproduces a run (``--settings config.yaml``).
``--help`` prints the live parser's help stored in ``learned/help/train.txt`` (:mod:`learned._help`). The library function is
:func:`learned.residual.training.train_residual`.

`fit` (the default) trains; `validate` evaluates the weights of ``--ckpt_path`` on the validation
split. After training the command says where the checkpoints went (``--trainer.default_root_dir``).
"""

from __future__ import annotations

from collections.abc import Sequence

from learned._defaults import RESIDUAL_CONFIG as DEFAULT_CONFIG
from learned._help import training_entry

__all__ = ["DEFAULT_CONFIG", "cli_main", "main"]


def cli_main(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``), then fit (and resume from ``--ckpt_path`` if given); returns the CLI."""
    from learned.residual.training import residual_cli

    return residual_cli(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m learned.train`` and ``catapult train`` (module notes).

    A request for help prints the stored help without importing torch (:func:`learned._help.training_entry`).
    """
    return training_entry("train", cli_main, argv)


if __name__ == "__main__":
    from sysid._cli import run_cli

    run_cli(main)
