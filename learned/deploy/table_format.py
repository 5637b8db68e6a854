"""The one definition of the exported launch-profile table and of its C header ``profiles.h``.

A :class:`ProfileTable` holds ``N`` force profiles of ``K`` knots each, already converted by the
host into *signed PWM duty counts* for the Arduino Uno + Pololu DRV8835 player in ``firmware/``:
the sign is the direction (DIR pin high for negative counts) and ``|count|`` is written to
``OCR1A`` (Timer1 fast PWM, clk/1, ``ICR1 = pwm_top``). Knots are ``knot_dt_s`` apart; the
firmware interpolates linearly between them every ``tick_s`` (see :mod:`learned.deploy.firmware_model`).

Each profile was made for one launch target (``target_omega_rad_s``, ``target_t_launch_s``); the
firmware's ``n`` command plays the profile whose launch target is nearest to a requested one.

The table's *key* (``key``, ``PROFILES_KEY`` in the header) says what its targets were chosen by:

* ``"launch"`` (0): a grid of launch targets (``grid_omega_rad_s`` x ``grid_t_launch_s``);
* ``"landing"`` (1): a grid of landing targets (``grid_range_m`` x ``grid_t_arrival_s``: where the
  ball lands [m, from the knee] and when [s, from the command start]); each profile also records
  its landing target (``target_range_m``, ``target_t_arrival_s``), and the firmware's ``L``
  command plays the profile whose landing target is nearest to a requested one. The launch
  targets are still those each profile was solved for (``n`` works too), and the launch axes
  hold their extremes ``[min, max]``.

Functions
---------
:func:`pwm_top_for`     TOP of Timer1 for a PWM frequency.
:func:`validate`        every invariant of a table, as one-line :class:`~sysid.InputError`.
:func:`table_crc16`     CRC-16/CCITT-FALSE of the count bytes (what the firmware checks at boot).
:func:`render_header`   the deterministic text of ``profiles.h``.
:func:`parse_header`    the exact inverse of :func:`render_header` (checks the CRC).
:func:`quantized`       the table as the header stores it (targets at 0.01 rad/s and 10 us).

Stored resolution in the header: counts exactly; ``knot_dt_s`` and ``tick_s`` in whole
microseconds; ``newtons_per_count`` and ``pwm_hz`` as ``repr`` text (exact); target and grid
angular velocities in 0.01 rad/s (int16, so |omega| <= 327.67 rad/s) and launch times in 10 us
(uint16, so 0 <= t <= 0.65535 s); landing ranges in whole millimetres (uint16, 0..65.535 m) and
arrival times in 10 us (uint32, at most 9.99999 s: the six digits the firmware's parser reads).

Calibration: ``count * newtons_per_count`` is the actuator's *stall* force in N (coil at rest);
back-EMF is part of the dynamic model's damping, not of this table.

The module is a little over 600 lines because the format is one contract: the table, its
invariants, the header writer and its exact inverse change together (the landing key touches all
four), and splitting them would let one drift from the others.
"""

from __future__ import annotations

import binascii
import math
import re
from dataclasses import dataclass, fields, replace
from typing import Optional

import numpy as np

from sysid._errors import InputError

__all__ = [
    "ProfileTable",
    "F_CPU_HZ",
    "pwm_top_for",
    "validate",
    "table_crc16",
    "table_bytes",
    "render_header",
    "parse_header",
    "quantized",
    "max_abs_delta_for_1lsb",
    "FORMAT_VERSION",
    "KEYS",
]

FORMAT_VERSION = 1
F_CPU_HZ = 16e6  # ATmega328P on the Uno
OMEGA_SCALE = 100.0  # stored angular velocities: counts of 0.01 rad/s (int16)
T_SCALE = 1e5  # stored launch times: counts of 10 us (uint16)
RANGE_SCALE = 1e3  # stored landing ranges: whole mm (uint16)
ARRIVAL_MAX_10US = 999_999  # stored arrival times: counts of 10 us, six decimal digits (uint32)
KEYS = ("launch", "landing")  # PROFILES_KEY 0 and 1
_LANDING_FIELDS = ("target_range_m", "target_t_arrival_s", "grid_range_m", "grid_t_arrival_s")
Q = 16  # fraction bits of the firmware's interpolation accumulator (see learned.firmware_model)
_HASH = re.compile(r"^[0-9a-f]{16}$")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ProfileTable:
    """A table of launch profiles as signed PWM duty counts, ready for the firmware.

    Parameters
    ----------
    counts
        ``(N, K)`` int64, signed PWM duty counts (sign = direction, ``|count|`` = OCR1A), knot ``k``
        of profile ``i`` at time ``k * knot_dt_s`` after the start of playback.
    knot_dt_s
        Knot spacing in s (a whole number of microseconds, a multiple of ``tick_s``), e.g. 0.005.
    pwm_hz
        Timer1 PWM frequency in Hz; ``F_CPU_HZ / pwm_hz`` must be an integer (e.g. 62500).
    pwm_top
        ``ICR1`` value, ``F_CPU_HZ / pwm_hz - 1`` (fast PWM, clk/1): 255 at 62.5 kHz.
    count_max
        Largest ``|count|`` allowed, ``<= pwm_top``; usually ``min(pwm_top, floor(f_max /
        newtons_per_count))``. The firmware clamps to it a second time.
    newtons_per_count
        Stall force per duty count in N (host calibration, > 0).
    model_hash
        16 lowercase hex characters identifying the model the profiles came from.
    target_omega_rad_s, target_t_launch_s
        ``(N,)`` launch target of each profile: angular velocity in rad/s, launch time in s.
    grid_omega_rad_s, grid_t_launch_s
        ``(NW,)`` and ``(NT,)`` axes of the target grid, rad/s and s.
    tick_s
        Firmware update period in s (a whole number of microseconds), default 20e-6.
    format_version
        Version of this format (1).
    key
        ``"launch"`` (default) or ``"landing"``: what the targets were chosen by (module notes).
    target_range_m, target_t_arrival_s
        ``(N,)`` landing target of each profile [m], [s] (``key="landing"`` only; else None).
    grid_range_m, grid_t_arrival_s
        ``(NR,)`` and ``(NT,)`` axes of the landing grid [m], [s] (``key="landing"`` only).

    Notes
    -----
    Arrays are stored as read-only copies and :func:`validate` runs on construction, so a table
    that exists is a valid one. Equality compares every field exactly (arrays with
    :func:`numpy.array_equal`).
    """

    counts: np.ndarray
    knot_dt_s: float
    pwm_hz: float
    pwm_top: int
    count_max: int
    newtons_per_count: float
    model_hash: str
    target_omega_rad_s: np.ndarray
    target_t_launch_s: np.ndarray
    grid_omega_rad_s: np.ndarray
    grid_t_launch_s: np.ndarray
    tick_s: float = 20e-6
    format_version: int = FORMAT_VERSION
    key: str = "launch"
    target_range_m: Optional[np.ndarray] = None
    target_t_arrival_s: Optional[np.ndarray] = None
    grid_range_m: Optional[np.ndarray] = None
    grid_t_arrival_s: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        counts = np.asarray(self.counts)
        if counts.dtype.kind == "b" or counts.dtype.kind not in "iuf":
            raise InputError(f"counts: expected an integer array, got dtype {counts.dtype}")
        if counts.dtype.kind == "f":
            if not np.all(np.isfinite(counts)) or not np.all(counts == np.round(counts)):
                raise InputError("counts: must be whole numbers of PWM duty counts")
        if counts.size and (counts.max() > 2**62 or counts.min() < -(2**62)):
            raise InputError("counts: value out of range")
        object.__setattr__(self, "counts", _ro(counts.astype(np.int64)))
        for name in ("target_omega_rad_s", "target_t_launch_s", "grid_omega_rad_s", "grid_t_launch_s"):
            a = np.asarray(getattr(self, name))
            if a.dtype.kind not in "iuf":
                raise InputError(f"{name}: expected a numeric array, got dtype {a.dtype}")
            object.__setattr__(self, name, _ro(a.astype(np.float64)))
        for name in _LANDING_FIELDS:
            if getattr(self, name) is None:
                continue
            a = np.asarray(getattr(self, name))
            if a.dtype.kind not in "iuf":
                raise InputError(f"{name}: expected a numeric array, got dtype {a.dtype}")
            object.__setattr__(self, name, _ro(a.astype(np.float64)))
        for name in ("knot_dt_s", "pwm_hz", "newtons_per_count", "tick_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise InputError(f"{name}: must be a number, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("pwm_top", "count_max", "format_version"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                if isinstance(v, (float, np.floating)) and math.isfinite(v) and v == int(v):
                    v = int(v)
                else:
                    raise InputError(f"{name}: must be an integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if not isinstance(self.model_hash, str):
            raise InputError(f"model_hash: must be a string of 16 lowercase hex characters, got {self.model_hash!r}")
        validate(self)

    # -- derived values ----------------------------------------------------------------------
    @property
    def bits(self) -> int:
        """Width of a stored count: 8 if ``count_max <= 127`` else 16."""
        return 8 if self.count_max <= 127 else 16

    @property
    def n_profiles(self) -> int:
        """``N``, the number of profiles."""
        return int(self.counts.shape[0])

    @property
    def n_knots(self) -> int:
        """``K``, the knots per profile."""
        return int(self.counts.shape[1])

    @property
    def knot_dt_us(self) -> int:
        """Knot spacing in whole microseconds."""
        return int(round(self.knot_dt_s * 1e6))

    @property
    def tick_us(self) -> int:
        """Firmware update period in whole microseconds."""
        return int(round(self.tick_s * 1e6))

    @property
    def ticks_per_knot(self) -> int:
        """Update ticks per knot interval, ``knot_dt_us / tick_us``."""
        return self.knot_dt_us // self.tick_us

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ProfileTable):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or a.shape != b.shape or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # mutable-looking arrays inside: not hashable


def pwm_top_for(pwm_hz: float, f_cpu: float = F_CPU_HZ) -> int:
    """Timer1 TOP (``ICR1``) for fast PWM at clk/1: ``f_cpu / pwm_hz - 1``.

    Parameters
    ----------
    pwm_hz
        PWM frequency in Hz.
    f_cpu
        CPU clock in Hz (16 MHz on the Uno).

    Raises
    ------
    InputError
        If ``f_cpu / pwm_hz`` is not an integer or TOP is outside 1..65535.

    >>> pwm_top_for(62500)
    255
    """
    try:
        hz = float(pwm_hz)
    except (TypeError, ValueError):
        raise InputError(f"pwm_hz: must be a number, got {pwm_hz!r}") from None
    if not math.isfinite(hz) or hz <= 0:
        raise InputError(f"pwm_hz: must be finite and > 0, got {pwm_hz!r}")
    ratio = float(f_cpu) / hz
    n = round(ratio)
    if abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise InputError(f"pwm_hz: {f_cpu:g} Hz / {hz:g} Hz = {ratio:.6g} is not an integer (no exact Timer1 TOP)")
    top = int(n) - 1
    if not 1 <= top <= 65535:
        raise InputError(f"pwm_hz: Timer1 TOP = {top} is outside 1..65535 for {hz:g} Hz")
    return top


def max_abs_delta_for_1lsb(ticks_per_knot: int) -> int:
    """Largest knot-to-knot step ``|c[k+1] - c[k]|`` (counts) the firmware interpolates within 1 LSB.

    The firmware's slope is ``delta * round(2**16 / T)`` in Q16 (no division on the AVR); after
    ``j < T`` ticks its drift from the exact ``delta * j / T`` is ``|delta| * j * |R/2**16 - 1/T|``
    and the output rounding adds 0.5 LSB, so the bound is ``|delta| * (T-1) * |R/2**16 - 1/T| <= 0.5``.
    Returns a large number when the reciprocal is exact (T a power of two).
    """
    t = int(ticks_per_knot)
    r = (2**Q + t // 2) // t  # round(2**16 / T), as the firmware's compile-time constant
    err = abs(r * t - 2**Q)  # = T * 2**16 * |R/2**16 - 1/T|
    if t == 1 or err == 0:
        return 2**31
    # |delta| * (T-1) * err / (T * 2**16) <= 1/2  <=>  |delta| <= T * 2**15 / ((T-1) * err)
    return int(t * 2 ** (Q - 1) // ((t - 1) * err))


def validate(table: ProfileTable) -> None:
    """Check every invariant of ``table``; raise :class:`~sysid.InputError` (one line) naming the field.

    Checks: ``format_version``; ``counts`` shape ``(N >= 1, K >= 2)`` and ``|count| <= count_max``;
    ``1 <= count_max <= pwm_top`` and ``count_max <= 32767``; ``pwm_top == pwm_top_for(pwm_hz)``;
    ``tick_s`` and ``knot_dt_s`` whole microseconds with ``knot_dt_s`` a multiple of ``tick_s``
    (1..65535 ticks per knot, tick <= 127 us for Timer2); knot steps small enough for the Q16
    interpolation to stay within 1 LSB (:func:`max_abs_delta_for_1lsb`); ``newtons_per_count``
    finite and > 0; ``model_hash`` 16 lowercase hex characters; targets ``(N,)`` and grids
    (non-empty 1-D) finite and inside the stored ranges (|omega| <= 327.67 rad/s,
    0 <= t <= 0.65535 s).
    A landing-keyed table (``key="landing"``) also needs its landing targets ``(N,)`` and grid axes
    (non-empty 1-D), finite, ranges in 0..65.535 m and arrival times in 0..9.99999 s; a
    launch-keyed table has none.
    """
    t = table
    if t.format_version != FORMAT_VERSION:
        raise InputError(f"format_version: expected {FORMAT_VERSION}, got {t.format_version}")
    if t.key not in KEYS:
        raise InputError(f"key: must be one of {', '.join(KEYS)}, got {t.key!r}")
    for name in _LANDING_FIELDS:
        if (getattr(t, name) is None) == (t.key == "landing"):
            raise InputError(f"{name}: {'required by' if t.key == 'landing' else 'not allowed in'} a "
                             f"{t.key}-keyed table")
    c = t.counts
    if c.ndim != 2:
        raise InputError(f"counts: expected a 2-D array (N profiles, K knots), got shape {c.shape}")
    n, k = c.shape
    if n == 0:
        raise InputError("counts: the table has no profiles (N == 0)")
    if k < 2:
        raise InputError(f"counts: need at least 2 knots per profile, got K = {k}")
    if n > 65535 or k > 255:
        raise InputError(f"counts: at most 65535 profiles of 255 knots, got shape {c.shape}")
    top = pwm_top_for(t.pwm_hz)
    if t.pwm_top != top:
        raise InputError(f"pwm_top: expected {top} for pwm_hz = {t.pwm_hz:g}, got {t.pwm_top}")
    if t.count_max < 1:
        raise InputError(f"count_max: must be >= 1, got {t.count_max}")
    if t.count_max > t.pwm_top:
        raise InputError(f"count_max: {t.count_max} exceeds pwm_top = {t.pwm_top}")
    if t.count_max > 32767:
        raise InputError(f"count_max: {t.count_max} exceeds the int16 range of a stored count (32767)")
    worst = int(np.abs(c).max())
    if worst > t.count_max:
        i, j = np.unravel_index(int(np.argmax(np.abs(c))), c.shape)
        raise InputError(f"counts: |counts[{i}, {j}]| = {worst} exceeds count_max = {t.count_max}")
    if not (math.isfinite(t.newtons_per_count) and t.newtons_per_count > 0):
        raise InputError(f"newtons_per_count: must be finite and > 0, got {t.newtons_per_count!r}")
    for name in ("tick_s", "knot_dt_s"):
        v = getattr(t, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name}: must be finite and > 0, got {v!r}")
        us = v * 1e6
        if abs(us - round(us)) > 1e-6 * max(1.0, us) or round(us) > 2**31:
            raise InputError(f"{name}: {v!r} s is not a whole number of microseconds")
    if not 1 <= t.tick_us <= 127:
        raise InputError(f"tick_s: {t.tick_us} us is outside 1..127 us (Timer2 CTC at clk/8)")
    if t.knot_dt_us % t.tick_us:
        raise InputError(f"knot_dt_s: {t.knot_dt_s!r} s is not a multiple of tick_s = {t.tick_s!r} s")
    tpk = t.knot_dt_us // t.tick_us
    if not 1 <= tpk <= 65535:
        raise InputError(f"knot_dt_s: {tpk} ticks per knot is outside 1..65535")
    step = int(np.abs(np.diff(c, axis=1)).max())
    if step > max_abs_delta_for_1lsb(tpk):
        raise InputError(
            f"counts: a knot-to-knot step of {step} counts exceeds {max_abs_delta_for_1lsb(tpk)}, the largest the "
            f"firmware's Q16 interpolation keeps within 1 LSB at {tpk} ticks per knot"
        )
    if not _HASH.match(t.model_hash):
        raise InputError(f"model_hash: must be 16 lowercase hex characters, got {t.model_hash!r}")
    for name, size in (("target_omega_rad_s", n), ("target_t_launch_s", n), ("grid_omega_rad_s", None), ("grid_t_launch_s", None)):
        a = getattr(t, name)
        if a.ndim != 1 or (size is not None and a.shape[0] != size) or a.shape[0] == 0:
            want = f"({size},)" if size is not None else "a non-empty 1-D array"
            raise InputError(f"{name}: expected shape {want}, got {a.shape}")
        if a.shape[0] > 65535:
            raise InputError(f"{name}: at most 65535 values, got {a.shape[0]}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{name}: contains NaN or infinite values")
        if "omega" in name:
            q = np.round(a * OMEGA_SCALE)
            if np.any(np.abs(q) > 32767):
                raise InputError(f"{name}: |omega| must be <= 327.67 rad/s (stored as int16 in 0.01 rad/s)")
        else:
            q = np.round(a * T_SCALE)
            if np.any(q < 0) or np.any(q > 65535):
                raise InputError(f"{name}: launch time must be in 0..0.65535 s (stored as uint16 in 10 us)")
    if t.key == "landing":
        for name, size in (("target_range_m", n), ("target_t_arrival_s", n), ("grid_range_m", None),
                           ("grid_t_arrival_s", None)):
            a = getattr(t, name)
            if a.ndim != 1 or (size is not None and a.shape[0] != size) or a.shape[0] == 0:
                want = f"({size},)" if size is not None else "a non-empty 1-D array"
                raise InputError(f"{name}: expected shape {want}, got {a.shape}")
            if a.shape[0] > 65535:
                raise InputError(f"{name}: at most 65535 values, got {a.shape[0]}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"{name}: contains NaN or infinite values")
            if "range" in name:
                q = np.round(a * RANGE_SCALE)
                if np.any(q < 0) or np.any(q > 65535):
                    raise InputError(f"{name}: range must be in 0..65.535 m (stored as uint16 in mm)")
            else:
                q = np.round(a * T_SCALE)
                if np.any(q < 0) or np.any(q > ARRIVAL_MAX_10US):
                    raise InputError(f"{name}: arrival time must be in 0..9.99999 s (stored in 10 us, six digits)")


def table_bytes(table: ProfileTable) -> bytes:
    """The count table as the firmware stores it: row-major, little-endian int8 or int16."""
    dtype = "<i1" if table.bits == 8 else "<i2"
    return np.ascontiguousarray(table.counts, dtype=dtype).tobytes()


def table_crc16(table: ProfileTable) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) of :func:`table_bytes`.

    Equals avr-libc's ``_crc_xmodem_update`` folded over the bytes from ``crc = 0xFFFF``.
    Check value: ``binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1``.
    """
    return binascii.crc_hqx(table_bytes(table), 0xFFFF)


def quantized(table: ProfileTable) -> ProfileTable:
    """``table`` with its targets and grid axes rounded to the header's stored resolution.

    ``parse_header(render_header(t)) == quantized(t)`` for every valid ``t``.
    """
    land = {}
    if table.key == "landing":
        land = {name: np.round(getattr(table, name) * (RANGE_SCALE if "range" in name else T_SCALE))
                / (RANGE_SCALE if "range" in name else T_SCALE) for name in _LANDING_FIELDS}
    return replace(
        table,
        **land,
        knot_dt_s=table.knot_dt_us / 1e6,
        tick_s=table.tick_us / 1e6,
        target_omega_rad_s=np.round(table.target_omega_rad_s * OMEGA_SCALE) / OMEGA_SCALE,
        target_t_launch_s=np.round(table.target_t_launch_s * T_SCALE) / T_SCALE,
        grid_omega_rad_s=np.round(table.grid_omega_rad_s * OMEGA_SCALE) / OMEGA_SCALE,
        grid_t_launch_s=np.round(table.grid_t_launch_s * T_SCALE) / T_SCALE,
    )


# -- header text ---------------------------------------------------------------------------------
_PER_LINE = 16


def _c_array(values: np.ndarray, indent: str = "    ") -> str:
    vals = [str(int(v)) for v in values]
    lines = [indent + ", ".join(vals[i : i + _PER_LINE]) for i in range(0, len(vals), _PER_LINE)]
    return ",\n".join(lines)


def _num_text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**53 else repr(float(v))


def render_header(table: ProfileTable) -> str:
    """The text of ``profiles.h`` for ``table`` (validated first); identical input gives identical bytes.

    The macro and array names (``PROFILES_*``) are the contract with ``firmware/``; see the module
    docstring for the stored resolution of each field.
    """
    validate(table)
    t = table
    ctype = "int8_t" if t.bits == 8 else "int16_t"
    crc = table_crc16(t)
    omega_c = lambda a: np.round(a * OMEGA_SCALE).astype(np.int64)  # noqa: E731
    time_c = lambda a: np.round(a * T_SCALE).astype(np.int64)  # noqa: E731
    f_max = t.count_max * t.newtons_per_count
    out = [
        "/* profiles.h -- generated by python -m learned.export; do not edit */",
        f"/* {t.n_profiles} profiles x {t.n_knots} knots every {t.knot_dt_us} us, interpolated every {t.tick_us} us;"
        f" PWM {_num_text(t.pwm_hz)} Hz (TOP {t.pwm_top}); |count| <= {t.count_max}"
        f" ({f_max!r} N stall force at {t.newtons_per_count!r} N/count) */",
        "#ifndef PROFILES_H",
        "#define PROFILES_H",
        "#include <stdint.h>",
        "#ifdef __AVR__",
        "#include <avr/pgmspace.h>",
        "#else",
        "#define PROGMEM",
        "#endif",
        f"#define PROFILES_FORMAT_VERSION {t.format_version}",
        f'#define PROFILES_MODEL_HASH "{t.model_hash}"',
        f"#define PROFILES_COUNT {t.n_profiles}",
        f"#define PROFILES_KNOTS {t.n_knots}",
        f"#define PROFILES_KNOT_DT_US {t.knot_dt_us}",
        f"#define PROFILES_TICK_US {t.tick_us}",
        f"#define PROFILES_TICKS_PER_KNOT {t.ticks_per_knot}",
        f"#define PROFILES_PWM_HZ {_num_text(t.pwm_hz)}",
        f"#define PROFILES_PWM_TOP {t.pwm_top}",
        f"#define PROFILES_COUNT_MAX {t.count_max}",
        f"#define PROFILES_NEWTONS_PER_COUNT {t.newtons_per_count!r}f   /* N per duty count (stall force) */",
        f"#define PROFILES_BITS {t.bits}",
        f"typedef {ctype} profile_count_t;",
        f"#define PROFILES_CRC16 0x{crc:04X}u",
        f"#define PROFILES_KEY {KEYS.index(t.key)}   /* targets chosen by: 0 launch (omega, t_launch), 1 landing "
        "(range, t_arrival) */",
        f"#define PROFILES_GRID_NW {t.grid_omega_rad_s.shape[0]}",
        f"#define PROFILES_GRID_NT {t.grid_t_launch_s.shape[0]}",
        "/* 0.01 rad/s */",
        "static const int16_t PROFILES_GRID_OMEGA_CRAD_S[PROFILES_GRID_NW] PROGMEM = {",
        _c_array(omega_c(t.grid_omega_rad_s)),
        "};",
        "/* 10 us */",
        "static const uint16_t PROFILES_GRID_T_10US[PROFILES_GRID_NT] PROGMEM = {",
        _c_array(time_c(t.grid_t_launch_s)),
        "};",
        "static const int16_t PROFILES_TARGET_OMEGA_CRAD_S[PROFILES_COUNT] PROGMEM = {",
        _c_array(omega_c(t.target_omega_rad_s)),
        "};",
        "static const uint16_t PROFILES_TARGET_T_10US[PROFILES_COUNT] PROGMEM = {",
        _c_array(time_c(t.target_t_launch_s)),
        "};",
    ]
    if t.key == "landing":
        mm = lambda a: np.round(a * RANGE_SCALE).astype(np.int64)  # noqa: E731
        out += [
            f"#define PROFILES_LAND_GRID_NR {t.grid_range_m.shape[0]}",
            f"#define PROFILES_LAND_GRID_NT {t.grid_t_arrival_s.shape[0]}",
            "/* mm */",
            "static const uint16_t PROFILES_LAND_GRID_RANGE_MM[PROFILES_LAND_GRID_NR] PROGMEM = {",
            _c_array(mm(t.grid_range_m)),
            "};",
            "/* 10 us */",
            "static const uint32_t PROFILES_LAND_GRID_T_10US[PROFILES_LAND_GRID_NT] PROGMEM = {",
            _c_array(time_c(t.grid_t_arrival_s)),
            "};",
            "static const uint16_t PROFILES_TARGET_RANGE_MM[PROFILES_COUNT] PROGMEM = {",
            _c_array(mm(t.target_range_m)),
            "};",
            "static const uint32_t PROFILES_TARGET_T_ARRIVAL_10US[PROFILES_COUNT] PROGMEM = {",
            _c_array(time_c(t.target_t_arrival_s)),
            "};",
        ]
    out.append("static const profile_count_t PROFILES_TABLE[PROFILES_COUNT][PROFILES_KNOTS] PROGMEM = {")
    rows = [f"  /* {i} */ {{\n{_c_array(row, '    ')}\n  }}" for i, row in enumerate(t.counts)]
    out.append(",\n".join(rows))
    out.append("};")
    out.append("#endif /* PROFILES_H */")
    return "\n".join(out) + "\n"


_DEFINE = re.compile(r"^#define\s+(PROFILES_[A-Z0-9_]+)\s+(.*?)\s*(?:/\*.*\*/)?\s*$", re.MULTILINE)
_ARRAY = re.compile(r"static\s+const\s+\w+\s+(PROFILES_[A-Z0-9_]+)\s*\[[^=]*?PROGMEM\s*=\s*\{(.*?)\};", re.DOTALL)
_COMMENT = re.compile(r"/\*.*?\*/", re.DOTALL)


def parse_header(text: str) -> ProfileTable:
    """Read a ``profiles.h`` written by :func:`render_header` back into a :class:`ProfileTable`.

    ``parse_header(render_header(t)) == quantized(t)``. Raises :class:`~sysid.InputError` (one line)
    if a macro or array is missing or malformed, sizes disagree, or ``PROFILES_CRC16`` does not
    match the table.
    """
    if not isinstance(text, str):
        raise InputError(f"profiles.h: expected text, got {type(text).__name__}")
    defs = {m.group(1): m.group(2).strip() for m in _DEFINE.finditer(text)}
    arrays = {m.group(1): _COMMENT.sub(" ", m.group(2)) for m in _ARRAY.finditer(text)}

    def need(name: str) -> str:
        if name not in defs:
            raise InputError(f"profiles.h: missing #define {name}")
        return defs[name]

    def int_def(name: str, base: int = 10) -> int:
        v = need(name)
        try:
            return int(v.rstrip("uU"), base)
        except ValueError:
            raise InputError(f"profiles.h: {name} is not an integer: {v!r}") from None

    def float_def(name: str) -> float:
        v = need(name).rstrip("fF")
        try:
            return float(v)
        except ValueError:
            raise InputError(f"profiles.h: {name} is not a number: {v!r}") from None

    def arr(name: str, size: int) -> np.ndarray:
        if name not in arrays:
            raise InputError(f"profiles.h: missing array {name}")
        body = arrays[name].replace("{", " ").replace("}", " ")
        toks = [s for s in re.split(r"[\s,]+", body) if s]
        try:
            a = np.array([int(s) for s in toks], dtype=np.int64)
        except ValueError:
            raise InputError(f"profiles.h: {name} holds a non-integer value") from None
        if a.size != size:
            raise InputError(f"profiles.h: {name} has {a.size} values, expected {size}")
        return a

    n, k = int_def("PROFILES_COUNT"), int_def("PROFILES_KNOTS")
    nw, nt = int_def("PROFILES_GRID_NW"), int_def("PROFILES_GRID_NT")
    hm = re.fullmatch(r'"([^"]*)"', need("PROFILES_MODEL_HASH"))
    if not hm:
        raise InputError("profiles.h: PROFILES_MODEL_HASH is not a string literal")
    crc_text = need("PROFILES_CRC16")
    try:
        crc = int(crc_text.rstrip("uU"), 16)
    except ValueError:
        raise InputError(f"profiles.h: PROFILES_CRC16 is not a hex number: {crc_text!r}") from None
    counts = arr("PROFILES_TABLE", n * k).reshape(n, k) if n >= 0 and k >= 0 else None
    key_no = int_def("PROFILES_KEY") if "PROFILES_KEY" in defs else 0   # headers from before the key: launch
    if not 0 <= key_no < len(KEYS):
        raise InputError(f"profiles.h: PROFILES_KEY = {key_no} is not one of 0 (launch), 1 (landing)")
    land = {}
    if KEYS[key_no] == "landing":
        nr, ntl = int_def("PROFILES_LAND_GRID_NR"), int_def("PROFILES_LAND_GRID_NT")
        land = {"target_range_m": arr("PROFILES_TARGET_RANGE_MM", n) / RANGE_SCALE,
                "target_t_arrival_s": arr("PROFILES_TARGET_T_ARRIVAL_10US", n) / T_SCALE,
                "grid_range_m": arr("PROFILES_LAND_GRID_RANGE_MM", nr) / RANGE_SCALE,
                "grid_t_arrival_s": arr("PROFILES_LAND_GRID_T_10US", ntl) / T_SCALE}
    table = ProfileTable(
        counts=counts,
        knot_dt_s=int_def("PROFILES_KNOT_DT_US") / 1e6,
        pwm_hz=float_def("PROFILES_PWM_HZ"),
        pwm_top=int_def("PROFILES_PWM_TOP"),
        count_max=int_def("PROFILES_COUNT_MAX"),
        newtons_per_count=float_def("PROFILES_NEWTONS_PER_COUNT"),
        model_hash=hm.group(1),
        target_omega_rad_s=arr("PROFILES_TARGET_OMEGA_CRAD_S", n) / OMEGA_SCALE,
        target_t_launch_s=arr("PROFILES_TARGET_T_10US", n) / T_SCALE,
        grid_omega_rad_s=arr("PROFILES_GRID_OMEGA_CRAD_S", nw) / OMEGA_SCALE,
        grid_t_launch_s=arr("PROFILES_GRID_T_10US", nt) / T_SCALE,
        tick_s=int_def("PROFILES_TICK_US") / 1e6,
        format_version=int_def("PROFILES_FORMAT_VERSION"),
        key=KEYS[key_no],
        **land,
    )
    if int_def("PROFILES_BITS") != table.bits:
        raise InputError(f"profiles.h: PROFILES_BITS = {defs['PROFILES_BITS']} but count_max = {table.count_max} needs {table.bits}")
    if int_def("PROFILES_TICKS_PER_KNOT") != table.ticks_per_knot:
        raise InputError(f"profiles.h: PROFILES_TICKS_PER_KNOT = {defs['PROFILES_TICKS_PER_KNOT']}, expected {table.ticks_per_knot}")
    want_type = "int8_t" if table.bits == 8 else "int16_t"
    if not re.search(rf"typedef\s+{want_type}\s+profile_count_t\s*;", text):
        raise InputError(f"profiles.h: expected 'typedef {want_type} profile_count_t;'")
    got = table_crc16(table)
    if got != crc:
        raise InputError(f"profiles.h: PROFILES_CRC16 = 0x{crc:04X} but the table's CRC is 0x{got:04X} (table altered?)")
    return table
