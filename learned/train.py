"""``python -m learned.train``: train the residual network with LightningCLI (issue 6, part 2).

Usage (LightningCLI's own syntax)::

    python -m learned.train [--config configs/residual.yaml] [--data.dataset DIR] [--model.physics FILE]
        [--trainer.max_epochs N] [--trainer.default_root_dir DIR] [--ckpt_path CKPT]

Without ``--config`` the defaults are those of ``configs/residual.yaml`` (the bundled dataset,
``configs/catapult.yaml`` physics, CSV logs, checkpoints and early stopping on ``val/loss``).
``--model.physics`` is linked to ``--data.physics`` (theta0 and the onset-based trigger offsets).
``--ckpt_path`` resumes from a checkpoint. Accelerator, devices and strategy are Lightning's
(``--trainer.accelerator gpu --trainer.devices 2``); there is no distribution code here.
The saved ``config.yaml`` (in the log folder) reproduces a run.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

import torch
from lightning.pytorch.cli import LightningCLI

from .data import TrialDataModule, resolve_path
from .systems import ResidualSystem

__all__ = ["DEFAULT_CONFIG", "cli_main"]

DEFAULT_CONFIG = "configs/residual.yaml"


class _CLI(LightningCLI):
    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("model.physics", "data.physics")
        parser.add_argument("--ckpt_path", type=str | None, default=None, help="resume from this checkpoint")

    def instantiate_trainer(self, **kwargs):
        # the default logger: CSV logs under --trainer.default_root_dir (checkpoints follow the logger's folder)
        cfg = self.config_init.get("trainer", {}) if hasattr(self, "config_init") else {}
        if cfg.get("logger") in (None, True):
            from lightning.pytorch.loggers import CSVLogger

            root = cfg.get("default_root_dir") or os.getcwd()
            kwargs = {**kwargs, "logger": CSVLogger(save_dir=root, name="csv")}
        return super().instantiate_trainer(**kwargs)


def cli_main(args: Sequence[str] | None = None) -> _CLI:
    """Build the CLI (``run=False``), then fit (and resume from ``--ckpt_path`` if given)."""
    if "OMP_NUM_THREADS" not in os.environ:
        # the simulator's tensors are small: one intra-op thread avoids oversubscription stalls on CPU
        torch.set_num_threads(1)
    argv = list(sys.argv[1:] if args is None else args)
    default_cfg = resolve_path(DEFAULT_CONFIG)
    cli = _CLI(ResidualSystem, TrialDataModule, run=False, args=argv, seed_everything_default=0,
               parser_kwargs={"default_config_files": [str(default_cfg)] if default_cfg.is_file() else []},
               save_config_kwargs={"overwrite": True})
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=cli.config.get("ckpt_path"))
    return cli


if __name__ == "__main__":
    cli_main()
