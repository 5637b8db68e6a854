"""Shared plumbing of the project's LightningCLI commands.

* :func:`run_training_cli`: the common shape of ``python -m learned.train`` and
  ``python -m learned.train_inverse``: a :class:`lightning.pytorch.cli.LightningCLI` over one
  LightningModule and one LightningDataModule, the project's YAML as the default config file,
  a ``--ckpt_path`` option to resume, a CSV logger under ``--trainer.default_root_dir`` when the
  config says ``logger: true``, one intra-op thread (the simulator's tensors are small), then ``fit``.

Checkpoints are read by :mod:`learned.residual.checkpoint`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

import torch
from lightning.pytorch.cli import LightningCLI

from learned._paths import resolve_path

__all__ = ["run_training_cli", "training_main"]


class _CLI(LightningCLI):
    links: tuple[tuple[str, str], ...] = ()

    def add_arguments_to_parser(self, parser) -> None:
        for src, dst in self.links:
            parser.link_arguments(src, dst)
        parser.add_argument("--ckpt_path", type=str | None, default=None, help="resume from this checkpoint")

    def instantiate_trainer(self, **kwargs):
        # the default logger: CSV logs under --trainer.default_root_dir (checkpoints follow the logger's folder)
        cfg = self.config_init.get("trainer", {}) if hasattr(self, "config_init") else {}
        if cfg.get("logger") in (None, True):
            from lightning.pytorch.loggers import CSVLogger

            root = cfg.get("default_root_dir") or os.getcwd()
            kwargs = {**kwargs, "logger": CSVLogger(save_dir=root, name="csv")}
        return super().instantiate_trainer(**kwargs)


def run_training_cli(model_class, datamodule_class, default_config: str, args: Sequence[str] | None = None, *,
                     links: Sequence[tuple[str, str]] = ()) -> LightningCLI:
    """Build the CLI (``run=False``) and fit, resuming from ``--ckpt_path`` if given; returns the CLI."""
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    argv = list(sys.argv[1:] if args is None else args)
    default_cfg = resolve_path(default_config)
    cls = type("CLI", (_CLI,), {"links": tuple(links)})
    cli = cls(model_class, datamodule_class, run=False, args=argv, seed_everything_default=0,
              parser_kwargs={"default_config_files": [str(default_cfg)] if default_cfg.is_file() else []},
              save_config_kwargs={"overwrite": True})
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=cli.config.get("ckpt_path"))
    return cli


def training_main(cli_main, argv: Sequence[str] | None = None) -> int:
    """``cli_main(argv)`` as a command's entry point for :func:`sysid._cli.run_cli`.

    A missing file (the dataset's manifest, a physics file, a checkpoint) is a user error: it becomes
    an :class:`~sysid.InputError`, so the command prints one line and exits 2. ``ConfigError`` and
    ``InputError`` pass through to ``run_cli`` as they are.
    """
    from sysid._errors import InputError

    try:
        cli_main(argv)
    except FileNotFoundError as exc:
        raise InputError(str(exc)) from None
    return 0
