"""``python -m learned.train_inverse``: train the inverse model with LightningCLI (issue 7, part 2).

Usage (LightningCLI's own syntax)::

    python -m learned.train_inverse [--config configs/inverse.yaml] [--model.physics FILE] [--model.hybrid CKPT]
        [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

Defaults (``configs/inverse.yaml``): the rotordynamics physics of ``configs/catapult.yaml``, a
16 x 16 shooting grid over ``76-104 rad/s x 0.04-0.2 s`` (solved once, cached under the root
dir), warm start, then amortised epochs through the simulator; CSV logs, checkpoints on
``val/loss`` (``last.ckpt`` too), early stopping. ``--model.physics`` takes a ``sysid.fit``
``params.yaml``; ``--model.hybrid`` a ``learned.train`` checkpoint (the inverse is then trained
for the hybrid model). ``--model.box`` is linked to ``--data.box``. ``--ckpt_path`` resumes.
Accelerator, devices and strategy are Lightning's (``--trainer.accelerator gpu``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

import torch
from lightning.pytorch.cli import LightningCLI

from .data import resolve_path
from .inverse_data import InverseDataModule
from .inverse_system import InverseSystem

__all__ = ["DEFAULT_CONFIG", "cli_main"]

DEFAULT_CONFIG = "configs/inverse.yaml"


class _CLI(LightningCLI):
    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("model.box", "data.box")
        parser.add_argument("--ckpt_path", type=str | None, default=None, help="resume from this checkpoint")

    def instantiate_trainer(self, **kwargs):
        cfg = self.config_init.get("trainer", {}) if hasattr(self, "config_init") else {}
        if cfg.get("logger") in (None, True):
            from lightning.pytorch.loggers import CSVLogger

            root = cfg.get("default_root_dir") or os.getcwd()
            kwargs = {**kwargs, "logger": CSVLogger(save_dir=root, name="csv")}
        return super().instantiate_trainer(**kwargs)


def cli_main(args: Sequence[str] | None = None) -> _CLI:
    """Build the CLI (``run=False``), then fit (resuming from ``--ckpt_path`` if given); returns the CLI."""
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)   # small per-step tensors: one intra-op thread avoids oversubscription
    argv = list(sys.argv[1:] if args is None else args)
    default_cfg = resolve_path(DEFAULT_CONFIG)
    cli = _CLI(InverseSystem, InverseDataModule, run=False, args=argv, seed_everything_default=0,
               parser_kwargs={"default_config_files": [str(default_cfg)] if default_cfg.is_file() else []},
               save_config_kwargs={"overwrite": True})
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=cli.config.get("ckpt_path"))
    return cli


if __name__ == "__main__":
    cli_main()
