"""Shared plumbing of the project's LightningCLI commands.

* :func:`run_training_cli`: the common shape of ``python -m learned.train`` and
  ``python -m learned.train_inverse``: a :class:`lightning.pytorch.cli.LightningCLI` over one
  LightningModule and one LightningDataModule, the project's YAML as the default config file,
  a ``--ckpt_path`` option to resume, a CSV logger under ``--trainer.default_root_dir`` when the
  config says ``logger: true``, one intra-op thread (the simulator's tensors are small), then ``fit``.
* :func:`training_main`: that run as a command's entry point, with the project's contract for bad
  input (one ``error: ...`` line, exit status 2, nothing left behind).

Bad input fails before Lightning creates anything:

1. every config file (``--config``, the default one) is read with :func:`sysid._io.load_yaml`
   (bounded size, UTF-8, bounded nesting);
2. the CLI is built with jsonargparse's ``exit_on_error=False``: a parse or type error becomes one
   line naming the flag (``--trainer.max_epochs: expected int or None, got 'abc'``) instead of
   70 lines of usage; while it is built, what Lightning prints on stderr is held back and
   replayed only when the build succeeds (the model's and data module's constructors load the
   physics file and the ``--model.hybrid`` checkpoint, so their errors come out alone);
3. before ``fit``: ``--ckpt_path`` is read (by the caller's reader,
   :func:`learned.residual.checkpoint.read_checkpoint`: bounded, finite weights) and must hold the model's state_dict keys and shapes, and the data
   module's ``check_inputs()`` (if it has one) is called.

Should ``fit`` still fail, the log folders that this run created (``csv/version_N``,
``lightning_logs/version_N``, ``checkpoints`` under the root dir, the root dir itself) are removed
unless they hold a checkpoint (a crashed long run keeps what it can resume from); nothing that
existed before the run is touched.

Checkpoints are read by :mod:`learned.residual.checkpoint`.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import io
import logging
import os
import re
import shutil
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Optional

import torch
from lightning.pytorch.cli import LightningCLI

from sysid._errors import ConfigError, InputError
from sysid._io import load_yaml

from learned._paths import resolve_path

__all__ = ["run_training_cli", "training_main", "parse_error_line"]

#: Log folders a run may create under its root dir (checked for what the run itself made).
_LOG_PARTS = ("csv", "lightning_logs", "checkpoints", "config.yaml")


#: What ``--help`` of a training tool says first (in place of "Lightning Trainer command line tool").
DESCRIPTION = ("[fit | validate]: fit (the default) trains, validate evaluates the weights of --ckpt_path on the "
               "validation split; checkpoints go under --trainer.default_root_dir. --settings is this tool's YAML "
               "(LightningCLI's --config; --config is the catapult parameter file in the other tools).")


class _CLI(LightningCLI):
    links: tuple[tuple[str, str], ...] = ()
    created: Optional["_Created"] = None

    def init_parser(self, **kwargs):
        # LightningCLI's own parser, its config-file option spelt --settings (as the pipeline's settings file):
        # in every other tool of the project --config is the catapult parameter file
        from jsonargparse import ActionConfigFile
        from lightning.pytorch import __version__

        kwargs.setdefault("dump_header", [f"lightning.pytorch=={__version__}"])
        parser = self.parser_class(**kwargs)
        parser.add_argument("-c", "--settings", action=ActionConfigFile,
                            help="this tool's settings, a LightningCLI YAML file (default: the config file named above)")
        return parser

    def add_arguments_to_parser(self, parser) -> None:
        for src, dst in self.links:
            parser.link_arguments(src, dst)
        parser.add_argument("--ckpt_path", type=str | None, default=None, help="resume from this checkpoint")
        if "friction_law" in inspect.signature(self.model_class).parameters:
            parser.add_argument("--friction", type=str | None, default=None,
                                help="friction law, as in sysid.fit (sets --model.friction_law)")

    def before_instantiate_classes(self) -> None:
        # --friction is the project's spelling of the friction law (sysid.fit, sysid.fit_actuator)
        law = self.config.get("friction") if "friction" in self.config else None
        if law is not None:
            self.config["model.friction_law"] = law
            if "data.friction_law" in self.config:
                self.config["data.friction_law"] = law

    def instantiate_trainer(self, **kwargs):
        # the default logger: CSV logs under --trainer.default_root_dir (checkpoints follow the logger's folder)
        cfg = self.config_init.get("trainer", {}) if hasattr(self, "config_init") else {}
        root = cfg.get("default_root_dir") or os.getcwd()
        self.created = _Created(Path(root))
        if cfg.get("logger") in (None, True):
            from lightning.pytorch.loggers import CSVLogger

            kwargs = {**kwargs, "logger": CSVLogger(save_dir=root, name="csv")}
        return super().instantiate_trainer(**kwargs)


class _Created:
    """What exists of a run's log folders before it starts, to remove only what the run adds."""

    def __init__(self, root: Path):
        self.root = root
        self.top = root                           # the highest folder that does not exist yet (None: all do)
        while not self.top.exists() and self.top.parent != self.top and not self.top.parent.exists():
            self.top = self.top.parent
        self.root_existed = root.exists()
        self.before: set[Path] = set()
        if self.root_existed:
            for part in _LOG_PARTS:
                p = root / part
                if p.exists():
                    self.before.add(p)
                    if p.is_dir():
                        self.before.update(p.iterdir())

    def _new(self) -> list[Path]:
        if not self.root_existed:
            return [self.top] if self.top.exists() else []
        out = []
        for part in _LOG_PARTS:
            p = self.root / part
            if not p.exists():
                continue
            if p not in self.before:
                out.append(p)
            elif p.is_dir():
                out += [q for q in p.iterdir() if q not in self.before]
        return out

    def remove(self) -> None:
        """Remove the folders and files the run added, unless one of them holds a checkpoint."""
        new = self._new()
        if any(q.suffix == ".ckpt" for p in new if p.is_dir() for q in p.rglob("*.ckpt")):
            return
        for p in new:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()


def _flat(exc: BaseException, limit: int = 400) -> str:
    return " ".join(str(exc).split())[:limit]


def parse_error_line(message: str) -> str:
    """jsonargparse's (multi-line) parse error as one line naming the flag.

    ``Parser key "trainer.max_epochs": ... Expected a <class 'int'> ... Given value: abc`` becomes
    ``--trainer.max_epochs: expected int or None, got 'abc'``; other messages are joined into one line.
    """
    text = str(message).strip()
    key = re.search(r'[Pp]arser key "([^"]+)"', text)
    given = re.search(r"Given value: (.*)", text)
    if key:
        expected = re.findall(r"Expected a <class '([\w.]+)'>", text)
        names = [("None" if e == "NoneType" else e.rsplit(".", 1)[-1]) for e in dict.fromkeys(expected)]
        exp = f"expected {' or '.join(names)}" if names else "invalid value"
        got = f", got {given.group(1).strip()!r}" if given else ""
        return f"--{key.group(1)}: {exp}{got}"
    flat = " ".join(line.strip() for line in text.splitlines() if line.strip())
    return flat[:400]


@contextlib.contextmanager
def _held_stderr() -> Iterator[io.StringIO]:
    """Hold back what is written to stderr (``sys.stderr``, Lightning's log handlers, warnings)."""
    buf = io.StringIO()
    handlers = []
    for name in ("lightning.pytorch", "lightning.fabric", "lightning", "pytorch_lightning"):
        for h in logging.getLogger(name).handlers:
            if isinstance(h, logging.StreamHandler) and getattr(h, "stream", None) in (sys.stderr, sys.__stderr__):
                handlers.append((h, h.setStream(buf)))
    try:
        with contextlib.redirect_stderr(buf), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"LightningCLI's args parameter is intended")
            yield buf
    finally:
        for h, old in handlers:
            h.setStream(old)


#: Lines of Lightning's start-up that a user cannot act on: the accelerator inventory, advertising, the
#: seed and the echo of limits the user set; everything else it says is shown.
BANNERS = (re.compile(r"^(GPU|TPU|HPU|IPU) available: "), re.compile(r"^\W*Tip: "), re.compile(r"^Seed set to "),
           re.compile(r"^`Trainer\(limit_\w+=[\d.]+\)` was configured so "))
#: Warnings raised inside Lightning or torch about their own internals (not the user's settings).
INTERNAL_WARNINGS = (r".*isinstance\(treespec, LeafSpec\).*",)


def _without_banners(text: str) -> str:
    """``text`` without the lines of :data:`BANNERS`."""
    return "".join(line for line in text.splitlines(keepends=True) if not any(b.match(line) for b in BANNERS))


@contextlib.contextmanager
def _plain_warnings() -> Iterator[None]:
    """During training: a warning is one line ``warning: MESSAGE`` on stderr (no source path: it is about
    the user's data or settings, not the line that raised it); :data:`INTERNAL_WARNINGS` are not shown."""
    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"warning: {str(message).strip()}\n")

    with warnings.catch_warnings():
        for pattern in INTERNAL_WARNINGS:
            warnings.filterwarnings("ignore", message=pattern)
        warnings.showwarning = show
        yield


#: the settings file's option (LightningCLI's ``--config``), its short form, and the old spelling
SETTINGS_FLAGS = ("--settings", "-c")
OLD_SETTINGS_FLAG = "--config"


def _config_files(argv: Sequence[str]) -> list[tuple[str, str]]:
    """``(flag, file)`` of every settings file on the command line."""
    out = []
    for i, a in enumerate(argv):
        if a in SETTINGS_FLAGS and i + 1 < len(argv):
            out.append((a, argv[i + 1]))
        elif a.startswith("--settings="):
            out.append(("--settings", a.split("=", 1)[1]))
    return out


def _renamed_settings(argv: Sequence[str]) -> list[str]:
    """``argv`` with the old ``--config FILE`` spelt ``--settings FILE`` (a one-line warning on stderr when it was)."""
    out, old = [], False
    for a in argv:
        if a == OLD_SETTINGS_FLAG or a.startswith(OLD_SETTINGS_FLAG + "="):
            a, old = "--settings" + a[len(OLD_SETTINGS_FLAG):], True
        out.append(a)
    if old:
        sys.stderr.write("warning: --config of the training tools is now --settings (--config is the catapult "
                         "parameter file in the other tools)\n")
    return out


def _check_config_files(argv: Sequence[str], default_cfg: Path) -> None:
    """Each ``--config`` file (and the default one) parses as a bounded YAML mapping."""
    if default_cfg.is_file():
        load_yaml(default_cfg, "default config file")
    for flag, value in _config_files(argv):
        p = Path(value)
        if not p.exists():
            raise InputError(f"{flag}: {value} does not exist")
        try:
            data = load_yaml(p, "settings file")
        except InputError as exc:
            raise InputError(f"{flag}: {exc}") from None
        if data is not None and not isinstance(data, dict):
            raise InputError(f"{flag}: {value}: expected a mapping of settings, got {type(data).__name__}")


def _read_plain(path) -> dict:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the file's
        raise InputError(f"{path} is not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or not isinstance(ck.get("state_dict"), dict):
        raise InputError(f"{path} is not a Lightning checkpoint (no state_dict)")
    return ck


def _check_matches(path, got: dict, want: dict) -> None:
    """``--ckpt_path``'s state_dict has the model's keys and shapes (else one line naming the first difference)."""
    for key, value in want.items():
        if key not in got:
            raise InputError(f"--ckpt_path: {path}: not a checkpoint of this model (no {key!r} in its state_dict)")
        other = got[key]
        if isinstance(value, torch.Tensor) and (not isinstance(other, torch.Tensor) or other.shape != value.shape):
            shape = tuple(other.shape) if isinstance(other, torch.Tensor) else type(other).__name__
            raise InputError(f"--ckpt_path: {path}: not a checkpoint of this model ({key!r} is {shape}, "
                             f"the model's {tuple(value.shape)})")
    extra = [k for k in got if k not in want]
    if extra:
        raise InputError(f"--ckpt_path: {path}: not a checkpoint of this model ({extra[0]!r} is not the model's)")


#: the LightningCLI subcommands the training tools accept (``fit`` is also the default)
SUBCOMMANDS = ("fit", "validate")


def run_training_cli(model_class, datamodule_class, default_config: str, args: Sequence[str] | None = None, *,
                     links: Sequence[tuple[str, str]] = (), checkpoint_reader=None) -> LightningCLI:
    """Build the CLI (``run=False``) and fit, resuming from ``--ckpt_path`` if given; returns the CLI.

    ``checkpoint_reader(path) -> dict`` reads ``--ckpt_path`` for the check before ``fit``
    (:func:`learned.residual.checkpoint.read_checkpoint`; None: ``torch.load`` with
    ``weights_only=True``, errors as one line).

    Bad input (module notes) raises :class:`~sysid.InputError` (or the model's ``ConfigError``)
    before anything is written.
    """
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    argv = _renamed_settings(sys.argv[1:] if args is None else args)
    # LightningCLI's subcommand form: `fit` (the default) or `validate` (of --ckpt_path's weights)
    sub = "fit"
    if argv and not argv[0].startswith("-"):
        if argv[0] not in SUBCOMMANDS:
            raise InputError(f"unknown subcommand {argv[0]!r} (use {' or '.join(SUBCOMMANDS)}, or none for fit)")
        sub, argv = argv[0], argv[1:]
    default_cfg = resolve_path(default_config)
    _check_config_files(argv, default_cfg)
    cls = type("CLI", (_CLI,), {"links": tuple(links)})
    with _held_stderr() as held:
        try:
            cli = cls(model_class, datamodule_class, run=False, args=argv, seed_everything_default=0,
                      parser_kwargs={"default_config_files": [str(default_cfg)] if default_cfg.is_file() else [],
                                     "exit_on_error": False, "description": DESCRIPTION},
                      save_config_kwargs={"overwrite": True})
        except argparse.ArgumentError as exc:
            raise InputError(parse_error_line(str(exc))) from None
        except MisconfigurationException as exc:
            raise InputError(f"trainer: {_flat(exc)}") from None
        except RecursionError:
            raise InputError("an argument or config value nests too deeply") from None
        except (InputError, ConfigError, FileNotFoundError):
            raise
        except ValueError as exc:             # a constructor's check of a hyper-parameter (names it)
            raise InputError(_flat(exc)) from None
        created = cli.created
        try:
            ckpt_path = cli.config.get("ckpt_path")
            if ckpt_path:
                try:
                    ck = (checkpoint_reader or _read_plain)(ckpt_path)
                except InputError as exc:
                    raise InputError(f"--ckpt_path: {exc}") from None
                _check_matches(ckpt_path, ck["state_dict"], cli.model.state_dict())
            check = getattr(cli.datamodule, "check_inputs", None)
            if callable(check):
                check()
        except BaseException:
            if created is not None:
                created.remove()
            raise
    sys.stderr.write(_without_banners(held.getvalue()))   # the build worked: what a user can act on is shown
    if sub == "validate" and not ckpt_path:
        if created is not None:
            created.remove()
        raise InputError("validate needs --ckpt_path CKPT (the weights to validate)")
    try:
        with _plain_warnings():
            if sub == "validate":
                cli.trainer.validate(cli.model, datamodule=cli.datamodule, ckpt_path=ckpt_path)
            else:
                cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=ckpt_path)
    except BaseException:
        if created is not None:
            created.remove()
        raise
    cli.subcommand = sub
    return cli


def training_main(cli_main, argv: Sequence[str] | None = None) -> int:
    """``cli_main(argv)`` as a command's entry point for :func:`sysid._cli.run_cli`.

    A missing file (the dataset's manifest, a physics file, a checkpoint) and a Lightning
    configuration error are user errors: they become an :class:`~sysid.InputError`, so the
    command prints one line and exits 2. ``ConfigError`` and ``InputError`` pass through to
    ``run_cli`` as they are.
    """
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        cli = cli_main(argv)
    except FileNotFoundError as exc:
        raise InputError(str(exc)) from None
    except MisconfigurationException as exc:
        raise InputError(f"trainer: {_flat(exc)}") from None
    # the command says where its checkpoints went (the library, e.g. the pipeline's stages, does not)
    cb = getattr(getattr(cli, "trainer", None), "checkpoint_callback", None)
    if getattr(cli, "subcommand", "fit") == "fit" and cb is not None and getattr(cb, "dirpath", None):
        best = getattr(cb, "best_model_path", "") or "none saved"
        sys.stderr.write(f"checkpoints in {cb.dirpath} (best: {best})\n")
    return 0
