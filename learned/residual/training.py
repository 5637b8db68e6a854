"""Training of the residual network: the LightningCLI run and its outcome as a typed result.

:func:`residual_cli` builds the :class:`lightning.pytorch.cli.LightningCLI` over
:class:`learned.residual.system.ResidualSystem` and :class:`learned.residual.data.TrialDataModule`
(defaults from :data:`DEFAULT_CONFIG`; ``model.physics`` linked to ``data.physics`` and
``model.friction_law`` to ``data.friction_law``) and fits; ``python -m learned.train`` is this
function over the command line. :func:`train_residual` is the same run from typed arguments and
returns a :class:`TrainingResult` (best checkpoint, its score, epochs run);
:func:`training_result` reads that result off a finished run (also used for the inverse model).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Union

from learned._defaults import RESIDUAL_CONFIG
from learned._lightning import run_training_cli
from learned.residual.checkpoint import read_checkpoint
from learned.residual.data import TrialDataModule
from learned.residual.system import ResidualSystem

__all__ = ["DEFAULT_CONFIG", "LINKS", "TrainingResult", "residual_cli", "train_residual", "training_result",
           "trainer_args"]

DEFAULT_CONFIG = RESIDUAL_CONFIG
#: LightningCLI argument links: the data module follows the model's physics and friction law.
LINKS = (("model.physics", "data.physics"), ("model.friction_law", "data.friction_law"))

PathLike = Union[str, Path]


@dataclass(frozen=True)
class TrainingResult:
    """Outcome of a training run.

    Attributes
    ----------
    checkpoint : pathlib.Path
        The best checkpoint (by the monitored metric; the last one when none was ranked).
    best_score : float or None
        The monitored metric of that checkpoint (``val/loss``), None when not finite or not ranked.
    epochs_run : int
        ``trainer.current_epoch`` at the end of the run.
    root_dir : pathlib.Path
        The run's ``trainer.default_root_dir``.
    """

    checkpoint: Path
    best_score: Optional[float]
    epochs_run: int
    root_dir: Path

    def relative_checkpoint(self) -> str:
        """The checkpoint's path relative to :attr:`root_dir` (POSIX form)."""
        return self.checkpoint.resolve().relative_to(self.root_dir.resolve()).as_posix()


def _finite(v: Any) -> Optional[float]:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def training_result(cli, root_dir: PathLike) -> TrainingResult:
    """The :class:`TrainingResult` of a fitted LightningCLI whose checkpoints lie under ``root_dir``.

    Raises
    ------
    RuntimeError
        No checkpoint was written.
    """
    root = Path(root_dir)
    cb = cli.trainer.checkpoint_callback
    best = getattr(cb, "best_model_path", "") if cb is not None else ""
    if not best:
        best = getattr(cb, "last_model_path", "") if cb is not None else ""
    if not best or not Path(best).is_file():
        cands = sorted(root.rglob("*.ckpt"))
        if not cands:
            raise RuntimeError(f"no checkpoint was written under {root}")
        best = str(cands[-1])
    return TrainingResult(checkpoint=Path(best), best_score=_finite(getattr(cb, "best_model_score", None)),
                          epochs_run=int(cli.trainer.current_epoch), root_dir=root)


def trainer_args(root_dir: Optional[PathLike] = None, max_epochs: Optional[int] = None, seed: Optional[int] = None,
                 progress: Optional[bool] = None) -> list[str]:
    """LightningCLI arguments of the trainer settings that are given (None: the config file's)."""
    out: list[str] = []
    if root_dir is not None:
        out += ["--trainer.default_root_dir", str(root_dir)]
    if max_epochs is not None:
        out += ["--trainer.max_epochs", str(int(max_epochs))]
    if seed is not None:
        out += ["--seed_everything", str(int(seed))]
    if progress is not None:
        out += ["--trainer.enable_progress_bar", "true" if progress else "false"]
    return out


def residual_cli(args: Sequence[str] | None = None):
    """Build the CLI (``run=False``) from LightningCLI arguments, then fit (resuming from ``--ckpt_path``).

    ``args`` None reads ``sys.argv``. Returns the :class:`~lightning.pytorch.cli.LightningCLI`.
    """
    return run_training_cli(ResidualSystem, TrialDataModule, DEFAULT_CONFIG, args, links=list(LINKS),
                            checkpoint_reader=read_checkpoint)


def train_residual(*, root_dir: PathLike, dataset: Optional[PathLike] = None, physics: Optional[PathLike] = None,
                   fit_report: Optional[PathLike] = None, max_epochs: Optional[int] = None, seed: Optional[int] = None,
                   progress: Optional[bool] = None, extra_args: Sequence[str] = (),
                   weights: Optional[Mapping[str, float]] = None) -> TrainingResult:
    """Train the residual network and return the best checkpoint.

    Parameters
    ----------
    root_dir : path
        ``trainer.default_root_dir``: logs and checkpoints go under it.
    dataset : path or list of paths, optional
        ``data.dataset``: the recorded trials (several folders: a list).
    physics : path, optional
        ``model.physics``: the parameter file of the physics (e.g. a fit's ``params.yaml``).
    fit_report : path, optional
        ``data.fit_report``: the fit's ``report.json`` (its trigger offsets).
    max_epochs, seed : int, optional
        ``trainer.max_epochs`` and ``seed_everything``.
    progress : bool, optional
        ``trainer.enable_progress_bar``.
    extra_args : sequence of str
        More LightningCLI arguments, applied last.
    weights : mapping, optional
        ``data.weights``: ``{folder name: weight}`` of the trials of several folders.

    Omitted values are those of :data:`DEFAULT_CONFIG`.
    """
    argv: list[str] = []
    if weights:
        argv += ["--data.weights", json.dumps({str(k): float(v) for k, v in weights.items()})]
    for opt, value in (("--data.dataset", dataset), ("--model.physics", physics), ("--data.fit_report", fit_report)):
        if isinstance(value, (list, tuple)):              # several dataset folders: a list value
            argv += [opt, json.dumps([str(v) for v in value])]
        elif value is not None:
            argv += [opt, str(value)]
    argv += trainer_args(root_dir, max_epochs, seed, progress) + [str(a) for a in extra_args]
    return training_result(residual_cli(argv), root_dir)
