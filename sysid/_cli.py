"""Shared plumbing of the project's command-line tools.

Every CLI of the project follows one contract for bad input: exit status 2 and exactly
one line on stderr naming the problem (``error: --poly: t_d must be > 0, got -1``), no
traceback and no partial output files. This module provides the pieces:

* :class:`ArgumentParser`: an :class:`argparse.ArgumentParser` whose ``error()`` prints one
  line and exits 2, and which reads numeric-looking tokens such as ``-1e-3`` or ``-3,3``
  as values rather than as unknown options;
* :func:`run_cli`: runs ``main(argv)`` and turns the project's user errors
  (:class:`~sysid.ConfigError`, :class:`~sysid.InputError`, :class:`~sysid.SimulationError`)
  and argparse errors into that one line and exit status 2;
* :class:`AtomicOutputs`: stages output files as temporary files in their target folders and
  moves them into place together (``os.replace``) only once all of them were written; it
  writes only to new paths or regular files, never over one of the command's inputs
  (:func:`check_output_path`);
* small parsers that name the option in their error: numbers (:func:`parse_float`), counts
  (:func:`parse_count`), ranges (:func:`parse_range`), target grids (:func:`parse_target_grid`),
  ``--set`` overrides (:func:`parse_overrides`) and output folders (:func:`check_out_dir`).

Example
-------
>>> def main(argv=None):                                  # doctest: +SKIP
...     args = ArgumentParser(prog="python -m sysid.tool").parse_args(argv)
...     ...
>>> if __name__ == "__main__":                            # doctest: +SKIP
...     run_cli(main)
"""

from __future__ import annotations

import argparse
import math
import os
import re
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, NoReturn, Optional, Sequence, Union

import numpy as np

from sysid._errors import ConfigError, InputError, SimulationError, finite_float

__all__ = ["ArgumentParser", "run_cli", "one_line", "parse_float", "parse_count", "parse_range", "parse_target_grid",
           "parse_overrides", "check_out_dir", "check_output_path", "check_output_files", "AtomicOutputs", "json_ready",
           "USAGE_ERROR"]

USAGE_ERROR = 2  # exit status of every bad-input failure

# A token that starts with '-' but is a value: a number (-1, -.5, -1e-3, -inf, -nan) or a
# comma-separated list that starts with one (-3,3,...). No option of ours starts like this.
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def one_line(message: object) -> str:
    """``message`` as a single line (newlines and the whitespace around them become one space)."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(message)).strip()


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser for the project's contract: errors are one line and exit status 2.

    ``--help`` and ``--version`` behave as usual (exit 0). Tokens that look like negative
    numbers, or lists of numbers, are taken as option values (``--poly -1 2``,
    ``--knots -3,3``), so that the value checks can name the problem.
    """

    def error(self, message: str) -> NoReturn:  # noqa: D102 - argparse hook
        self.exit(USAGE_ERROR, f"error: {one_line(message)}\n")

    def _parse_optional(self, arg_string):  # argparse hook: is this token an option?
        if _NEGATIVE_VALUE.match(arg_string):
            return None
        return super()._parse_optional(arg_string)


def run_cli(main: Callable[[Optional[Sequence[str]]], Optional[int]], argv: Optional[Sequence[str]] = None) -> NoReturn:
    """Run ``main(argv)`` and exit with its status, reporting user errors on one line.

    Parameters
    ----------
    main
        The tool's entry point; returns an exit status (``None`` means 0).
    argv
        Arguments without the program name (default: ``sys.argv[1:]``).

    Notes
    -----
    :class:`~sysid.ConfigError`, :class:`~sysid.InputError`, :class:`~sysid.SimulationError`,
    :class:`argparse.ArgumentError` and :class:`argparse.ArgumentTypeError` become
    ``error: <message>`` on stderr and exit status 2. Any other exception is a bug and keeps
    its traceback.
    """
    try:
        status = main(argv)
    except (ConfigError, InputError, SimulationError, argparse.ArgumentError, argparse.ArgumentTypeError) as exc:
        sys.stderr.write(f"error: {one_line(exc)}\n")
        sys.stderr.flush()
        sys.exit(USAGE_ERROR)
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        sys.exit(130)
    sys.exit(int(status or 0))


def parse_float(text: str, what: str) -> float:
    """``text`` as a finite float, or :class:`~sysid.InputError` naming ``what``.

    >>> parse_float("1e-3", "--poly: t_d")
    0.001
    """
    return finite_float(text, what, InputError)


def parse_target_grid(items: Sequence[str], max_targets: int = 10_000,
                      max_count: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """``--grid W_LO W_HI NW T_LO T_HI NT`` as its axes ``(W (NW,) [rad/s], T (NT,) [s])``.

    One-line :class:`~sysid.InputError` naming the field: non-numbers, ``W_LO <= 0`` or
    ``T_LO <= 0``, reversed ranges, equal ends with a count above 1, counts outside
    ``[1, max_count]``, more than ``max_targets`` targets. A count of 1 takes the low end.
    """
    w_lo, w_hi = parse_float(items[0], "--grid: W_LO"), parse_float(items[1], "--grid: W_HI")
    t_lo, t_hi = parse_float(items[3], "--grid: T_LO"), parse_float(items[4], "--grid: T_HI")
    counts = []
    for name, text in (("NW", items[2]), ("NT", items[5])):
        try:
            n = int(text)
        except (TypeError, ValueError):
            raise InputError(f"--grid: {name} must be an integer, got {text!r}") from None
        if not 1 <= n <= max_count:
            raise InputError(f"--grid: {name} must be between 1 and {max_count}, got {text}")
        counts.append(n)
    nw, nt = counts
    if w_lo <= 0:
        raise InputError(f"--grid: W_LO must be > 0 rad/s, got {items[0]}")
    if t_lo <= 0:
        raise InputError(f"--grid: T_LO must be > 0 s, got {items[3]}")
    if w_hi < w_lo:
        raise InputError(f"--grid: W_HI must be >= W_LO, got {items[0]} {items[1]}")
    if t_hi < t_lo:
        raise InputError(f"--grid: T_HI must be >= T_LO, got {items[3]} {items[4]}")
    if nw > 1 and w_hi == w_lo:
        raise InputError("--grid: W_LO == W_HI needs NW = 1")
    if nt > 1 and t_hi == t_lo:
        raise InputError("--grid: T_LO == T_HI needs NT = 1")
    if nw * nt > max_targets:
        raise InputError(f"--grid: NW * NT must be at most {max_targets}, got {nw * nt}")
    # the axes of sysid.control.targets.TargetGrid (np.linspace gives [lo] for a count of 1)
    return np.linspace(w_lo, w_hi, nw), np.linspace(t_lo, t_hi, nt)


def parse_count(text: str, what: str, *, lo: int = 1, hi: int = 100_000) -> int:
    """``text`` as an integer in ``[lo, hi]``, or :class:`~sysid.InputError` naming ``what``.

    >>> parse_count("4", "--grid: NT")
    4
    """
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an integer, got {text!r}") from None
    if not lo <= value <= hi:
        raise InputError(f"{what} must be between {lo} and {hi}, got {text}")
    return value


def parse_range(pair: Optional[Sequence[str]], default: tuple[float, float], what: str, *,
                positive: bool = True) -> tuple[float, float]:
    """``(LO, HI)`` from two tokens (``default`` when ``pair`` is None).

    Both finite, ``LO <= HI`` and (``positive``) ``LO > 0``; otherwise :class:`~sysid.InputError`
    naming ``what``.
    """
    if pair is None:
        return default
    lo = parse_float(pair[0], f"{what}: LO")
    hi = parse_float(pair[1], f"{what}: HI")
    if positive and lo <= 0:
        raise InputError(f"{what}: LO must be > 0, got {pair[0]}")
    if hi < lo:
        raise InputError(f"{what}: HI must be >= LO, got {pair[0]} {pair[1]}")
    return lo, hi


def check_out_dir(text: str, opt: str = "--out") -> Path:
    """The output folder ``text``: non-empty and not an existing file (:class:`~sysid.InputError` naming ``opt``)."""
    if not text.strip():
        raise InputError(f"{opt}: empty path")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise InputError(f"{opt}: {text!r} exists and is not a folder")
    return p


PathLike = Union[str, "os.PathLike[str]"]


class AtomicOutputs:
    """Write several output files all-or-nothing.

    ``stage(path, write)`` calls ``write(tmp_path)`` on a temporary file in ``path``'s folder
    (created if missing); :meth:`commit` then moves every staged file into place with
    :func:`os.replace`. If a ``write`` fails, or the block is left by an exception, the
    temporary files are removed and no target is touched. Use as a context manager::

        with AtomicOutputs() as out:
            out.stage("out/a.csv", lambda tmp: tmp.write_text(text))
            out.stage("out/a.png", lambda tmp: fig.savefig(tmp, format="png"))
        # both files now exist, or neither changed

    ``OSError`` while writing becomes :class:`~sysid.InputError` naming the target.

    A target is either a new path or an existing regular file: :meth:`stage` refuses (and
    :meth:`commit` checks again, before moving anything) a target that exists as a directory,
    FIFO, device node, socket or symbolic link (:func:`check_output_path`); the replacement would
    otherwise turn it into a regular file, or a link into a file where the link was. ``inputs``
    (``{what: path}``, e.g. ``{"--config": "configs/catapult.yaml"}``) are the files the command
    read; a target that is one of them (the same path, or the same file through another name) is
    refused too.

    Parameters
    ----------
    inputs : mapping of str to path, optional
        The command's input files, named as its messages name them.
    """

    def __init__(self, inputs: Optional["dict[str, Optional[PathLike]]"] = None) -> None:
        self._staged: list[tuple[Path, Path]] = []
        self._whats: list[str] = []
        self._inputs = {k: v for k, v in (inputs or {}).items() if v is not None}

    def stage(self, path: PathLike, write: Callable[[Path], object], what: str = "output") -> None:
        """Write ``path``'s new content to a temporary file next to it (see the class notes)."""
        target = Path(path)
        check_output_path(target, what, self._inputs)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            os.close(fd)
        except OSError as exc:
            raise InputError(f"{what}: cannot write {str(target)!r} ({exc.strerror or exc})") from None
        tmp = Path(tmp_name)
        self._staged.append((tmp, target))
        self._whats.append(what)
        try:
            write(tmp)
        except OSError as exc:
            self.discard()
            raise InputError(f"{what}: cannot write {str(target)!r} ({exc.strerror or exc})") from None
        except BaseException:
            self.discard()
            raise

    def commit(self) -> list[Path]:
        """Move every staged file into place; returns the targets."""
        done = []
        try:
            for (_, target), what in zip(self._staged, self._whats):
                check_output_path(target, what, self._inputs)
        except InputError:
            self.discard()
            raise
        try:
            for tmp, target in self._staged:
                os.chmod(tmp, 0o666 & ~_umask())
                os.replace(tmp, target)
                done.append(target)
        except OSError as exc:
            self.discard()
            raise InputError(f"output: cannot write {str(target)!r} ({exc.strerror or exc})") from None
        self._staged = []
        self._whats = []
        return done

    def discard(self) -> None:
        """Remove the staged temporary files (targets are left as they were)."""
        for tmp, _ in self._staged:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        self._staged = []
        self._whats = []

    def __enter__(self) -> "AtomicOutputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def _file_kind(mode: int) -> Optional[str]:
    """What a non-regular file of ``st_mode`` ``mode`` is, in words (None for a regular file)."""
    for test, kind in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return None if stat.S_ISREG(mode) else "not a regular file"


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name one file: the same resolved path, or (both existing) the same device and inode."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def check_output_path(path: PathLike, what: str = "output",
                      inputs: Optional["dict[str, Optional[PathLike]]"] = None) -> Path:
    """Refuse an output file path that must not be replaced; returns it as a :class:`~pathlib.Path`.

    Parameters
    ----------
    path
        Where a command will write a file (atomically, :class:`AtomicOutputs`).
    what
        How the message names it (the option, ``--trajectory``).
    inputs
        ``{name: path}`` of the files the command reads (None entries are ignored).

    Raises
    ------
    InputError
        One line naming ``what`` and the path: the path exists and is not a regular file
        (``--trajectory: 'p' exists and is a FIFO; write to a regular file or a new path``; a
        symbolic link is refused as well, it is never followed nor replaced), or it is one of
        the ``inputs`` (``--trajectory: 'c.yaml' is the --config input; choose another path``).

    Notes
    -----
    Only :func:`os.lstat` is used: a FIFO or device is never opened.
    """
    p = Path(path)
    try:
        mode = os.lstat(p).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise InputError(f"{what}: cannot write {str(p)!r} ({exc.strerror or exc})") from None
    if mode is not None:
        kind = _file_kind(mode)
        if kind is not None:
            raise InputError(f"{what}: {str(p)!r} exists and is {kind}; write to a regular file or a new path")
    for name, src in (inputs or {}).items():
        if src is not None and _same_file(p, Path(src)):
            raise InputError(f"{what}: {str(p)!r} is the {name} input; choose another path")
    return p


def check_output_files(out_dir: PathLike, names: Sequence[str], what: str = "--out",
                       inputs: Optional["dict[str, Optional[PathLike]]"] = None) -> None:
    """:func:`check_output_path` for each file ``names`` a command will write into ``out_dir``.

    Called before the work starts, so that a symbolic link, FIFO or device among the outputs, or an
    output that is one of the ``inputs`` (``--config out/params.yaml --out out``), is refused at
    once rather than after minutes of computing.
    """
    for n in names:
        check_output_path(Path(out_dir) / n, what, inputs)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as ``{dotted_name: value}`` (numbers, or a string for friction.law)."""
    from sysid.model.params import CatapultParams  # local import: params is heavier than this module

    names = set(CatapultParams.names())
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep:
            raise InputError(f"--set: expected KEY=VALUE, got {item!r}")
        if key not in names:
            raise InputError(f"--set: unknown parameter {key!r} (expected a dotted name such as 'actuator.mass')")
        out[key] = text.strip() if key == "friction.law" else parse_float(text.strip(), f"--set: '{key}'")
    return out


def json_ready(obj):
    """JSON-ready copy: NaN/inf become None, numpy scalars plain Python."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def check_run_folder(out: PathLike, dataset: Optional[PathLike] = None, *, force: bool = False, tool: str = "tool",
                     out_name: str = "--out", force_name: str = "--force") -> None:
    """Refuse a run folder inside ``dataset``, or one that exists and is not empty unless ``force``.

    ``out_name`` and ``force_name`` word the one-line :class:`~sysid.InputError` (a command's
    flags, or a library function's parameters).
    """
    out = Path(out)
    if dataset is not None:
        d = Path(dataset).resolve()
        if out.resolve() == d or d in out.resolve().parents:
            raise InputError(f"{out_name}: {out} is inside the dataset folder; the {tool} never writes into the dataset")
    if out.exists() and not force and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out_name}: {out} exists; choose a new folder or pass {force_name}")


class flag_names:
    """Context manager: a library error that starts with a parameter's name gets the command's flag instead.

    Library functions name their parameters in errors (``fit: parameter 'x' does not exist``);
    inside ``with flag_names({"fit": "--fit"}):`` a :class:`~sysid.ConfigError` or
    :class:`~sysid.InputError` whose message starts with ``fit:`` or ``fit `` is re-raised as
    ``--fit: parameter 'x' does not exist`` (same type, same traceback).
    """

    def __init__(self, flags: "dict[str, str]"):
        self.flags = dict(flags)

    def __enter__(self) -> "flag_names":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is None or not isinstance(exc, (ConfigError, InputError)) or not exc.args:
            return False
        msg = str(exc.args[0])
        for name, flag in self.flags.items():
            if msg.startswith(name) and msg[len(name):len(name) + 1] in (":", " ", ""):
                exc.args = (flag + msg[len(name):],) + tuple(exc.args[1:])
                break
        return False
