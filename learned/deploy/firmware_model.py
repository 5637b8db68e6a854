"""Bit-exact host model of the playback arithmetic of ``firmware/catapult_player``.

The firmware interpolates linearly between the knots of a profile (``K`` signed duty counts,
``knot_dt`` apart) at every update tick (``tick``, 20 us; ``T = knot_dt / tick`` ticks per knot,
250 by default), in fixed point and without any division on the AVR:

* ``R = round(2**16 / T)`` is a compile-time constant (``(65536 + T/2) / T`` in C);
* at knot ``j`` the Q16 accumulator is resynced exactly, ``acc = c[j] << 16``, and the segment's
  slope is ``slope = (c[j+1] - c[j]) * R`` (int32, once per knot);
* on each of the following ``T - 1`` ticks ``acc += slope``;
* the duty written is ``(acc + 0x8000) >> 16`` (round half up, arithmetic shift), clamped to
  ``+-count_max``.

Tick timeline (what :func:`play` returns, one value per Timer2 interrupt, ``tick`` apart)::

    tick n = j*T + m   (0 <= j < K-1, 0 <= m < T)  ->  round((c[j]<<16) + m*slope[j]) >> 16
    tick n = (K-1)*T                             ->  c[K-1]   (the last knot, exactly)
    tick n = (K-1)*T + 1                         ->  0        (brake: OC1A disconnected, pin low)

so a profile yields ``(K-1)*T + 2`` writes; tick ``n`` happens ``n * tick`` after the first write
(the interrupt writes the value it computed on the previous tick first, so the latency from
interrupt to write is constant). Knot ``j`` is written exactly at tick ``j*T``. A negative duty
sets DIR (PD7) high and writes ``|duty|`` to OCR1A.

The deviation from the exact interpolation (:func:`exact`) is at most ``0.5 + |delta| * (T-1) *
|R/2**16 - 1/T|`` counts, <= 1 LSB for the knot steps that :func:`learned.deploy.table_format.validate`
accepts (``|delta| <= 913`` at ``T = 250``).
"""

from __future__ import annotations

import numpy as np

from sysid._errors import InputError

from learned.deploy.table_format import ProfileTable

__all__ = ["recip_q16", "play", "exact", "play_table", "duty_to_force", "tick_times", "nearest_index",
           "nearest_landing_index"]

_INT32 = (-(2**31), 2**31 - 1)


def recip_q16(ticks_per_knot: int) -> int:
    """``round(2**16 / T)`` exactly as the firmware computes it, ``(65536 + T // 2) // T``."""
    t = int(ticks_per_knot)
    if t < 1:
        raise InputError(f"ticks_per_knot: must be >= 1, got {ticks_per_knot!r}")
    return (65536 + t // 2) // t


def _row(counts_row: np.ndarray) -> np.ndarray:
    c = np.asarray(counts_row)
    if c.ndim != 1 or c.shape[0] < 2:
        raise InputError(f"counts_row: expected a 1-D array of >= 2 knots, got shape {c.shape}")
    if c.dtype.kind not in "iu":
        if c.dtype.kind != "f" or not np.all(np.isfinite(c)) or not np.all(c == np.round(c)):
            raise InputError("counts_row: must hold whole duty counts")
    c = c.astype(np.int64)
    if np.any(np.abs(c) > 32767):
        raise InputError("counts_row: |count| must be <= 32767 (int16 on the AVR)")
    return c


def play(counts_row: np.ndarray, ticks_per_knot: int = 250, count_max: int | None = None) -> np.ndarray:
    """Signed duty written by the firmware at every update tick while it plays one profile.

    Parameters
    ----------
    counts_row
        ``(K,)`` signed duty counts of the knots (``K >= 2``, ``|c| <= 32767``).
    ticks_per_knot
        ``T``, update ticks per knot interval (250 = 5 ms / 20 us).
    count_max
        The firmware's safety clamp, ``PROFILES_COUNT_MAX`` (``None``: no clamp).

    Returns
    -------
    numpy.ndarray
        ``((K-1)*T + 2,)`` int64: the duty of each write in the module's tick timeline, the last
        one the brake value 0.
    """
    c = _row(counts_row)
    t = int(ticks_per_knot)
    r = recip_q16(t)
    c0 = c[:-1, None]
    slope = (c[1:] - c[:-1])[:, None] * r  # int32 on the AVR
    m = np.arange(t, dtype=np.int64)[None, :]
    acc = (c0 << 16) + m * slope  # the accumulator after m additions
    if acc.min() + 0x8000 < _INT32[0] or acc.max() + 0x8000 > _INT32[1]:
        raise InputError("counts_row: the Q16 accumulator would overflow int32 on the AVR")
    duty = np.concatenate([((acc + 0x8000) >> 16).ravel(), c[-1:], np.zeros(1, dtype=np.int64)])
    if count_max is not None:
        duty = np.clip(duty, -int(count_max), int(count_max))
    return duty


def exact(counts_row: np.ndarray, ticks_per_knot: int = 250) -> np.ndarray:
    """Exact real-valued linear interpolation of the knots at the ticks of :func:`play`.

    Returns ``((K-1)*T + 2,)`` float64 (counts): ``c[j] + (c[j+1] - c[j]) * m / T`` at tick
    ``j*T + m``, then ``c[K-1]``, then the brake value 0.
    """
    c = _row(counts_row).astype(np.float64)
    t = int(ticks_per_knot)
    if t < 1:
        raise InputError(f"ticks_per_knot: must be >= 1, got {ticks_per_knot!r}")
    frac = np.arange(t, dtype=np.float64)[None, :] / t
    vals = c[:-1, None] + (c[1:] - c[:-1])[:, None] * frac
    return np.concatenate([vals.ravel(), c[-1:], [0.0]])


def play_table(table: ProfileTable) -> np.ndarray:
    """:func:`play` of every profile of ``table`` with its clamp: ``(N, (K-1)*T + 2)`` int64."""
    return np.stack([play(row, table.ticks_per_knot, table.count_max) for row in table.counts])


def tick_times(n_knots: int, ticks_per_knot: int = 250, tick_s: float = 20e-6) -> np.ndarray:
    """Time in s of each write of :func:`play` after the first: ``n * tick_s``, ``((K-1)*T + 2,)``."""
    return np.arange((int(n_knots) - 1) * int(ticks_per_knot) + 2) * float(tick_s)


def duty_to_force(duty: np.ndarray, newtons_per_count: float) -> np.ndarray:
    """Stall force in N of signed duty counts: ``duty * newtons_per_count``.

    This is the coil's force at rest; the back-EMF that lowers it in motion is part of the
    dynamic model's damping.
    """
    return np.asarray(duty, dtype=np.float64) * float(newtons_per_count)


def nearest_index(table: ProfileTable, omega_crad_s: int, t_10us: int) -> int:
    """Profile that the firmware's ``n <omega_crad_s> <t_10us>`` command plays.

    Minimises the integer ``(omega - target_omega)**2 + (t - target_t)**2`` over the stored targets
    (0.01 rad/s and 10 us units, so 1 rad/s weighs as much as 1 ms); ties go to the lowest index.
    """
    w = np.round(table.target_omega_rad_s * 100).astype(np.int64)
    tt = np.round(table.target_t_launch_s * 1e5).astype(np.int64)
    d = (w - int(omega_crad_s)) ** 2 + (tt - int(t_10us)) ** 2
    return int(np.argmin(d))


def nearest_landing_index(table: ProfileTable, range_mm: int, t_10us: int) -> int:
    """Profile that the firmware's ``L <range_mm> <t_10us>`` command plays (landing-keyed tables).

    Minimises the integer ``(10 * (range - target_range))**2 + (t - target_t_arrival)**2`` over the
    stored landing targets (mm and 10 us, so 1 cm weighs as much as 1 ms); ties go to the lowest index.
    """
    if table.key != "landing":
        raise InputError("L: the table is keyed by launch targets (use n)")
    r = np.round(table.target_range_m * 1e3).astype(np.int64)
    tt = np.round(table.target_t_arrival_s * 1e5).astype(np.int64)
    d = (10 * (r - int(range_mm))) ** 2 + (tt - int(t_10us)) ** 2
    return int(np.argmin(d))
