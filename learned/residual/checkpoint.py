"""Reading the project's Lightning checkpoints, and the residual network's in particular.

:func:`read_checkpoint` is the one ``torch.load`` of the learned models: ``weights_only=True``
(tensors and plain containers only, nothing else is unpickled), from at most
:data:`MAX_CHECKPOINT_BYTES` read through :func:`sysid._io.read_bytes` (a regular file, bounded
before and while reading), with one-line :class:`~sysid.InputError`\\ s naming the file when it is
missing, too large, unreadable (a truncated or garbage file), not a Lightning checkpoint, or holds
a weight that is not finite (NaN or inf: every later use of such a model would fail far from its
cause). Every consumer of a checkpoint goes through it: the residual model's loader below, the
inverse model's (:func:`learned.inversion.network.load_inverse`: ``learned.inverse``,
``learned.export``, ``learned.compare_inverse``, the pipeline), and the trainings' ``--ckpt_path``.

:func:`load_checkpoint` rebuilds a :class:`~learned.residual.system.ResidualSystem` from its saved
hyper-parameters, the parameter set stored in the checkpoint
(:data:`~learned.residual.system.PHYSICS_KEY`) and its ``state_dict``. The physics file named in the
hyper-parameters is provenance only: deleting or editing it changes nothing. A checkpoint written
before the parameter set was stored holds only that path: it loads from the file if the file is
still there, with a :class:`CheckpointWarning` (the file may have changed since the training), and
otherwise fails with one line naming the checkpoint and the missing file.

Errors name the checkpoint file, not a command-line option: the commands add their option's name.
"""

from __future__ import annotations

import io
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from sysid._errors import ConfigError, InputError
from sysid._io import read_bytes
from sysid.model.params import default_config_path

from learned._paths import resolve_path
from learned.residual.system import PHYSICS_KEY, ResidualSystem

__all__ = ["CheckpointWarning", "MAX_CHECKPOINT_BYTES", "check_finite_state", "load_checkpoint", "read_checkpoint"]

#: Largest checkpoint file read [bytes] (the project's are well under 1 MiB).
MAX_CHECKPOINT_BYTES = 2**30


class CheckpointWarning(UserWarning):
    """A checkpoint that loads, but not from its own content alone (its physics read from a file)."""


def _first_line(exc: BaseException, limit: int = 160) -> str:
    text = str(exc).strip()
    # torch's weights_only refusal is a paragraph; its cause follows "WeightsUnpickler error:"
    marker = "WeightsUnpickler error:"
    if marker in text:
        text = text.split(marker, 1)[1].strip()
    return (text.splitlines()[0].strip() if text else type(exc).__name__)[:limit]


def check_finite_state(path: str | Path, state: dict[str, Any], what: str = "weight") -> None:
    """Raise :class:`~sysid.InputError` naming ``path`` and the key when a floating tensor of ``state`` is not finite."""
    for key, value in state.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise InputError(f"{path}: {what} {key!s} is not finite (NaN or inf): not a usable checkpoint")


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A Lightning checkpoint read with ``weights_only=True`` (its ``state_dict`` and ``hyper_parameters`` dicts).

    Raises
    ------
    InputError
        One line naming ``path``: missing, not a regular file, over :data:`MAX_CHECKPOINT_BYTES`,
        unreadable with ``weights_only=True`` (garbage, truncated, or holding arbitrary objects),
        not a Lightning checkpoint, or a ``state_dict`` tensor that is not finite.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{path} does not exist (or is not a file)")
    data = read_bytes(p, "checkpoint", max_bytes=MAX_CHECKPOINT_BYTES)
    try:
        ck = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, ValueError, OSError,
            AttributeError, TypeError, KeyError, IndexError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"{path} is not a checkpoint readable with weights_only=True ({_first_line(exc)})") from None
    if not isinstance(ck, dict) or not isinstance(ck.get("state_dict"), dict) or not isinstance(ck.get("hyper_parameters"), dict):
        raise InputError(f"{path} is not a Lightning checkpoint (no state_dict / hyper_parameters)")
    check_finite_state(path, ck["state_dict"])
    return ck


def _stored_physics(path: str | Path, ck: dict[str, Any], hp: dict[str, Any]) -> dict | str | None:
    """What to pass as ``physics``: the stored content, or (old checkpoints) the file if it still exists."""
    stored = ck.get(PHYSICS_KEY)
    if stored is not None:
        if not isinstance(stored, dict):
            raise InputError(f"{path}: its stored physics parameters are not a mapping ({type(stored).__name__})")
        return stored
    src = hp.get("physics")
    if src is not None and not isinstance(src, str):
        raise InputError(f"{path}: its physics hyper-parameter is neither a file nor stored parameters")
    file = resolve_path(src) if src else default_config_path()
    if not file.is_file():
        raise InputError(f"{path}: an old checkpoint that stores only the path of its physics parameters, "
                         f"and {src} does not exist (restore that file, or retrain)")
    warnings.warn(f"{path}: an old checkpoint without its physics parameters; they are read from {file} "
                  "(if that file changed since the training, so does the model)", CheckpointWarning, stacklevel=3)
    return src


def load_checkpoint(path: str | Path) -> tuple[ResidualSystem, dict]:
    """``(system, datamodule_hparams)`` from a checkpoint of :class:`~learned.residual.system.ResidualSystem`.

    The system is in eval mode, its parameter set the one stored in the checkpoint (module notes);
    ``datamodule_hparams`` are the training data module's (``{}`` if absent).

    Raises
    ------
    InputError
        One line naming ``path``: not a readable checkpoint (:func:`read_checkpoint`), not a
        residual network's, an old checkpoint whose physics file is gone, or unusable content.
    """
    ck = read_checkpoint(path)
    hp = {k: v for k, v in ck["hyper_parameters"].items() if not str(k).startswith("_")}
    hp["physics"] = _stored_physics(path, ck, hp)
    try:
        system = ResidualSystem(**hp)
    except TypeError as exc:
        raise InputError(f"{path}: hyper-parameters are not those of a ResidualSystem ({exc})") from None
    except (ConfigError, InputError) as exc:
        raise InputError(f"{path}: its physics parameters cannot be used ({exc})") from None
    except FileNotFoundError as exc:
        raise InputError(f"{path}: its physics file is missing ({exc})") from None
    except ValueError as exc:
        raise InputError(f"{path}: bad hyper-parameters ({exc})") from None
    try:
        system.load_state_dict(ck["state_dict"])
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise InputError(f"{path}: state_dict does not match its hyper-parameters "
                         f"({' '.join(first[:2])[:200]})") from None
    system.eval()
    dm_hp = ck.get("datamodule_hyper_parameters")
    return system, dict(dm_hp) if isinstance(dm_hp, dict) else {}
