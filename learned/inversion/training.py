"""Training of the inverse model: the LightningCLI run and its outcome as a typed result.

:func:`inverse_cli` builds the :class:`lightning.pytorch.cli.LightningCLI` over
:class:`learned.inversion.system.InverseSystem` and
:class:`learned.inversion.data.InverseDataModule` (defaults from :data:`DEFAULT_CONFIG`;
``model.box`` linked to ``data.box``) and fits; ``python -m learned.train_inverse`` is this
function over the command line. :func:`train_inverse` is the same run from typed arguments and
returns a :class:`learned.residual.training.TrainingResult`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Optional, Union

from learned._defaults import INVERSE_CONFIG
from learned._lightning import run_training_cli
from learned.residual.checkpoint import read_checkpoint
from learned.inversion.data import InverseDataModule
from learned.inversion.system import InverseSystem
from learned.residual.training import TrainingResult, trainer_args, training_result

__all__ = ["DEFAULT_CONFIG", "LINKS", "inverse_cli", "train_inverse"]

DEFAULT_CONFIG = INVERSE_CONFIG
#: LightningCLI argument links: the data module's target box is the model's.
LINKS = (("model.box", "data.box"),)

PathLike = Union[str, Path]


def inverse_cli(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``) from LightningCLI arguments, then fit (resuming from ``--ckpt_path``).

    ``args`` None reads ``sys.argv``. Returns the :class:`~lightning.pytorch.cli.LightningCLI`.
    """
    return run_training_cli(InverseSystem, InverseDataModule, DEFAULT_CONFIG, args, links=list(LINKS),
                            checkpoint_reader=read_checkpoint)


def train_inverse(*, root_dir: PathLike, physics: Optional[PathLike] = None, hybrid: Optional[PathLike] = None,
                  max_epochs: Optional[int] = None, seed: Optional[int] = None, progress: Optional[bool] = None,
                  extra_args: Sequence[str] = ()) -> TrainingResult:
    """Train the inverse model and return the best checkpoint.

    Parameters
    ----------
    root_dir : path
        ``trainer.default_root_dir``: logs, checkpoints and the cached shooting table go under it.
    physics : path, optional
        ``model.physics``: the parameter file (e.g. a fit's ``params.yaml``).
    hybrid : path, optional
        ``model.hybrid``: a residual-network checkpoint; the inverse is then trained for the
        hybrid model (physics + residual), else for the physics alone.
    max_epochs, seed : int, optional
        ``trainer.max_epochs`` and ``seed_everything``.
    progress : bool, optional
        The trainer's progress bar and, when False, the shooting table's (``data.progress``).
    extra_args : sequence of str
        More LightningCLI arguments, applied last.

    Omitted values are those of :data:`DEFAULT_CONFIG`.
    """
    argv: list[str] = []
    if physics is not None:
        argv += ["--model.physics", str(physics)]
    if hybrid is not None:
        argv += ["--model.hybrid", str(hybrid)]
    argv += trainer_args(root_dir, max_epochs, seed, progress)
    if progress is False:
        argv += ["--data.progress", "false"]
    argv += [str(a) for a in extra_args]
    return training_result(inverse_cli(argv), root_dir)
