"""learned.play against the real firmware: simavr runs the built ELF with UART0 on a pseudo-terminal.

The chain under test is the user's: `learned.export` writes a table, the firmware is built with
its `profiles.h`, `firmware/build/uart_pty` runs that ELF in libsimavr (paced to real time) with
the UART bridged to a pty, and `python -m learned.play` talks to it like to a board on a serial
port. Checked: the board's table is recognised (model hash, counts, the CRC the firmware computed
over its own flash), every duty the firmware then drives equals the bit-exact host model of the
played profile, the nearest-target command plays the profile the host predicts, and a wrong
table, a wrong port, a silent port and a refused command each end in one error line, exit 2.
The protocol client is also checked against a scripted fake port (no toolchain needed).
Without the AVR toolchain the simavr tests are skipped (with a message), except under CI=true.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from sysid._cli import run_cli

from learned.deploy import board as bd
from learned.deploy.firmware_model import play
from learned.play import main as play_main

from test_firmware import FIRMWARE, PACKAGES, _toolchain_missing
GRID = ["--grid", "85", "95", "2", "0.08", "0.15", "2"]


def _cli(argv, capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        run_cli(play_main, argv)
    out = capsys.readouterr()
    return info.value.code, out.out, out.err


def _error(code, err) -> str:
    assert code == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Two small tables from `learned.export` (4 targets each; the second from other tolerances)."""
    from learned.export import main as export_main

    base = tmp_path_factory.mktemp("play")
    for name, extra in (("a", []), ("b", ["--tol-omega", "1.4"])):
        with pytest.raises(SystemExit) as e:
            run_cli(export_main, ["--shoot-grid", *GRID, "--no-progress", "--out", str(base / name), *extra])
        assert e.value.code == 0
    return base


@pytest.fixture(scope="module")
def firmware(exported, tmp_path_factory):
    missing = _toolchain_missing()
    if missing and os.environ.get("CI") == "true":
        pytest.fail(f"CI=true but the AVR toolchain is incomplete ({missing}); .ci/run must install {PACKAGES}")
    if missing:
        pytest.skip(f"AVR toolchain not found ({missing}); install the Debian packages: apt-get install {PACKAGES}")
    base = tmp_path_factory.mktemp("fw")
    core = FIRMWARE / "build" / "core"  # the plain build's core: reused across runs
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={base / 'a'}", f"CORE_BUILD={core}",
                          f"PROFILES={exported / 'a' / 'profiles.h'}", "all", "pty"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return base / "a" / "catapult_player.elf", base / "a" / "uart_pty"


class Sim:
    """uart_pty running an ELF: the pty's path and the trace of OCR1A writes."""

    def __init__(self, elf: Path, bridge: Path, trace: Path, max_s: float = 30.0):
        self.trace = trace
        self.proc = subprocess.Popen([str(bridge), str(elf), str(max_s), str(trace)], stdout=subprocess.PIPE,
                                     text=True)
        self.port = None
        for line in self.proc.stdout:
            if line.startswith("pty "):
                self.port = line.split()[1]
                break
        assert self.port, "uart_pty printed no pty line"
        time.sleep(0.2)  # the boot banner has gone out (a real board: --boot-wait)

    def writes(self) -> np.ndarray:
        time.sleep(0.05)  # the bridge flushes its trace every simulated millisecond
        rows = [[int(v) for v in line.split(",")] for line in self.trace.read_text().splitlines() if line]
        return np.array(rows, dtype=np.int64).reshape(-1, 3)

    def close(self):
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture
def sim(firmware, tmp_path):
    s = Sim(*firmware, tmp_path / "trace.csv")
    yield s
    s.close()


def _played(writes: np.ndarray, n_ticks: int) -> np.ndarray:
    """Signed duties of the last playback in the trace (writes ~320 cycles apart)."""
    signed = np.where(writes[:, 2] == 1, -writes[:, 1], writes[:, 1])
    gaps = np.diff(writes[:, 0])
    # a playback is a run of consecutive writes 320 +- 16 cycles apart
    starts = np.flatnonzero(np.r_[True, np.abs(gaps - 320) > 16])
    runs = [signed[s:e] for s, e in zip(starts, np.r_[starts[1:], len(signed)]) if e - s >= n_ticks - 1]
    assert runs, "no playback in the trace"
    return runs[-1]


def test_plays_a_profile_bit_exact_on_the_board_holding_the_table(exported, sim, capsys):
    table = bd.ExportedTable.load(exported / "a").table
    code, out, err = _cli(["--port", sim.port, "--table", str(exported / "a"), "--profile", "2", "--boot-wait", "0"],
                          capsys)
    assert code == 0, err
    assert f"table crc {bd.ExportedTable.load(exported / 'a').crc16:04x} (matches" in out
    assert "board: play 2" in out and "board: done 2" in out
    want = play(table.counts[2], table.ticks_per_knot, table.count_max)
    got = _played(sim.writes(), want.size)
    np.testing.assert_array_equal(got, want)


def test_target_plays_the_profile_the_host_predicts(exported, sim, capsys):
    ex = bd.ExportedTable.load(exported / "a")
    om, t = 94.0, 0.14
    want = bd.expected_index(ex, om, t)
    d = (ex.table.target_omega_rad_s - om) ** 2 + ((ex.table.target_t_launch_s - t) * 1e3) ** 2
    assert want == int(np.argmin(d))
    code, out, err = _cli(["--port", sim.port, "--table", str(exported / "a"), "--target", str(om), str(t),
                           "--boot-wait", "0"], capsys)
    assert code == 0, err
    assert f"board: play {want}" in out and f"board: done {want}" in out
    assert ex.describe(want) in out


def test_list_reads_the_board_and_plays_nothing(exported, sim, capsys):
    code, out, err = _cli(["--port", sim.port, "--table", str(exported / "a"), "--list", "--boot-wait", "0"], capsys)
    assert code == 0, err
    assert out.count("  profile ") == 4 and "matches" in out
    w = sim.writes()
    assert np.all(w[:, 1] == 0)  # only the idle brake was written


def test_board_with_another_table_is_refused(exported, sim, capsys):
    a, b = bd.ExportedTable.load(exported / "a"), bd.ExportedTable.load(exported / "b")
    assert a.crc16 != b.crc16 or a.table.model_hash != b.table.model_hash
    code, out, err = _cli(["--port", sim.port, "--table", str(exported / "b"), "--profile", "0", "--boot-wait", "0"],
                          capsys)
    msg = _error(code, err)
    assert f"the board's table is not {exported / 'b' / 'profiles.h'}" in msg
    assert np.all(sim.writes()[:, 1] == 0)  # nothing played


def test_refused_command_is_one_error_line(exported, sim, capsys):
    board = bd.Board(_open(sim.port), sim.port, timeout=2.0)
    with pytest.raises(bd.BoardError, match="board refused: p: index out of range"):
        board.play(99)
    board.close()


def _open(port):
    import serial

    return serial.Serial(port, baudrate=bd.BAUD, timeout=0.1)


def test_wrong_port_is_one_error_line(exported, capsys, tmp_path):
    code, out, err = _cli(["--port", str(tmp_path / "no-such-tty"), "--table", str(exported / "a"), "--profile", "0",
                           "--boot-wait", "0"], capsys)
    assert "--port" in _error(code, err) and "cannot open" in err


def test_silent_port_times_out_with_one_error_line(exported, capsys):
    master, slave = os.openpty()  # nobody answers on the other side
    try:
        t0 = time.monotonic()
        code, out, err = _cli(["--port", os.ttyname(slave), "--table", str(exported / "a"), "--profile", "0",
                               "--boot-wait", "0", "--timeout", "0.5"], capsys)
        assert "no reply within 0.5 s" in _error(code, err)
        assert time.monotonic() - t0 < 5
    finally:
        os.close(master)
        os.close(slave)


def test_dry_run_opens_no_port(exported, capsys):
    code, out, err = _cli(["--port", "/dev/does-not-exist", "--table", str(exported / "a"), "--target", "90", "0.1",
                           "--dry-run"], capsys)
    assert code == 0, err
    assert "dry run" in out and "'n 9000 10000'" in out


@pytest.mark.parametrize("argv, message", [
    (["--profile", "4"], "--profile must be between 0 and 3, got 4"),
    (["--profile", "x"], "--profile must be an integer"),
    (["--target", "nan", "0.1"], "--target OMEGA must be finite"),
    (["--target", "90", "1.0"], "outside the firmware's range"),
    (["--timeout", "0"], "--timeout must be in (0, 60] s"),
])
def test_bad_arguments(exported, capsys, argv, message):
    args = ["--port", "/dev/null", "--table", str(exported / "a"), "--dry-run"]
    if "--profile" not in argv and "--target" not in argv:
        args += ["--list"]
    code, out, err = _cli(args + argv, capsys)
    assert message in _error(code, err)


def test_table_folder_errors(tmp_path, exported, capsys):
    code, _, err = _cli(["--port", "/dev/null", "--table", str(tmp_path / "none"), "--list", "--dry-run"], capsys)
    assert "not a folder" in _error(code, err)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(exported / "a" / "profiles.h", mixed / "profiles.h")
    shutil.copy(exported / "b" / "profiles.json", mixed / "profiles.json")
    code, _, err = _cli(["--port", "/dev/null", "--table", str(mixed), "--list", "--dry-run"], capsys)
    assert "disagree with profiles.h" in _error(code, err)


class FakePort:
    """Scripted serial port: replies (by command) are queued as lines; readline honours a size."""

    def __init__(self, replies: dict[str, list[bytes]]):
        self.replies, self.buf, self.sent = replies, b"", []

    def write(self, data: bytes):
        cmd = data.decode().strip()
        self.sent.append(cmd)
        self.buf += b"".join(self.replies.get(cmd, []))

    def readline(self, size=-1):
        if not self.buf:
            time.sleep(0.01)
            return b""
        i = self.buf.find(b"\n")
        n = len(self.buf) if i < 0 else i + 1
        if size > 0:
            n = min(n, size)
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def reset_input_buffer(self):
        self.buf = b""


def test_protocol_client_on_a_scripted_port(exported):
    ex = bd.ExportedTable.load(exported / "a")
    t = ex.table
    good = f"profiles v=1 n={t.n_profiles} k={t.n_knots} hash={t.model_hash} crc=ok table={ex.crc16:04x}\r\n".encode()
    port = FakePort({"?": [good], "p 1": [b"play 1\r\n", b"done 1\r\n"]})
    board = bd.Board(port, "fake", timeout=0.3)
    assert board.check(ex).table_crc == ex.crc16
    assert board.play(1).index == 1 and port.sent == ["?", "p 1"]
    # a board whose table CRC differs, one that reports its table corrupt, old firmware, noise
    for reply, message in [
        (good.replace(f"table={ex.crc16:04x}".encode(), b"table=0000"), "table CRC 0000"),
        (good.replace(b"crc=ok", b"crc=bad"), "reports its table corrupt"),
        (good.replace(f" table={ex.crc16:04x}".encode(), b""), "does not report its table's CRC"),
        (b"\xff\xfe garbage\r\n", "not ASCII"),
        (b"hello\r\n", "not a reply to '?'"),
        (b"x" * 300, "longer than 256 bytes"),
    ]:
        with pytest.raises(bd.BoardError, match=message):
            bd.Board(FakePort({"?": [reply]}), "fake", timeout=0.3).check(ex)
    # a play without its 'done'
    with pytest.raises(bd.BoardError, match="no reply within .* waiting for 'done 1'"):
        bd.Board(FakePort({"p 1": [b"play 1\r\n"]}), "fake", timeout=0.2).play(1, play_s=0.0)
    with pytest.raises(bd.BoardError, match="unexpected reply to 'p 1'"):
        bd.Board(FakePort({"p 1": [b"play 2\r\n"]}), "fake", timeout=0.2).play(1)
