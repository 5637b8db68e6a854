"""Bounded, fail-safe reading of user-supplied files.

Every file a command reads on a user's behalf (a parameter file, a manifest, a trial table, a
profile set, a checkpoint's JSON side files) goes through these functions, so that no input can
hang the tool, exhaust its memory or end in a traceback:

* only regular files are read: a FIFO would block forever, a device such as ``/dev/zero`` never
  ends; both are refused before they are opened for reading;
* the size is bounded *before* reading (``st_size``) and again while reading (at most
  ``max_bytes + 1`` bytes are read, in case the file grows), and a gzip stream is decompressed
  in chunks up to its own bound (a 1 kB "gzip bomb" cannot expand to gigabytes);
* text must be UTF-8; YAML is parsed with ``yaml.safe_load`` (no object construction) and may
  nest at most :data:`MAX_YAML_DEPTH` levels (a deeply nested document would otherwise end in a
  ``RecursionError``).

Each refusal is the caller's error type (a subclass of ``ValueError``) with one line that names
the file and the limit.
"""

from __future__ import annotations

import os
import stat
import zlib
from pathlib import Path
from typing import Any, Optional, Union

import yaml

from sysid._errors import InputError

__all__ = ["MAX_TEXT_BYTES", "MAX_TABLE_BYTES", "MAX_YAML_DEPTH", "read_bytes", "read_text", "gunzip_bounded",
           "load_yaml", "yaml_depth"]

MAX_TEXT_BYTES = 4 * 2**20      # a parameter, settings or profile-set file: 4 MiB
MAX_TABLE_BYTES = 256 * 2**20   # one trial table, compressed or not, after decompression: 256 MiB
MAX_YAML_DEPTH = 32             # nesting levels of a YAML document (the project's files use 3)

PathLike = Union[str, "os.PathLike[str]"]


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory")):
        if test(mode):
            return name
    return "not a regular file"


def _size(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"


def read_bytes(path: PathLike, what: str = "file", *, max_bytes: int = MAX_TEXT_BYTES,
               error: type[ValueError] = InputError) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Raises ``error`` (one line naming ``path``) when the file is missing or unreadable, is not a
    regular file (FIFO, device, socket, directory), or is larger than ``max_bytes``.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: {what} is {_kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise error(f"{p}: {what} is {_size(st.st_size)}, over the limit of {_size(max_bytes)}")
    try:
        # O_NONBLOCK: should the path be swapped for a FIFO after the check, open() still returns
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise error(f"{p}: {what} is not a regular file")
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise error(f"{p}: {what} is over the limit of {_size(max_bytes)}")
    return data


def gunzip_bounded(data: bytes, where: str, *, max_bytes: int = MAX_TABLE_BYTES,
                   error: type[ValueError] = InputError) -> bytes:
    """Decompress the gzip stream ``data``, refusing output beyond ``max_bytes`` (one line naming ``where``)."""
    if not data:
        raise error(f"{where}: not a valid gzip file (empty)")
    if data[:2] != b"\x1f\x8b":
        raise error(f"{where}: not a valid gzip file (no gzip header: it starts with {data[:2]!r})")
    out = []
    total = 0
    chunk = 1 << 20
    buf = data
    try:
        # one member after the other (concatenated gzip streams are valid gzip), iteratively: a
        # file of many tiny members must not recurse
        while True:
            d = zlib.decompressobj(16 + zlib.MAX_WBITS)
            while True:
                piece = d.decompress(buf, chunk)
                total += len(piece)
                if total > max_bytes:
                    raise error(f"{where}: gzip data expands beyond the limit of {_size(max_bytes)}")
                out.append(piece)
                buf = d.unconsumed_tail
                if d.eof:
                    break
                if not buf and not piece:
                    raise error(f"{where}: not a valid gzip file (the compressed stream ends early)")
            buf = d.unused_data
            if not buf.strip(b"\x00"):          # trailing zero padding is allowed, as gzip(1) does
                break
            if buf[:2] != b"\x1f\x8b":
                raise error(f"{where}: not a valid gzip file (trailing garbage after a gzip member)")
    except zlib.error as exc:
        raise error(f"{where}: not a valid gzip file ({exc})") from None
    return b"".join(out)


def read_text(path: PathLike, what: str = "file", *, max_bytes: int = MAX_TEXT_BYTES,
              error: type[ValueError] = InputError) -> str:
    """The UTF-8 text of ``path`` (a leading BOM dropped), bounded as :func:`read_bytes`."""
    data = read_bytes(path, what, max_bytes=max_bytes, error=error)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(f"{path}: {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line})") from None


def yaml_depth(obj: Any, limit: int) -> int:
    """Nesting depth of a parsed YAML document, counted up to ``limit + 1`` (iteratively)."""
    depth = 0
    stack = [(obj, 1)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, (dict, list)):
            depth = max(depth, d)
            if depth > limit:
                return depth
            items = node.values() if isinstance(node, dict) else node
            stack.extend((v, d + 1) for v in items)
    return depth


def load_yaml(path: PathLike, what: str = "file", *, max_bytes: int = MAX_TEXT_BYTES,
              max_depth: int = MAX_YAML_DEPTH, error: type[ValueError] = InputError,
              text: Optional[str] = None) -> Any:
    """Parse the YAML file ``path`` safely: bounded size, UTF-8, at most ``max_depth`` nesting levels.

    ``text`` (optional) is the already-read content. Errors are one line naming ``path`` and, for
    a syntax error, its line.
    """
    if text is None:
        text = read_text(path, what, max_bytes=max_bytes, error=error)
    # bound the nesting before parsing: the parser itself recurses on nested flow collections
    if text.count("[") + text.count("{") > max_depth and _flow_depth(text) > max_depth:
        raise error(f"{path}: {what} nests deeper than {max_depth} levels")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        raise error(f"{path}: invalid YAML{where}" + (f" ({problem})" if problem else "")) from None
    except RecursionError:
        raise error(f"{path}: {what} nests deeper than {max_depth} levels") from None
    if yaml_depth(data, max_depth) > max_depth:
        raise error(f"{path}: {what} nests deeper than {max_depth} levels")
    return data


def _flow_depth(text: str) -> int:
    """Largest bracket nesting of YAML flow collections in ``text`` (quoted text and comments ignored)."""
    depth = best = 0
    quote = None
    comment = False
    for ch in text:
        if comment:
            comment = ch != "\n"
            continue
        if quote:
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch == "#":
            comment = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth = max(depth - 1, 0)
    return best
