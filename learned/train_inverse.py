"""``python -m learned.train_inverse``: train the inverse model with LightningCLI.

Usage (LightningCLI's own syntax)::

    python -m learned.train_inverse [fit | validate] [--settings configs/inverse.yaml] [--model.physics FILE] [--model.hybrid CKPT]
        [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

Defaults (``configs/inverse.yaml``): the rotordynamics physics of ``configs/catapult.yaml``, a
24 x 16 shooting grid over ``76-104 rad/s x 0.04-0.2 s`` (solved once, cached under the root
dir: the reachability labels and the validation targets), the knots in the switch
parametrisation (:mod:`learned.inversion.family`) warm-started on the family's simulated
outcomes, then 8 amortised epochs through the simulator; CSV logs, checkpoints on ``val/loss``
(``last.ckpt`` too), early stopping. ``--model.physics`` takes a ``sysid.fit``
``params.yaml``; ``--model.hybrid`` a ``learned.train`` checkpoint (the inverse is then trained
for the hybrid model). ``--model.box`` is linked to ``--data.box``. ``--ckpt_path`` resumes.
Accelerator, devices and strategy are Lightning's (``--trainer.accelerator gpu``). ``--settings``
(``-c``) is LightningCLI's ``--config`` (module notes of :mod:`learned.train`); ``--help`` prints the
live parser's help stored in ``learned/help/train_inverse.txt`` (:mod:`learned._help`). The library function
is :func:`learned.inversion.training.train_inverse`.

`fit` (the default) trains; `validate` evaluates the weights of ``--ckpt_path`` on the validation
split. After training the command says where the checkpoints went (``--trainer.default_root_dir``).
"""

from __future__ import annotations

from collections.abc import Sequence

from learned._defaults import INVERSE_CONFIG as DEFAULT_CONFIG
from learned._help import training_entry

__all__ = ["DEFAULT_CONFIG", "cli_main", "main"]


def cli_main(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``), then fit (resuming from ``--ckpt_path`` if given); returns the CLI."""
    from learned.inversion.training import inverse_cli

    return inverse_cli(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m learned.train_inverse`` and ``catapult train-inverse`` (module notes).

    A request for help prints the stored help without importing torch (:func:`learned._help.training_entry`).
    """
    return training_entry("train_inverse", cli_main, argv)


if __name__ == "__main__":
    from sysid._cli import run_cli

    run_cli(main)
