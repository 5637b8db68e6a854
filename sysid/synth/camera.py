"""The rig's camera: the true leg angle at the frames, and the tracked markers with noise and dropouts.

* Between the simulator's dense points (~1 ms apart) theta is interpolated by a cubic Hermite
  spline with theta_dot as its derivative (:class:`scipy.interpolate.CubicHermiteSpline`).
* After launch (the simulator stops there) the unloaded arm follows the rig's post-launch
  behaviour (:mod:`sysid.synth.post_launch`; by default it keeps turning at its launch rate and
  decelerates uniformly to rest at ``theta_max``); a trial that never launches holds its last
  simulated angle; before the command the leg rests at ``theta0``.
* Markers (:func:`marker_table`): the pivot at the knee, the base marker on the femur axis at
  ``r_base_mm``, the arm marker on the leg axis at ``r_arm_mm``, in an image frame rotated by
  ``rot`` and offset by ``pivot``; Gaussian noise and tracking gaps (more often on the arm
  marker while it moves fast: motion blur).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from sysid.data.format import MARKER_COLUMNS, TIME_COLUMN
from sysid.synth.post_launch import GentleStop, PostLaunch
from sysid.synth.settings import RigSettings

__all__ = ["dense_theta", "theta_at", "marker_table"]


def dense_theta(row: dict[str, np.ndarray]):
    """Strictly increasing ``(t, theta, theta_dot)`` of a dense trajectory row (last point wins at a repeated time)."""
    t, th, om = row["t"], row["theta"], row["theta_dot"]
    keep = np.append(np.diff(t) > 0, True)
    return t[keep], th[keep], om[keep]


def theta_at(t: np.ndarray, dense: tuple, theta0: float, theta_max: float, launched: bool,
             decel_min: float, post: PostLaunch = GentleStop()) -> np.ndarray:
    """True leg angle [rad] at simulation times ``t`` [s] (0 = command start), shape ``(N,)``.

    After the last dense point of a launched trial (the launch) the angle is ``post``'s
    (:mod:`sysid.synth.post_launch`; ``decel_min`` [rad/s^2] is :class:`GentleStop`'s smallest
    deceleration).
    """
    from scipy.interpolate import CubicHermiteSpline

    td, thd, omd = dense
    out = np.full(t.shape, float(theta0))
    if td.size >= 2:
        spline = CubicHermiteSpline(td, thd, omd)
        inside = (t >= td[0]) & (t <= td[-1])
        out[inside] = spline(t[inside])
    elif td.size == 1:
        out[:] = thd[0]
    after = t > td[-1]
    tl, thl, oml = float(td[-1]), float(thd[-1]), float(omd[-1])
    if not launched or oml <= 0 or thl >= theta_max:
        out[after] = thl
        return out
    out[after] = post.angle(t[after] - tl, thl, oml, theta_max, decel_min)
    return out


def marker_table(theta: np.ndarray, t_cam: np.ndarray, rot: float, pivot: np.ndarray, settings: RigSettings,
                  rng: np.random.Generator, omega: np.ndarray) -> pd.DataFrame:
    """Image-plane markers [mm] with noise and dropouts."""
    n = theta.size
    c, s = math.cos(rot), math.sin(rot)
    R = np.array([[c, -s], [s, c]])
    femur = {
        "pivot": np.zeros((n, 2)),
        "base": np.tile([settings.r_base_mm, 0.0], (n, 1)),
        "arm": settings.r_arm_mm * np.stack([np.cos(theta), np.sin(theta)], axis=1),
    }
    cols = {TIME_COLUMN: t_cam}
    duration = n / settings.fps
    lo, hi = settings.dropout_frames
    for k, (name, pts) in enumerate(femur.items()):
        img = pts @ R.T + pivot[None, :] + rng.normal(0.0, settings.noise_mm, size=(n, 2))
        n_gaps = int(rng.poisson(settings.dropouts_per_s[k] * duration))
        weight = np.ones(n) if name != "arm" else 1.0 + np.abs(omega) / 30.0   # motion blur
        weight = weight / weight.sum()
        starts = rng.choice(n, size=n_gaps, p=weight) if n_gaps else np.zeros(0, dtype=int)
        lengths = rng.integers(lo, hi + 1, size=n_gaps)
        miss = np.zeros(n, dtype=bool)
        for a, L in zip(starts.tolist(), lengths.tolist()):
            miss[a:a + L] = True
        img[miss] = np.nan
        cols[f"{name}_x_mm"] = img[:, 0]
        cols[f"{name}_y_mm"] = img[:, 1]
    return pd.DataFrame(cols, columns=[TIME_COLUMN, *MARKER_COLUMNS])

