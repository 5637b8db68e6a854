"""Is this recording the right way round? Orientation, marker order and scale checks of a trial.

A recording in image coordinates (y down) read as y up is mirrored; so is one whose base and arm
markers were swapped: in both the leg angle runs the wrong way, ``theta -> -theta`` (the angle
from the base marker to the arm marker changes sign). Such a trial never launches forwards, and
without a check it would read as "stuck: no launch". A recording in metres labelled millimetres
puts every marker within a millimetre of the pivot.

:func:`check_orientation` looks at a trial's marker frames before any processing and returns a
one-line reason when the recording cannot be the catapult as the dataset format defines it
(``datasets/README.md``: theta counter-clockwise from the base to the arm marker, x right, y up,
millimetres), or ``None``. The loader skips such a trial with that reason (it does not guess a
correction: a mirror and a marker swap look the same, and the fix belongs in the import, e.g.
``python -m sysid.import_tracks --y-down``).

The tests, with the thresholds of :class:`OrientationLimits`:

* **direction**: the leg's largest excursion from its rest angle must be an increase of theta; a
  decrease by more than ``min_stroke_rad`` is a mirrored recording or swapped base/arm markers;
* **rest angle** (when the expected ``theta0`` is given): the rest angle (median of the first
  ``rest_frames``) within ``rest_tol_rad`` of it; if ``-rest`` is, the recording is mirrored;
* **scale**: the median pivot-arm distance between ``min_arm_mm`` and ``max_arm_mm``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import pandas as pd

__all__ = ["OrientationLimits", "check_orientation", "marker_theta"]


@dataclass(frozen=True)
class OrientationLimits:
    """Thresholds of :func:`check_orientation` (angles [rad], lengths [mm])."""

    min_stroke_rad: float = 0.3
    rest_frames: int = 30
    rest_tol_rad: float = 0.35
    min_arm_mm: float = 2.0
    max_arm_mm: float = 2000.0


def marker_theta(frames: pd.DataFrame) -> np.ndarray:
    """theta [rad] of each frame: the signed angle at the pivot from the base to the arm marker, unwrapped.

    NaN where a marker is missing (the unwrapping skips those frames).
    """
    b = (frames["base_x_mm"] - frames["pivot_x_mm"]).to_numpy() + 1j * (frames["base_y_mm"] - frames["pivot_y_mm"]).to_numpy()
    a = (frames["arm_x_mm"] - frames["pivot_x_mm"]).to_numpy() + 1j * (frames["arm_y_mm"] - frames["pivot_y_mm"]).to_numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        th = np.angle(a / b)
    ok = np.isfinite(th)
    out = np.full(th.shape, np.nan)
    out[ok] = np.unwrap(th[ok])
    return out


def check_orientation(frames: pd.DataFrame, theta0: Optional[float] = None,
                      limits: OrientationLimits = OrientationLimits()) -> Optional[str]:
    """A one-line reason why ``frames`` (marker columns [mm]) is not the catapult the right way round, or ``None``.

    Frames with ``theta_rad`` instead of markers are checked for direction and rest angle only.
    """
    if "theta_rad" in frames.columns and "arm_x_mm" not in frames.columns:
        th = frames["theta_rad"].to_numpy(dtype=float)
    else:
        arm = np.hypot(frames["arm_x_mm"] - frames["pivot_x_mm"], frames["arm_y_mm"] - frames["pivot_y_mm"]).to_numpy()
        r = float(np.nanmedian(arm)) if np.isfinite(arm).any() else float("nan")
        if np.isfinite(r) and r < limits.min_arm_mm:
            return (f"the arm marker lies {r:.3g} mm from the pivot (at least {limits.min_arm_mm:g} mm expected): "
                    "positions in metres (or another unit) labelled millimetres?")
        if np.isfinite(r) and r > limits.max_arm_mm:
            return (f"the arm marker lies {r:.4g} mm from the pivot (at most {limits.max_arm_mm:g} mm expected): "
                    "positions in micrometres or pixels labelled millimetres?")
        th = marker_theta(frames)
    ok = np.isfinite(th)
    if ok.sum() < 2:
        return None
    th = th[ok]
    rest = float(np.median(th[: limits.rest_frames]))
    dev = th - rest
    k = int(np.argmax(np.abs(dev)))
    if dev[k] < -limits.min_stroke_rad:
        return (f"the leg angle decreases over the stroke (by {-dev[k]:.2f} rad from its rest at {rest:.3f} rad): "
                "a mirrored recording (image coordinates, y down, read as y up?) or swapped base/arm markers")
    if theta0 is not None:
        wrapped = (rest - theta0 + np.pi) % (2 * np.pi) - np.pi
        if abs(wrapped) > limits.rest_tol_rad:
            mirrored = abs((-rest - theta0 + np.pi) % (2 * np.pi) - np.pi) <= limits.rest_tol_rad
            cause = ("a mirrored recording (y down read as y up?) or swapped base/arm markers" if mirrored else
                     "markers not on the femur and leg axes, or another rig's theta0?")
            return f"the leg rests at {rest:.3f} rad, not near theta0 = {theta0:.3f} rad: {cause}"
    return None
