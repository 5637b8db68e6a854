"""``python -m learned.train``: train the residual network with LightningCLI.

Usage (LightningCLI's own syntax)::

    python -m learned.train [fit | validate] [--config configs/residual.yaml] [--data.dataset DIR] [--model.physics FILE]
        [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

Without ``--config`` the defaults are those of ``configs/residual.yaml`` (the bundled dataset,
``configs/catapult.yaml`` physics, CSV logs, checkpoints and early stopping on ``val/loss``).
``--model.physics`` is linked to ``--data.physics`` (theta0 and the onset-based trigger offsets), and
``--model.friction_law`` (replaces the file's ``friction.law``, e.g. ``stribeck``) to ``--data.friction_law``.
Several dataset folders train together as a list, ``--data.dataset "[DIR_A, DIR_B]"`` (ids
``FOLDER/ID``, :func:`sysid.data.sources.load_datasets`). ``--ckpt_path`` resumes from a checkpoint. Accelerator, devices and strategy are Lightning's
(``--trainer.accelerator gpu --trainer.devices 2``); there is no distribution code here.
The saved ``config.yaml`` (in the log folder) reproduces a run. The library function is
:func:`learned.residual.training.train_residual`.

`fit` (the default) trains; `validate` evaluates the weights of ``--ckpt_path`` on the validation
split. After training the command says where the checkpoints went (``--trainer.default_root_dir``).
"""

from __future__ import annotations

from collections.abc import Sequence

from learned.residual.training import DEFAULT_CONFIG, residual_cli

__all__ = ["DEFAULT_CONFIG", "cli_main"]


def cli_main(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``), then fit (and resume from ``--ckpt_path`` if given); returns the CLI."""
    return residual_cli(args)


if __name__ == "__main__":
    from sysid._cli import run_cli

    from learned._lightning import training_main

    run_cli(lambda argv: training_main(cli_main))   # LightningCLI reads sys.argv itself
