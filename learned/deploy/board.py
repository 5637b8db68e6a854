"""Talking to the profile player on the board: its serial protocol, seen from the host.

The firmware (``firmware/catapult_player``, protocol in ``firmware/README.md``) answers one
command per line at 115200 baud:

* ``?`` -> ``profiles v=<format> n=<count> k=<knots> hash=<model hash> crc=<ok|bad> table=<crc16>
  key=<launch|landing>`` (:class:`BoardInfo`; ``table`` is the CRC-16 the board computed over the
  table it holds, ``key`` what the table's targets were chosen by);
* ``p <index>`` -> ``play <index>``, the profile (``(K - 1) * knot_dt``, 0.2 s), ``done <index>``;
* ``n <omega_crad_s> <t_10us>`` -> plays the profile whose launch target is nearest in those
  integer units (0.01 rad/s and 10 us), replying as ``p``;
* ``L <range_mm> <t_10us>`` (a landing-keyed table) -> plays the profile whose landing target is
  nearest (mm and 10 us, 1 cm weighing as 1 ms), replying as ``p``;
* anything else -> ``err <reason>``.

:class:`Board` wraps any object with pyserial's ``write``/``readline``/``reset_input_buffer``
interface (a :class:`serial.Serial`, or a fake in tests). :class:`ExportedTable` is what
``learned.export`` wrote (``profiles.h`` is what the board was built with; ``profiles.json`` adds
each profile's target and predicted launch). :meth:`Board.check` refuses to play unless the
board holds that very table: same format, profile and knot counts, model hash and CRC, and a CRC
the board itself found intact.

Every failure is a :class:`BoardError` (an :class:`~sysid.InputError`) with one line that names the
port or the file: no reply within the timeout, an ``err`` reply, a reply that is not the
protocol's, a table mismatch.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Protocol, Union

from sysid._errors import InputError
from sysid._io import read_text

from learned.deploy import table_format
from learned.deploy.firmware_model import nearest_index, nearest_landing_index
from learned.deploy.table_format import ProfileTable

__all__ = ["BoardError", "BoardInfo", "ExportedTable", "Board", "PlayAck", "target_units", "landing_units", "BAUD"]

BAUD = 115200
_INFO = re.compile(r"^profiles v=(\d+) n=(\d+) k=(\d+) hash=([0-9a-fA-F]{1,64}) crc=(ok|bad)(?: table=([0-9a-fA-F]{4}))?"
                   r"(?: key=(launch|landing))?$")
MAX_LINE = 256  # bytes: the longest reply is ~80


class BoardError(InputError):
    """The board did not answer as the protocol says, or holds another table (one line)."""


class SerialLike(Protocol):  # pragma: no cover - typing only
    def write(self, data: bytes) -> Optional[int]: ...
    def readline(self, size: int = -1) -> bytes: ...
    def reset_input_buffer(self) -> None: ...


@dataclass(frozen=True)
class BoardInfo:
    """The reply to ``?``: what the board holds.

    ``table_crc`` is the CRC-16 the board computed over its table (``None`` from firmware that
    does not report it); ``crc_ok`` whether it equals the CRC built into the firmware; ``key``
    ``"launch"`` or ``"landing"`` (``None`` from firmware that does not report it: launch).
    """

    format_version: int
    n_profiles: int
    n_knots: int
    model_hash: str
    crc_ok: bool
    table_crc: Optional[int]
    key: Optional[str] = None

    @classmethod
    def parse(cls, line: str, where: str = "board") -> "BoardInfo":
        m = _INFO.match(line.strip())
        if not m:
            raise BoardError(f"{where}: not a reply to '?': {line.strip()[:80]!r}")
        crc = m.group(6)
        return cls(int(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4).lower(), m.group(5) == "ok",
                   int(crc, 16) if crc else None, m.group(7))


@dataclass(frozen=True)
class PlayAck:
    """What the board acknowledged for one play command: the index it played and the replies."""

    index: int
    lines: tuple[str, ...]
    seconds: float


def target_units(omega_rad_s: float, t_launch_s: float) -> tuple[int, int]:
    """A target in the firmware's integer units: ``(omega [0.01 rad/s], t [10 us])``, range-checked."""
    for v, name in ((omega_rad_s, "omega"), (t_launch_s, "t_launch")):
        if not math.isfinite(v):
            raise InputError(f"target {name} must be finite, got {v!r}")
    w, t = int(round(omega_rad_s * 100)), int(round(t_launch_s * 1e5))
    if not -32768 <= w <= 32767:
        raise InputError(f"target omega {omega_rad_s} rad/s is outside the firmware's range (+-327.67 rad/s)")
    if not 0 <= t <= 65535:
        raise InputError(f"target t_launch {t_launch_s} s is outside the firmware's range (0-0.65535 s)")
    return w, t


def landing_units(range_m: float, t_arrival_s: float) -> tuple[int, int]:
    """A landing target in the firmware's integer units: ``(range [mm], t_arrival [10 us])``, range-checked."""
    for v, name in ((range_m, "range"), (t_arrival_s, "t_arrival")):
        if not math.isfinite(v):
            raise InputError(f"landing target {name} must be finite, got {v!r}")
    r, t = int(round(range_m * 1e3)), int(round(t_arrival_s * 1e5))
    if not 0 <= r <= 65535:
        raise InputError(f"landing target range {range_m} m is outside the firmware's range (0-65.535 m)")
    if not 0 <= t <= 999_999:
        raise InputError(f"landing target t_arrival {t_arrival_s} s is outside the firmware's range (0-9.99999 s)")
    return r, t


@dataclass(frozen=True)
class ExportedTable:
    """A table as ``learned.export`` wrote it: ``profiles.h`` (what the board is built with) and,
    when present, ``profiles.json`` (targets and predicted launches per profile)."""

    folder: Path
    table: ProfileTable
    crc16: int
    profiles: tuple[dict[str, Any], ...]

    @classmethod
    def load(cls, folder: Union[str, Path]) -> "ExportedTable":
        """Read ``folder/profiles.h`` (CRC checked) and ``folder/profiles.json`` if present (must agree)."""
        folder = Path(folder)
        header = folder / "profiles.h"
        if not folder.is_dir():
            raise InputError(f"--table {folder}: not a folder (expected an export folder with profiles.h)")
        try:
            table = table_format.parse_header(read_text(header, "profiles.h"))
        except InputError as exc:
            msg = str(exc)
            raise InputError(msg if msg.startswith(str(header)) else f"{header}: {msg}") from None
        crc = table_format.table_crc16(table)
        profiles: tuple[dict[str, Any], ...] = ()
        doc_path = folder / "profiles.json"
        if doc_path.exists():
            try:
                doc = json.loads(read_text(doc_path, "profiles.json"))
            except json.JSONDecodeError as exc:
                raise InputError(f"{doc_path}: invalid JSON at line {exc.lineno}") from None
            if not isinstance(doc, dict) or not isinstance(doc.get("profiles"), list):
                raise InputError(f"{doc_path}: expected an export document with a 'profiles' list")
            if doc.get("crc16") != crc or doc.get("model_hash") != table.model_hash:
                raise InputError(f"{doc_path}: crc16/model_hash disagree with profiles.h in the same folder "
                                 "(files from two exports?)")
            if len(doc["profiles"]) != table.n_profiles:
                raise InputError(f"{doc_path}: {len(doc['profiles'])} profiles, profiles.h has {table.n_profiles}")
            profiles = tuple(doc["profiles"])
        return cls(folder, table, crc, profiles)

    def describe(self, index: int) -> str:
        """One line about profile ``index``: its target (and landing target) and the predicted launch."""
        line = self._describe_launch(index)
        if self.table.key != "landing":
            return line
        p = self.profiles[index] if self.profiles else {}
        land = (f"landing target {self.table.target_range_m[index]:.3f} m at "
                f"{self.table.target_t_arrival_s[index]:.4f} s")
        pl = p.get("predicted_landing")
        if pl:
            land += f", predicted {pl['range_m']:.3f} m at {pl['t_arrival_s']:.4f} s"
        return f"{line}; {land}"

    def _describe_launch(self, index: int) -> str:
        if not self.profiles:
            return (f"profile {index}: target {self.table.target_omega_rad_s[index]:.2f} rad/s at "
                    f"{self.table.target_t_launch_s[index] * 1e3:.1f} ms")
        p = self.profiles[index]
        pred = p.get("predicted", {})
        return (f"profile {index}: target {p['target_omega_rad_s']:.2f} rad/s at {p['target_t_launch_s'] * 1e3:.1f} ms, "
                f"predicted {pred.get('omega_launch_rad_s', float('nan')):.2f} rad/s at "
                f"{pred.get('t_launch_s', float('nan')) * 1e3:.1f} ms")


class Board:
    """A profile player on a serial line.

    Parameters
    ----------
    port
        An open serial port (pyserial's interface); its read timeout bounds each line.
    name
        The port's name, for messages.
    timeout
        Seconds to wait for a reply line (the playback's own duration is added for ``done``).
    """

    def __init__(self, port: SerialLike, name: str = "board", timeout: float = 2.0):
        self.port, self.name, self.timeout = port, name, float(timeout)

    @classmethod
    def open(cls, name: str, *, baud: int = BAUD, timeout: float = 2.0, boot_s: float = 2.0) -> "Board":
        """Open the serial port ``name`` (8N1) and wait ``boot_s`` for the board's reset and banner.

        Opening an Uno's port resets it (DTR); its bootloader then waits about 1.5 s before the
        player starts and prints its banner, which is discarded.
        """
        import serial  # pyserial: only the player needs it

        try:
            ser = serial.Serial(name, baudrate=baud, timeout=min(0.1, timeout), write_timeout=timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BoardError(f"--port {name}: cannot open ({_first_line(exc)})") from None
        board = cls(ser, name, timeout)
        board._settle(boot_s)
        return board

    def close(self) -> None:
        close = getattr(self.port, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> "Board":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- protocol --------------------------------------------------------------------
    def _settle(self, boot_s: float) -> None:
        """Read and drop whatever arrives for ``boot_s`` (the banner), then clear the input."""
        end = time.monotonic() + boot_s
        while time.monotonic() < end:
            self.port.readline(MAX_LINE)
        self.port.reset_input_buffer()

    def _send(self, line: str) -> None:
        """Send one command line; what arrived before it (a boot banner, a stale reply) is dropped."""
        try:
            self.port.reset_input_buffer()
            self.port.write((line + "\n").encode("ascii"))
            flush = getattr(self.port, "flush", None)
            if flush is not None:
                flush()
        except Exception as exc:  # serial.SerialTimeoutException, OSError
            raise BoardError(f"{self.name}: cannot send {line!r} ({_first_line(exc)})") from None

    def _line(self, timeout: float, waiting_for: str, nominal: Optional[float] = None) -> str:
        """One reply line within ``timeout`` s (``nominal``: the wait to name in the error, if longer)."""
        end = time.monotonic() + timeout
        buf = b""
        while True:
            try:
                chunk = self.port.readline(MAX_LINE - len(buf))
            except Exception as exc:  # serial.SerialException, OSError
                raise BoardError(f"{self.name}: read failed ({_first_line(exc)})") from None
            buf += chunk
            if buf.endswith(b"\n"):
                break
            if len(buf) >= MAX_LINE:
                raise BoardError(f"{self.name}: reply longer than {MAX_LINE} bytes (not the player's protocol?)")
            if time.monotonic() >= end:
                raise BoardError(f"{self.name}: no reply within {nominal or timeout:g} s while waiting for {waiting_for} "
                                 "(wrong port, board not running the player, or wrong baud rate?)")
        try:
            text = buf.decode("ascii").strip()
        except UnicodeDecodeError:
            raise BoardError(f"{self.name}: reply is not ASCII (wrong baud rate?): {buf[:40]!r}") from None
        if text.startswith("err "):
            raise BoardError(f"{self.name}: board refused: {text[4:]}")
        return text

    def _reply(self, timeout: float, waiting_for: str, nominal: Optional[float] = None) -> str:
        """The next non-empty line."""
        end = time.monotonic() + timeout
        while True:
            text = self._line(max(end - time.monotonic(), 0.01), waiting_for, nominal or timeout)
            if text:
                return text

    def info(self) -> BoardInfo:
        """Ask ``?``: what the board holds."""
        self._send("?")
        # a line cut by the input reset (the tail of a banner still arriving) is skipped
        end = time.monotonic() + self.timeout
        other = None
        while True:
            try:
                text = self._reply(max(end - time.monotonic(), 0.01), "the reply to '?'", self.timeout)
            except BoardError:
                if other is None:
                    raise
                break
            if _INFO.match(text):
                return BoardInfo.parse(text, self.name)
            other = text
        return BoardInfo.parse(other, self.name)

    def check(self, exported: ExportedTable) -> BoardInfo:
        """The board's :class:`BoardInfo`, if it holds ``exported``'s table; else :class:`BoardError`."""
        info = self.info()
        t = exported.table
        where = f"{self.name}: the board's table is not {exported.folder / 'profiles.h'}"
        if not info.crc_ok:
            raise BoardError(f"{self.name}: the board reports its table corrupt (crc=bad); rebuild and flash the firmware")
        if info.model_hash != t.model_hash.lower():
            raise BoardError(f"{where} (model hash {info.model_hash}, expected {t.model_hash})")
        if (info.n_profiles, info.n_knots, info.format_version) != (t.n_profiles, t.n_knots, t.format_version):
            raise BoardError(f"{where} ({info.n_profiles} x {info.n_knots} format {info.format_version}, expected "
                             f"{t.n_profiles} x {t.n_knots} format {t.format_version})")
        if info.table_crc is None:
            raise BoardError(f"{self.name}: the firmware does not report its table's CRC; rebuild it from this project")
        if info.table_crc != exported.crc16:
            raise BoardError(f"{where} (table CRC {info.table_crc:04x}, expected {exported.crc16:04x})")
        if (info.key or "launch") != t.key:
            raise BoardError(f"{where} (keyed by {info.key or 'launch'} targets, expected {t.key})")
        return info

    def _play(self, command: str, play_s: float, expect: Optional[int] = None) -> PlayAck:
        t0 = time.monotonic()
        self._send(command)
        first = self._reply(self.timeout, f"the reply to {command!r}")
        m = re.fullmatch(r"play (\d+)", first)
        if not m:
            raise BoardError(f"{self.name}: unexpected reply to {command!r}: {first[:80]!r}")
        index = int(m.group(1))
        if expect is not None and index != expect:
            raise BoardError(f"{self.name}: unexpected reply to {command!r}: {first!r} (another profile)")
        done = self._reply(self.timeout + play_s, f"'done {index}'")
        if done != f"done {index}":
            raise BoardError(f"{self.name}: unexpected reply after 'play {index}': {done[:80]!r}")
        return PlayAck(index, (first, done), time.monotonic() - t0)

    def play(self, index: int, play_s: float = 0.2) -> PlayAck:
        """Play profile ``index``; returns once the board says ``done``."""
        return self._play(f"p {int(index)}", play_s, int(index))

    def play_nearest(self, omega_rad_s: float, t_launch_s: float, play_s: float = 0.2) -> PlayAck:
        """Play the profile whose target is nearest to ``(omega, t_launch)`` (the board chooses)."""
        w, t = target_units(omega_rad_s, t_launch_s)
        return self._play(f"n {w} {t}", play_s)


    def play_landing(self, range_m: float, t_arrival_s: float, play_s: float = 0.2) -> PlayAck:
        """Play the profile whose landing target is nearest to ``(range, t_arrival)`` (the board chooses)."""
        r, t = landing_units(range_m, t_arrival_s)
        return self._play(f"L {r} {t}", play_s)


def expected_landing_index(exported: ExportedTable, range_m: float, t_arrival_s: float) -> int:
    """The profile the firmware's ``L`` command picks for that landing target (its own integer metric)."""
    return nearest_landing_index(exported.table, *landing_units(range_m, t_arrival_s))


def expected_index(exported: ExportedTable, omega_rad_s: float, t_launch_s: float) -> int:
    """The profile the firmware's ``n`` command picks for that target (its own integer metric)."""
    return nearest_index(exported.table, *target_units(omega_rad_s, t_launch_s))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
