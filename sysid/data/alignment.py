"""The launched trials of one profile on a common time axis: alignment, envelope, inter-trial spread.

:func:`align_trials` takes the processed trials of one profile
(:class:`~sysid.data.preprocess.Kinematics`) and aligns the launched ones on the time they cross
the mid-stroke angle (halfway between rest and launch angle; precise to a few microseconds
because the leg is fast there), with the time axis shifted so that 0 is their mean motion onset.
On a common grid this gives the envelope of the trials (the paper's Fig. 6 c "Exp",
:meth:`AlignedProfile.envelope`) and the inter-trial spread (:class:`Spread`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sysid.data.format import DatasetError
from sysid.data.preprocess import Kinematics, PreprocessConfig, smooth

__all__ = ["AlignedProfile", "Spread", "align_trials"]


@dataclass(frozen=True)
class Spread:
    """Inter-trial spread of one profile (ranges across trials: max minus min).

    Attributes
    ----------
    theta_rad : float
        Largest range of theta over the launch phase [rad].
    theta_dot_rad_s : float
        Largest range of theta_dot over the launch phase [rad/s].
    omega_launch_rad_s, theta_launch_rad, t_launch_s : float
        Ranges of the launch rate [rad/s], angle [rad] and (aligned) time [s].
    window_s : tuple of float
        The launch phase ``(0, t_end)`` on the aligned time axis [s]: from the mean onset to the
        earliest aligned launch less half a Savitzky-Golay window (the rate there is not yet
        smoothed across the launch kink).
    """

    theta_rad: float
    theta_dot_rad_s: float
    omega_launch_rad_s: float
    theta_launch_rad: float
    t_launch_s: float
    window_s: tuple[float, float]


@dataclass(frozen=True, eq=False)
class AlignedProfile:
    """The launched trials of one profile on a common time axis (0 = their mean motion onset).

    Attributes
    ----------
    profile_id : str
    trial_ids : tuple of str
        The aligned (launched) trials.
    excluded : tuple of (str, str)
        ``(trial_id, status)`` of trials not aligned (stuck, no launch).
    t_s : ndarray, shape (M,)
        Aligned time [s].
    theta_rad, theta_dot_rad_s : ndarray, shape (n, M)
        Each aligned trial resampled on ``t_s`` (linear interpolation).
    shift_s : ndarray, shape (n,)
        Aligned time = camera time - ``shift_s``.
    t_launch_s, omega_launch_rad_s, theta_launch_rad : ndarray, shape (n,)
        Launch time on the aligned axis [s], rate [rad/s] and angle [rad].
    t_onset_s : ndarray, shape (n,)
        Onsets on the aligned axis [s] (mean 0).
    savgol_half_window_s : float
        Half of the differentiator window [s].
    """

    profile_id: str
    trial_ids: tuple[str, ...]
    excluded: tuple[tuple[str, str], ...]
    t_s: np.ndarray
    theta_rad: np.ndarray
    theta_dot_rad_s: np.ndarray
    shift_s: np.ndarray
    t_launch_s: np.ndarray
    omega_launch_rad_s: np.ndarray
    theta_launch_rad: np.ndarray
    t_onset_s: np.ndarray
    savgol_half_window_s: float = 0.002

    @property
    def n_trials(self) -> int:
        return len(self.trial_ids)

    def envelope(self) -> pd.DataFrame:
        """Envelope of the trials on the aligned axis (the paper's Fig. 6 c "Exp").

        Returns
        -------
        pandas.DataFrame
            ``t_s`` and, for ``theta`` [rad] and ``theta_dot`` [rad/s], ``_min``, ``_max`` and
            ``_mean`` across the trials; ``M`` rows.
        """
        th, om = self.theta_rad, self.theta_dot_rad_s
        if self.n_trials == 0:
            return pd.DataFrame(columns=["t_s", "theta_min", "theta_max", "theta_mean", "theta_dot_min",
                                         "theta_dot_max", "theta_dot_mean"])
        return pd.DataFrame({
            "t_s": self.t_s,
            "theta_min": th.min(axis=0), "theta_max": th.max(axis=0), "theta_mean": th.mean(axis=0),
            "theta_dot_min": om.min(axis=0), "theta_dot_max": om.max(axis=0), "theta_dot_mean": om.mean(axis=0),
        })

    def spread(self) -> Spread:
        """Inter-trial spread over the launch phase (:class:`Spread`); zeros for fewer than 2 trials."""
        if self.n_trials < 2:
            return Spread(0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0))
        t_end = float(self.t_launch_s.min()) - self.savgol_half_window_s
        sel = (self.t_s >= 0.0) & (self.t_s <= t_end)
        if not sel.any():
            sel = np.ones_like(self.t_s, dtype=bool)
        th = self.theta_rad[:, sel]
        om = self.theta_dot_rad_s[:, sel]
        rng = lambda a: float(np.max(a) - np.min(a))  # noqa: E731
        return Spread(theta_rad=float((th.max(0) - th.min(0)).max()), theta_dot_rad_s=float((om.max(0) - om.min(0)).max()),
                      omega_launch_rad_s=rng(self.omega_launch_rad_s), theta_launch_rad=rng(self.theta_launch_rad),
                      t_launch_s=rng(self.t_launch_s), window_s=(0.0, t_end))


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, i0: int) -> float:
    above = np.flatnonzero(y[i0:] >= level)
    if above.size == 0:
        return math.nan
    i = i0 + int(above[0])
    if i == 0:
        return float(t[0])
    a, b = y[i - 1], y[i]
    frac = (level - a) / (b - a) if b != a else 1.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def align_trials(kinematics: Sequence[Kinematics], config: PreprocessConfig = PreprocessConfig()) -> AlignedProfile:
    """Align the launched trials of one profile (module notes).

    Parameters
    ----------
    kinematics
        Processed trials of one profile (all with the same ``fps``).

    Returns
    -------
    AlignedProfile

    Raises
    ------
    DatasetError
        Trials of different profiles or frame rates.
    """
    kin = list(kinematics)
    if not kin:
        raise DatasetError("align_trials: no trials")
    pids = {k.profile_id for k in kin}
    if len(pids) > 1:
        raise DatasetError(f"align_trials: trials of several profiles ({', '.join(sorted(pids))})")
    fps = {k.fps for k in kin}
    if len(fps) > 1:
        raise DatasetError(f"align_trials: trials at different frame rates ({', '.join(f'{f:g}' for f in sorted(fps))})")
    fps_v = kin[0].fps
    half_w = 0.5 * (config.window_frames(fps_v) - 1) / fps_v
    used = [k for k in kin if k.launched]
    excluded = tuple((k.trial_id, k.status) for k in kin if not k.launched)
    empty = np.zeros((0,))
    if not used:
        return AlignedProfile(kin[0].profile_id, (), excluded, empty, np.zeros((0, 0)), np.zeros((0, 0)), empty, empty,
                              empty, empty, empty, half_w)
    mids = [k.theta_rest_rad + 0.5 * (k.theta_launch_rad - k.theta_rest_rad) for k in used]
    level = float(np.median(mids))
    cross = []
    for k in used:
        sm = smooth(k.theta_rad, k.fps, config)
        i0 = int(np.searchsorted(k.t_s, k.t_onset_s))
        c = _first_crossing(k.t_s, sm, level, max(0, i0 - 1))
        cross.append(c if math.isfinite(c) else k.t_onset_s)
    cross = np.asarray(cross)
    onsets = np.asarray([k.t_onset_s for k in used])
    shift = cross - float(np.mean(cross - onsets))
    starts = [k.t_s[0] - s for k, s in zip(used, shift)]
    ends = [k.t_s[-1] - s for k, s in zip(used, shift)]
    lo, hi = max(starts), min(ends)
    dt = 1.0 / fps_v
    m = max(1, int(math.floor((hi - lo) / dt + 1e-9)) + 1)
    grid = lo + dt * np.arange(m)
    th = np.stack([np.interp(grid, k.t_s - s, k.theta_rad) for k, s in zip(used, shift)])
    om = np.stack([np.interp(grid, k.t_s - s, k.theta_dot_rad_s) for k, s in zip(used, shift)])
    return AlignedProfile(
        profile_id=used[0].profile_id, trial_ids=tuple(k.trial_id for k in used), excluded=excluded, t_s=grid,
        theta_rad=th, theta_dot_rad_s=om, shift_s=shift,
        t_launch_s=np.asarray([k.t_launch_s for k in used]) - shift,
        omega_launch_rad_s=np.asarray([k.omega_launch_rad_s for k in used]),
        theta_launch_rad=np.asarray([k.theta_launch_rad for k in used]),
        t_onset_s=onsets - shift, savgol_half_window_s=half_w,
    )
