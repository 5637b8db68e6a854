"""firmware/catapult_player against learned.firmware_model, run unmodified in simavr.

The model tests always run: play() within 1 LSB of exact() (hypothesis, int8 and int16 ranges),
play() equal to a literal port of the firmware's interrupt state machine, and the tick timeline.
The firmware tests need the Debian AVR toolchain and are skipped without it: they build the
sketch with tables written by render_header, run the ELF in the libsimavr harness, and compare
every OCR1A write with the model (bit-exact) and the exact interpolation (<= 1 LSB), check the
simulated update period (320 cycles = 20 us at 16 MHz), DIR, the brake after the end, the serial
protocol, the CRC refusal, the nearest-target selection and the flash/RAM use.
"""

from __future__ import annotations

import binascii
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from learned.deploy.firmware_model import exact, nearest_index, play, play_table, recip_q16, tick_times, duty_to_force
from learned.deploy.table_format import ProfileTable, max_abs_delta_for_1lsb, parse_header, render_header, table_crc16

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
PACKAGES = "gcc-avr avr-libc binutils-avr simavr libsimavr-dev arduino-core-avr"
CYCLES_PER_TICK = 320  # 20 us at 16 MHz
F_CPU = 16_000_000


# ================================ model (no toolchain needed) ================================
def isr_port(counts_row, ticks_per_knot: int, count_max: int) -> list[int]:
    """Literal port of catapult_player's play() + ISR(TIMER2_COMPA_vect), int32 wrap-around checked."""
    def i32(v):
        assert -(2**31) <= v < 2**31, "int32 overflow"
        return v

    def clamp(d):
        return max(-count_max, min(count_max, d))

    r = (65536 + ticks_per_knot // 2) // ticks_per_knot
    row = [int(v) for v in counts_row]
    c0, c1, nxt = row[0], row[1], 2
    acc, slope = i32(c0 << 16), i32((c1 - c0) * r)
    duty, ticks, segs, state = clamp(c0), ticks_per_knot, len(row) - 1, "play"
    out = []
    while state != "idle":
        out.append(duty)  # drive(g_duty)
        if state == "play":
            ticks -= 1
            if ticks == 0:
                c0 = c1
                acc = i32(c0 << 16)
                duty = clamp(c0)
                segs -= 1
                if segs == 0:
                    state = "last"
                    continue
                c1 = row[nxt]
                nxt += 1
                slope = i32((c1 - c0) * r)
                ticks = ticks_per_knot
            else:
                acc = i32(acc + slope)
                h = ((acc + 0x8000) & 0xFFFFFFFF) >> 16  # (uint32_t)(a + 0x8000L) >> 16
                duty = clamp(h - 65536 if h >= 32768 else h)  # (int16_t)
        elif state == "last":
            duty, state = 0, "brake"
        else:
            state = "idle"
    return out


def test_timeline_shape():
    row = np.array([10, -20, 30])
    d = play(row, ticks_per_knot=5)
    assert d.shape == ((3 - 1) * 5 + 2,)
    assert list(d[[0, 5, 10]]) == [10, -20, 30] and d[-1] == 0  # knots exactly at j*T, then brake
    np.testing.assert_allclose(tick_times(3, 5, 20e-6)[[0, 5, 10, 11]], [0, 1e-4, 2e-4, 2.2e-4])
    e = exact(row, ticks_per_knot=5)
    np.testing.assert_allclose(e[:6], [10, 4, -2, -8, -14, -20])
    assert recip_q16(250) == 262 and recip_q16(256) == 256
    np.testing.assert_allclose(duty_to_force([186, -93], 3.0 / 186), [3.0, -1.5])


def test_model_matches_port_of_the_isr():
    rng = np.random.default_rng(1)
    for count_max, t in [(127, 250), (186, 250), (255, 250), (500, 7), (32767, 256)]:
        row = rng.integers(-count_max, count_max + 1, size=9)
        if t == 250:
            row = np.clip(np.cumsum(rng.integers(-300, 301, size=9)), -count_max, count_max)
        assert play(row, t, count_max).tolist() == isr_port(row, t, count_max)


def test_clamp_is_a_second_safety_line():
    d = play(np.array([0, 200, 0]), 10, count_max=150)
    assert d.max() == 150 and d.min() == 0


@settings(max_examples=150, deadline=None)
@given(data=st.data(), bits=st.sampled_from([8, 16]), t=st.sampled_from([250, 100, 37, 1, 2, 500]))
def test_play_within_one_lsb_of_exact(data, bits, t):
    count_max = 127 if bits == 8 else data.draw(st.integers(128, 32767), label="count_max")
    step = min(2 * count_max, max_abs_delta_for_1lsb(t))
    k = data.draw(st.integers(2, 12), label="knots")
    start = data.draw(st.integers(-count_max, count_max), label="c0")
    steps = data.draw(st.lists(st.integers(-step, step), min_size=k - 1, max_size=k - 1), label="steps")
    row = [start]
    for s in steps:
        row.append(int(np.clip(row[-1] + s, -count_max, count_max)))
    row = np.array(row)
    d = play(row, t, count_max)
    err = np.abs(d - exact(row, t))
    assert err.max() <= 1.0 + 1e-9
    assert np.all(np.abs(d) <= count_max)
    assert np.array_equal(d[np.arange(k) * t], row) and d[-1] == 0


def test_steps_beyond_the_bound_do_exceed_one_lsb():
    """The limit that validate() enforces is real: a larger step drifts by more than 1 LSB."""
    row = np.array([0, 3000, 0])
    assert np.abs(play(row, 250) - exact(row, 250)).max() > 1.0


# ================================ firmware in simavr =========================================
def _toolchain_missing() -> str | None:
    for tool in ("avr-gcc", "avr-g++", "avr-gcc-ar", "avr-size", "avr-objcopy", "make", "cc"):
        if shutil.which(tool) is None:
            return tool
    for path in ("/usr/include/simavr/sim_avr.h", "/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h",
                 "/usr/lib/avr/include/util/crc16.h"):
        if not os.path.exists(path):
            return path
    return None


@pytest.fixture(scope="session")
def fw(tmp_path_factory):
    """Builds the Arduino core and the harness once; returns a builder and a runner."""
    missing = _toolchain_missing()
    if missing and os.environ.get("CI") == "true":
        # CI installs the toolchain (.ci/run): a missing piece there is a failure, not a skip
        pytest.fail(f"CI=true but the AVR toolchain is incomplete ({missing}); .ci/run must install {PACKAGES}")
    if missing:
        pytest.skip(f"AVR toolchain not found ({missing}); install the Debian packages: apt-get install {PACKAGES}")
    base = tmp_path_factory.mktemp("fw")
    core = base / "core"
    common = [f"CORE_BUILD={core}"]
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"-j{os.cpu_count() or 2}", f"BUILD={base / 'shared'}", *common, "core", "sim"],
                   check=True, capture_output=True, text=True)
    return Firmware(base, common, base / "shared" / "harness")


class Firmware:
    def __init__(self, base: Path, common: list[str], harness: Path):
        self.base, self.common, self.harness = base, common, harness
        self.sizes: dict[str, tuple[int, int]] = {}

    def build(self, name: str, header: str, *extra: str, check: bool = True) -> subprocess.CompletedProcess:
        d = self.base / name
        d.mkdir(exist_ok=True)
        h = d / "profiles.h"
        h.write_text(header)
        res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={d / 'build'}", f"PROFILES={h}", *self.common, *extra],
                             capture_output=True, text=True)
        if check:
            assert res.returncode == 0, res.stderr
            m = re.search(r"flash (\d+) / \d+ B .* static RAM (\d+) / \d+ B", res.stdout)
            assert m, res.stdout
            self.sizes[name] = (int(m.group(1)), int(m.group(2)))
            sys.stderr.write(f"[firmware size] {name}: flash {m.group(1)} B, static RAM {m.group(2)} B\n")
        res.elf = d / "build" / "catapult_player.elf"
        return res

    def run(self, elf: Path, sim_ms: float, sends: list[tuple[float, str]]) -> "Trace":
        args = [str(self.harness), str(elf), str(sim_ms), *[f"{ms}:{line}" for ms, line in sends]]
        res = subprocess.run(args, capture_output=True, text=True, timeout=60, check=True)
        return Trace(res.stdout)


class Trace:
    """Parsed harness output: writes (cycle, signed duty, dir), UART lines, ISR statistics."""

    def __init__(self, text: str):
        w, self.uart, self.isr = [], [], None
        for line in text.splitlines():
            if re.fullmatch(r"\d+,\d+,[01]", line):
                w.append([int(v) for v in line.split(",")])
            elif line.startswith("# uart "):
                _, _, cyc, msg = line.split(" ", 3) if line.count(" ") >= 3 else (*line.split(" "), "")
                self.uart.append((int(cyc), msg))
            elif line.startswith("# isr "):
                n, mean, mx, first, last = line.split()[2:]
                self.isr = dict(n=int(n), mean=float(mean), max=int(mx), first=int(first), last=int(last))
        self.writes = np.array(w, dtype=np.int64).reshape(-1, 3)

    def lines(self) -> list[str]:
        return [m for _, m in self.uart]

    def cycle_of(self, msg: str) -> int:
        for c, m in self.uart:
            if m == msg:
                return c
        raise AssertionError(f"no UART line {msg!r} in {self.lines()}")

    def played(self, i: int) -> np.ndarray:
        """(n, 3) writes between 'play i' and 'done i': cycle, signed duty, dir."""
        a, b = self.cycle_of(f"play {i}"), self.cycle_of(f"done {i}")
        w = self.writes[(self.writes[:, 0] > a) & (self.writes[:, 0] < b)]
        return np.column_stack([w[:, 0], np.where(w[:, 2] == 1, -w[:, 1], w[:, 1]), w[:, 2]])


def small_table(count_max: int = 186, seed: int = 0, **kw) -> ProfileTable:
    rng = np.random.default_rng(seed)
    k = 41
    rows = [np.clip(np.cumsum(rng.integers(-80, 81, size=k)), -count_max, count_max) for _ in range(3)]
    rows[0] = np.round(count_max * np.sin(np.linspace(0, 2 * np.pi, k)))  # full-range, negative half
    rows[2][:3] = [count_max, -count_max, 0]
    args = dict(counts=np.stack(rows).astype(np.int64), knot_dt_s=0.005, pwm_hz=62500.0, pwm_top=255, count_max=count_max,
                newtons_per_count=3.0 / 186, model_hash="0123456789abcdef",
                target_omega_rad_s=np.array([20.0, 25.0, 30.0]), target_t_launch_s=np.array([0.10, 0.12, 0.10]),
                grid_omega_rad_s=np.array([20.0, 25.0, 30.0]), grid_t_launch_s=np.array([0.10, 0.12]))
    args.update(kw)
    return ProfileTable(**args)


def check_playback(trace: Trace, table: ProfileTable, i: int) -> None:
    w = trace.played(i)
    model = play(table.counts[i], table.ticks_per_knot, table.count_max)
    assert len(w) == len(model), f"profile {i}: {len(w)} OCR1A writes, model has {len(model)}"
    np.testing.assert_array_equal(w[:, 1], model, err_msg=f"profile {i}: firmware differs from firmware_model.play")
    assert np.abs(w[:, 1] - exact(table.counts[i], table.ticks_per_knot)).max() <= 1.0
    assert np.array_equal(w[:, 2] == 1, w[:, 1] < 0), "DIR (PD7) must be high exactly for negative duty"
    period = (w[-1, 0] - w[0, 0]) / (len(w) - 1)
    assert abs(period - CYCLES_PER_TICK) < 0.01, f"mean update period {period} cycles, expected {CYCLES_PER_TICK}"
    gaps = np.diff(w[:, 0])
    assert gaps.min() >= CYCLES_PER_TICK - 16 and gaps.max() <= CYCLES_PER_TICK + 16, (gaps.min(), gaps.max())
    assert w[-1, 1] == 0  # brake at the end
    done = trace.cycle_of(f"done {i}")
    after = trace.writes[(trace.writes[:, 0] > w[-1, 0]) & (trace.writes[:, 0] < done)]
    assert len(after) == 0


@pytest.fixture(scope="session")
def small_build(fw):
    t = small_table()
    return t, fw.build("small", render_header(t))


def test_plays_profiles_bit_exact(fw, small_build):
    t, b = small_build
    trace = fw.run(b.elf, 480, [(8, "?"), (10, "p 0"), (240, "p 2")])
    info = f"profiles v=1 n=3 k=41 hash=0123456789abcdef crc=ok table={table_crc16(t):04x} key=launch"
    assert trace.lines()[:2] == [info, info]  # boot banner, then the reply to '?'
    for i in (0, 2):
        check_playback(trace, t, i)
    assert trace.lines()[2:] == ["play 0", "done 0", "play 2", "done 2"]
    # the ISR leaves CPU time: it ran once per written value and within the 320-cycle period
    assert trace.isr["n"] == 2 * len(play(t.counts[0]))
    assert trace.isr["max"] < CYCLES_PER_TICK
    sys.stderr.write(f"[firmware isr] cycles per tick: mean {trace.isr['mean']:.1f}, max {trace.isr['max']}\n")


def test_idle_output_is_brake(fw, small_build):
    t, b = small_build
    trace = fw.run(b.elf, 20, [])
    assert len(trace.writes) >= 1 and np.all(trace.writes[:, 1] == 0)


def test_int8_table_plays_bit_exact(fw):
    t = small_table(count_max=100, seed=4)
    assert t.bits == 8
    b = fw.build("small8", render_header(t))
    trace = fw.run(b.elf, 240, [(8, "p 1")])
    check_playback(trace, t, 1)


def test_nearest_target(fw, small_build):
    t, b = small_build
    # targets (crad/s, 10us): 0 (2000, 10000), 1 (2500, 12000), 2 (3000, 10000)
    asks = [(2400, 11000), (2900, 10500), (-5000, 0), (2750, 11000)]  # the last one: equal distance to 1 and 2
    want = [nearest_index(t, w, tt) for w, tt in asks]
    assert want == [1, 2, 0, 1]
    sends = [(8 + 5 * j, f"n {w} {tt}") for j, (w, tt) in enumerate(asks[:1])]
    trace = fw.run(b.elf, 240, sends)
    assert trace.lines()[1:] == ["play 1", "done 1"]
    check_playback(trace, t, 1)
    for (w, tt), i in zip(asks[1:], want[1:]):
        tr = fw.run(b.elf, 14, [(8, f"n {w} {tt}")])
        assert tr.lines()[1] == f"play {i}"


def test_bad_input_is_refused(fw, small_build):
    t, b = small_build
    bad = ["x", "p", "p 3", "p -1", "p 1 2", "p x", "n 1", "n 1 -5", "n 99999 1", "? 1", "p 1234567", "p " + "1" * 40]
    trace = fw.run(b.elf, 60, [(8 + 3 * j, s) for j, s in enumerate(bad)])
    replies = trace.lines()[1:]
    assert len(replies) == len(bad), replies
    assert all(r.startswith("err ") for r in replies), replies
    assert replies[-1] == "err line too long"
    assert np.all(trace.writes[:, 1] == 0)  # nothing was played


def test_crc_mismatch_refuses_to_play(fw):
    t = small_table()
    text = render_header(t)
    v = int(t.counts[1, 5])
    altered = re.sub(r"(/\* 1 \*/ \{\n\s*(?:-?\d+, ){5})-?\d+", lambda m: m.group(1) + str(v + 1 if v < 186 else v - 1), text, count=1)
    assert altered != text
    with pytest.raises(Exception, match="CRC"):
        parse_header(altered)
    b = fw.build("badcrc", altered)
    trace = fw.run(b.elf, 30, [(8, "?"), (12, "p 0"), (16, "n 2000 10000")])
    # the board reports the CRC it computed over the table it holds: the altered one's, not the header's
    counts = t.counts.copy()
    counts[1, 5] = v + 1 if v < 186 else v - 1
    got = binascii.crc_hqx(np.ascontiguousarray(counts, dtype="<i1" if t.bits == 8 else "<i2").tobytes(), 0xFFFF)
    assert got != table_crc16(t)
    assert trace.lines() == [f"profiles v=1 n=3 k=41 hash=0123456789abcdef crc=bad table={got:04x} key=launch"] * 2 + \
        ["err crc mismatch: table corrupt, refusing to play"] * 2
    assert np.all(trace.writes[:, 1] == 0)


def big_table(count_max: int, n: int = 256, seed: int = 2) -> ProfileTable:
    rng = np.random.default_rng(seed)
    counts = np.clip(np.cumsum(rng.integers(-40, 41, size=(n, 41)), axis=1), -count_max, count_max)
    w, tt = np.linspace(5, 50, 16), np.linspace(0.05, 0.2, 16)
    ww, tg = np.meshgrid(w, tt, indexing="ij")
    return ProfileTable(counts=counts, knot_dt_s=0.005, pwm_hz=62500.0, pwm_top=255, count_max=count_max,
                        newtons_per_count=3.0 / 186, model_hash="fedcba9876543210",
                        target_omega_rad_s=ww.ravel()[:n], target_t_launch_s=tg.ravel()[:n],
                        grid_omega_rad_s=w, grid_t_launch_s=tt)


@pytest.mark.parametrize("count_max,bits", [(186, 16), (127, 8)])
def test_256_profiles_fit_the_uno(fw, count_max, bits):
    t = big_table(count_max)
    assert t.bits == bits
    name = f"big{bits}"
    b = fw.build(name, render_header(t))
    flash, ram = fw.sizes[name]
    table_bytes = 256 * 41 * bits // 8
    assert table_bytes < flash <= 32256 - 2048, f"{name}: flash {flash} B leaves less than 2 KB of the Uno's 32256 B"
    assert ram <= 512, f"{name}: static RAM {ram} B"
    # the largest table still plays bit-exactly (the last profile: highest PROGMEM addresses)
    trace = fw.run(b.elf, 330, [(8, "p 255")])  # the boot CRC over 21 KB takes ~40 ms
    check_playback(trace, t, 255)


def test_size_limit_fails_the_build(fw, small_build):
    res = fw.build("limit", render_header(small_table()), "FLASH_MAX=4000", check=False)
    assert res.returncode != 0 and "exceeds 4000 B" in res.stderr


def test_bundled_default_table_is_current_and_builds(fw, tmp_path):
    sys.path.insert(0, str(FIRMWARE))
    try:
        import gen_default_profiles
    finally:
        sys.path.remove(str(FIRMWARE))
    bundled = (FIRMWARE / "profiles_default.h").read_text()
    assert bundled == render_header(gen_default_profiles.default_table()), "run firmware/gen_default_profiles.py"
    t = parse_header(bundled)
    assert t.model_hash == "000000000000beef" and np.any(t.counts < 0)
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={tmp_path / 'b'}", *fw.common, "all", "hex"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "b" / "catapult_player.hex").read_text().startswith(":")
    sys.stderr.write(f"[firmware size] bundled: {res.stdout.strip()}\n")
    trace = fw.run(tmp_path / "b" / "catapult_player.elf", 240, [(8, "p 1")])
    check_playback(trace, t, 1)
