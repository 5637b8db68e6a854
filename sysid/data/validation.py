"""Validation of a trial table read by :func:`~sysid.data.table.read_table`, and the filling of its short gaps.

Checks (limits in :class:`Limits`):

* ``t_s`` is present in every row, strictly increasing (no duplicated time), and each step is
  one frame of the manifest's ``fps`` (relative tolerance ``fps_rtol``);
* no marker misses more than ``max_missing_fraction`` of the frames, and no interior gap is
  longer than ``max_gap_frames``;
* no marker jumps by more than ``max_jump_mm`` per frame (a tracking swap), ``theta_rad`` by no
  more than ``max_jump_rad`` per frame.

Short interior gaps are then filled by monotone cubic (PCHIP) interpolation in time, column by
column, and flagged in the boolean ``interpolated`` column; frames at the start or the end where
the leg's track (``arm`` or ``theta_rad``) is missing are trimmed; the femur's markers (``pivot``,
``base``, which do not move) are filled with their nearest tracked value there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from sysid.data.format import MARKERS, THETA_COLUMN, TIME_COLUMN
from sysid.data.table import Where

__all__ = ["Limits", "validate_table"]


@dataclass(frozen=True)
class Limits:
    """Validation limits of a trial table.

    Attributes
    ----------
    fps_rtol : float
        Allowed relative deviation of each time step from ``1 / fps`` (default 1 %).
    max_missing_fraction : float
        Largest fraction of frames a marker (or ``theta_rad``) may miss (default 0.10).
    max_gap_frames : int
        Longest interior gap that is interpolated, in frames (default 12, 2 ms at 6000 fps).
    max_jump_mm : float
        Largest marker displacement per frame [mm] (default 5 mm: the leg marker moves less
        than 1.5 mm per frame at 6000 fps); more is a tracking swap.
    max_jump_rad : float
        Largest change of ``theta_rad`` per frame [rad] (default 0.5).
    min_frames : int
        Fewest frames a usable trial has after trimming (default 60, 10 ms at 6000 fps).
    """

    fps_rtol: float = 0.01
    max_missing_fraction: float = 0.10
    max_gap_frames: int = 12
    max_jump_mm: float = 5.0
    max_jump_rad: float = 0.5
    min_frames: int = 60


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index ranges of the True runs of a boolean array."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _check_time(t: np.ndarray, fps: float, limits: Limits, where: Where) -> None:
    miss = ~np.isfinite(t)
    if miss.any():
        i = int(np.flatnonzero(miss)[0])
        raise where.error("t_s is missing" if np.isnan(t[i]) else f"t_s is not finite ({float(t[i])!r})", i, TIME_COLUMN)
    if len(t) < 2:
        return
    with np.errstate(over="ignore", invalid="ignore"):
        dt = np.diff(t)
    dup = dt == 0
    if dup.any():
        i = int(np.flatnonzero(dup)[0]) + 1
        raise where.error(f"duplicated time t_s = {float(t[i])!r} (same as {where.at(i - 1)})", i, TIME_COLUMN)
    back = ~(dt > 0)
    if back.any():
        i = int(np.flatnonzero(back)[0]) + 1
        raise where.error(f"time is not increasing (t_s = {float(t[i])!r} after {float(t[i - 1])!r})", i, TIME_COLUMN)
    step = 1.0 / fps
    med = float(np.median(dt))
    if abs(med / step - 1.0) > limits.fps_rtol:
        raise where.error(f"time step {med:.6g} s means {1.0 / med:.6g} fps, but {where.fps_source} says fps = {fps:g}",
                          column=TIME_COLUMN)
    off = np.abs(dt / step - 1.0) > limits.fps_rtol
    if off.any():
        i = int(np.flatnonzero(off)[0]) + 1
        raise where.error(f"time step {dt[i - 1]:.6g} s is not one frame (1/{fps:g} s = {step:.6g} s)", i, TIME_COLUMN)


def validate_table(df: pd.DataFrame, source: str, fps: float, limits: Limits, where: Where) -> tuple[pd.DataFrame, list[str]]:
    """Check a table read by :func:`~sysid.data.table.read_table`, fill its short gaps, trim its untracked ends.

    Parameters
    ----------
    df : pandas.DataFrame
        ``N`` rows: ``t_s`` [s] and the six marker columns [mm] (or ``theta_rad`` [rad]), float64,
        NaN where tracking is missing.
    source : {"markers", "theta"}
        Which columns ``df`` has.
    fps : float
        Camera frame rate [1/s]: every time step must be one frame.
    limits : Limits
        The validation limits.
    where : Where
        Names the table's lines (or rows) in the messages.

    Returns
    -------
    frame : pandas.DataFrame
        ``M <= N`` gap-free rows: the columns of ``df`` and ``interpolated`` (bool).
    flags : list of str
        What was done (``"interpolated 7 frames in 3 gaps"``, ``"trimmed 2 leading frames ..."``).

    Raises
    ------
    DatasetError
        The first check that fails (module notes), one line naming the file and line/row.
    """
    n = len(df)
    t = df[TIME_COLUMN].to_numpy()
    _check_time(t, fps, limits, where)
    if source == "markers":
        groups = {m: [f"{m}_x_mm", f"{m}_y_mm"] for m in MARKERS}
    else:
        groups = {"theta": [THETA_COLUMN]}
    values = {c: df[c].to_numpy(copy=True) for cols in groups.values() for c in cols}
    for c, v in values.items():
        bad = np.isinf(v)
        if bad.any():
            raise where.error(f"value is not finite ({float(v[np.flatnonzero(bad)[0]])!r})", int(np.flatnonzero(bad)[0]), c)
    flags: list[str] = []
    missing = {g: np.isnan(np.stack([values[c] for c in cols])).any(axis=0) for g, cols in groups.items()}
    label = {g: (f"the {g} marker" if source == "markers" else THETA_COLUMN) for g in groups}
    for g, miss in missing.items():
        k = int(miss.sum())
        if k > limits.max_missing_fraction * n or k == n:
            raise where.error(f"too many missing frames: {label[g]} is missing in {k} of {n} frames "
                              f"({100.0 * k / n:.1f} %, limit {100.0 * limits.max_missing_fraction:g} %)")
    # interior gaps and jumps
    for g, miss in missing.items():
        runs = _runs(miss)
        for a, b in runs:
            if a == 0 or b == n - 1:
                continue
            if b - a + 1 > limits.max_gap_frames:
                raise where.error(f"gap of {b - a + 1} frames ({1e3 * (b - a + 1) / fps:.3g} ms) in {label[g]} "
                                  f"at {where.span(a, b)} (limit {limits.max_gap_frames} frames)")
        ok = np.flatnonzero(~miss)
        if ok.size < 2:
            continue
        frames = np.diff(ok)
        if source == "markers":
            x, y = values[groups[g][0]][ok], values[groups[g][1]][ok]
            with np.errstate(over="ignore", invalid="ignore"):
                step = np.hypot(np.diff(x), np.diff(y)) / frames
            lim, unit = limits.max_jump_mm, "mm"
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                step = np.abs(np.diff(values[THETA_COLUMN][ok])) / frames
            lim, unit = limits.max_jump_rad, "rad"
        jump = ~(step <= lim)
        if jump.any():
            j = int(np.flatnonzero(jump)[0])
            i = int(ok[j + 1])
            per = f" per frame over {int(frames[j])} frames" if frames[j] > 1 else " in one frame"
            raise where.error(f"{label[g]} jumps {step[j] * frames[j]:.4g} {unit}{per} "
                              f"(limit {lim:g} {unit} per frame; a tracking swap?)", i)
    # trim the ends where the leg's track is missing
    leg = "arm" if source == "markers" else "theta"
    ok_leg = np.flatnonzero(~missing[leg])
    i0, i1 = int(ok_leg[0]), int(ok_leg[-1])
    if i0 > 0:
        flags.append(f"trimmed {i0} leading frame{'s' if i0 > 1 else ''} ({label[leg]} not tracked)")
    if i1 < n - 1:
        flags.append(f"trimmed {n - 1 - i1} trailing frame{'s' if n - 1 - i1 > 1 else ''} ({label[leg]} not tracked)")
    keep = slice(i0, i1 + 1)
    t = t[keep]
    m = len(t)
    if m < limits.min_frames:
        raise where.error(f"only {m} usable frames (at least {limits.min_frames} needed)")
    interp = np.zeros(m, dtype=bool)
    n_gaps = 0
    out = {TIME_COLUMN: t}
    for g, cols in groups.items():
        miss = missing[g][keep]
        if miss.any():
            interp |= miss
            n_gaps += sum(1 for a, b in _runs(miss) if a > 0 and b < m - 1)
            ok = np.flatnonzero(~miss)
            for c in cols:
                v = values[c][keep]
                if ok.size >= 2:
                    from scipy.interpolate import PchipInterpolator

                    filled = PchipInterpolator(t[ok], v[ok], extrapolate=False)(t)
                else:
                    filled = np.full(m, v[ok[0]])
                # the femur's markers do not move: ends are held at the nearest tracked value
                filled = np.where(np.isnan(filled) & (np.arange(m) < ok[0]), v[ok[0]], filled)
                filled = np.where(np.isnan(filled) & (np.arange(m) > ok[-1]), v[ok[-1]], filled)
                out[c] = np.where(miss, filled, v)
        else:
            for c in cols:
                out[c] = values[c][keep]
    if interp.any():
        flags.append(f"interpolated {int(interp.sum())} frame{'s' if interp.sum() > 1 else ''} "
                     f"in {n_gaps} gap{'s' if n_gaps != 1 else ''}")
    frame = pd.DataFrame(out)
    frame["interpolated"] = interp
    return frame, flags
