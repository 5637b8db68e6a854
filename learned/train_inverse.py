"""``python -m learned.train_inverse``: train the inverse model with LightningCLI.

Usage (LightningCLI's own syntax)::

    python -m learned.train_inverse [fit | validate] [--config configs/inverse.yaml] [--model.physics FILE] [--model.hybrid CKPT]
        [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

Defaults (``configs/inverse.yaml``): the rotordynamics physics of ``configs/catapult.yaml``, a
24 x 16 shooting grid over ``76-104 rad/s x 0.04-0.2 s`` (solved once, cached under the root
dir), warm start, then amortised epochs through the simulator; CSV logs, checkpoints on
``val/loss`` (``last.ckpt`` too), early stopping. ``--model.physics`` takes a ``sysid.fit``
``params.yaml``; ``--model.hybrid`` a ``learned.train`` checkpoint (the inverse is then trained
for the hybrid model). ``--model.box`` is linked to ``--data.box``. ``--ckpt_path`` resumes.
Accelerator, devices and strategy are Lightning's (``--trainer.accelerator gpu``). The library function
is :func:`learned.inversion.training.train_inverse`.

`fit` (the default) trains; `validate` evaluates the weights of ``--ckpt_path`` on the validation
split. After training the command says where the checkpoints went (``--trainer.default_root_dir``).
"""

from __future__ import annotations

from collections.abc import Sequence

from learned.inversion.training import DEFAULT_CONFIG, inverse_cli

__all__ = ["DEFAULT_CONFIG", "cli_main"]


def cli_main(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``), then fit (resuming from ``--ckpt_path`` if given); returns the CLI."""
    return inverse_cli(args)


if __name__ == "__main__":
    from sysid._cli import run_cli

    from learned._lightning import training_main

    run_cli(lambda argv: training_main(cli_main))   # LightningCLI reads sys.argv itself
