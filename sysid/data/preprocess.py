"""From tracked markers to the leg's motion: theta(t), theta_dot(t), onset, launch, alignment, envelope.

The pipeline for one trial (:func:`process_trial`, a :class:`~sysid.data.dataset.Trial` in, a
:class:`Kinematics` out):

1. **theta from markers** (:func:`theta_from_markers`): the signed angle at the pivot from the
   base marker (on the femur axis) to the arm marker (on the leg axis), counter-clockwise
   positive, unwrapped in time (docs/physics.md, "Recordings"). The femur is clamped, so the
   pivot and base positions are taken as the per-trial median of their tracks (default
   ``femur="median"``): the knee marker's frame-to-frame jitter then does not enter theta at all.
   ``femur=N`` uses a centred running median over ``N`` frames instead (a femur that drifts), and
   ``femur="frame"`` the raw per-frame positions.
2. **theta_dot** (:func:`rate`): Savitzky-Golay differentiator (Savitzky & Golay 1964,
   ``scipy.signal.savgol_filter``), a cubic fitted over a sliding window of ``savgol_window_s``
   (default 4 ms: 25 frames at 6000 fps) and differentiated at the window centre. At 6000 fps
   and ~1e-3 rad of angle noise per frame its noise is well under 1 rad/s, while it smooths a
   launch kink only over +-2 ms.
3. **motion onset** (:func:`detect_onset`): the rest angle is the median of the first
   ``rest_window_s`` (the command starts at least ~5 ms into the recording); the onset is the
   first time the smoothed angle exceeds the rest angle by ``max(onset_sigmas * noise,
   onset_min_rad)`` and stays above it, linearly interpolated between frames. It lags the true
   start of motion by the time needed to turn by that threshold (about 1-3 ms).
4. **launch** (:func:`detect_launch`, the detector is :mod:`sysid.data.launch`): the model's
   launch rule is the first time theta_ddot <= 0 once the leg moves, so the data's launch is the
   first significant downward kink of the rate after the onset (a jump of theta_ddot, found at
   2, 4 and 8 ms scales against the angle noise estimated from the data), and the launch rate is
   read from a two-segment fit around it: still accelerating before the knot (a cubic theta_ddot
   over 20 ms: the acceleration falls ever faster into the launch), not speeding up after it,
   with the post-launch part as long as a constant deceleration explains (an arm
   stopped within a millisecond by its line or end stop leaves only a few frames). Nothing else is
   assumed about what the arm does after launch (stopped hard, bouncing, swinging free or
   decelerating gently), so that a sharp kink is read as well as a gentle one; braked (mid-stroke)
   launches at a few rad/s are found by the long scales, and a slow creep without a kink is no
   launch. On the virtual rig (1.1e-3 rad of angle noise) 95-100 % of the full strokes read within
   1 rad/s whatever the arm does after launch (``tests/test_launch_detection.py``).
5. A trial whose leg never leaves its rest angle is ``stuck`` (a stuck release: valid data, not
   an error); one that moves but does not decelerate before the recording ends is
   ``no_launch``.

The per-profile alignment of the processed trials, their envelope and spread, is
:mod:`sysid.data.alignment`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np
import pandas as pd
from scipy.signal import savgol_filter

from sysid.data.dataset import Trial
from sysid.data.format import DatasetError
from sysid.data.launch import LaunchSettings, find_launch

__all__ = [
    "PreprocessConfig",
    "Kinematics",
    "theta_from_markers",
    "rate",
    "noise_std",
    "rate_noise_std",
    "detect_onset",
    "detect_launch",
    "process_trial",
    "process_trials",
    "smooth",
    "STATUS",
]

#: Status of a processed trial.
STATUS = ("launched", "stuck", "no_launch")


@dataclass(frozen=True)
class PreprocessConfig:
    """Settings of the preprocessing pipeline (module notes).

    Attributes
    ----------
    femur : str or int
        How the femur's markers enter theta: ``"median"`` (default), ``"frame"``, or a running
        median window in frames.
    savgol_window_s : float
        Savitzky-Golay window [s] (rounded to an odd number of frames).
    savgol_polyorder : int
        Savitzky-Golay polynomial order.
    rest_window_s : float
        Initial stretch [s] whose median angle is the rest angle.
    onset_sigmas : float
        Onset threshold in units of the angle noise.
    onset_min_rad : float
        Smallest onset threshold [rad].
    onset_persist_frames : int
        The angle must stay above the threshold this many frames.
    launch_z : float
        Significance of the kink that makes a launch [standard errors] (:mod:`sysid.data.launch`).
    launch_scales_s : tuple of float
        Half-widths [s] of the kink fits.
    launch_min_rate_rad_s : float
        Smallest rate [rad/s] at which a kink counts as a launch.
    launch_min_jump_rad_s2 : float
        Smallest drop of theta_ddot [rad/s^2] at a launch kink.
    launch_pre_s, launch_post_s : float
        Pre-launch part, and the longest post-launch part [s], of the two-segment fit.
    launch_pre_degree : int
        Degree of the pre-launch theta_ddot polynomial in the two-segment fit.
    launch_search_s : float
        Half-width [s] of the knot scan around the detected kink.
    """

    femur: Union[str, int] = "median"
    savgol_window_s: float = 0.004
    savgol_polyorder: int = 3
    rest_window_s: float = 0.004
    onset_sigmas: float = 8.0
    onset_min_rad: float = 0.005
    onset_persist_frames: int = 6
    launch_z: float = 8.0
    launch_scales_s: tuple[float, ...] = (0.002, 0.004, 0.008)
    launch_min_rate_rad_s: float = 1.0
    launch_min_jump_rad_s2: float = 300.0
    launch_pre_s: float = 0.020
    launch_pre_degree: int = 3
    launch_post_s: float = 0.006
    launch_search_s: float = 0.001

    def launch_settings(self) -> LaunchSettings:
        """The launch detector's settings (:class:`sysid.data.launch.LaunchSettings`)."""
        return LaunchSettings(z=self.launch_z, scales_s=tuple(self.launch_scales_s),
                              min_rate_rad_s=self.launch_min_rate_rad_s,
                              min_jump_rad_s2=self.launch_min_jump_rad_s2, pre_s=self.launch_pre_s,
                              pre_degree=self.launch_pre_degree, post_s=self.launch_post_s,
                              search_s=self.launch_search_s)

    def window_frames(self, fps: float) -> int:
        """Savitzky-Golay window in frames at ``fps`` (odd, > polyorder)."""
        w = int(round(self.savgol_window_s * fps))
        w = max(w, self.savgol_polyorder + 2)
        return w if w % 2 == 1 else w + 1


@dataclass(frozen=True, eq=False)
class Kinematics:
    """The leg's motion in one trial.

    Attributes
    ----------
    trial_id, profile_id : str
    fps : float
        Frame rate [1/s].
    t_s : ndarray, shape (N,)
        Camera time [s].
    theta_rad : ndarray, shape (N,)
        Leg angle [rad] (raw, unsmoothed).
    theta_dot_rad_s : ndarray, shape (N,)
        Savitzky-Golay rate [rad/s].
    interpolated : ndarray of bool, shape (N,)
        Frames the loader filled in.
    theta_rest_rad : float
        Rest angle before the command [rad].
    noise_rad : float
        Estimated angle noise (standard deviation per frame) [rad].
    t_onset_s : float
        Motion onset, camera time [s] (NaN for a stuck trial).
    t_launch_s, omega_launch_rad_s, theta_launch_rad : float
        Launch time [s] (camera time), rate [rad/s] and angle [rad]; NaN unless launched.
    status : str
        ``"launched"``, ``"stuck"`` (never left the rest angle) or ``"no_launch"`` (moving
        at the end of the recording).
    """

    trial_id: str
    profile_id: str
    fps: float
    t_s: np.ndarray
    theta_rad: np.ndarray
    theta_dot_rad_s: np.ndarray
    interpolated: np.ndarray
    theta_rest_rad: float
    noise_rad: float
    t_onset_s: float
    t_launch_s: float
    omega_launch_rad_s: float
    theta_launch_rad: float
    status: str

    @property
    def launched(self) -> bool:
        return self.status == "launched"

    def frame(self) -> pd.DataFrame:
        """``t_s, theta_rad, theta_dot_rad_s, interpolated`` as a DataFrame."""
        return pd.DataFrame({"t_s": self.t_s, "theta_rad": self.theta_rad, "theta_dot_rad_s": self.theta_dot_rad_s,
                             "interpolated": self.interpolated})

    def events(self) -> dict:
        """Scalar results as a dict (for tables)."""
        return {"trial_id": self.trial_id, "profile_id": self.profile_id, "status": self.status,
                "theta_rest_rad": self.theta_rest_rad, "noise_rad": self.noise_rad, "t_onset_s": self.t_onset_s,
                "t_launch_s": self.t_launch_s, "omega_launch_rad_s": self.omega_launch_rad_s,
                "theta_launch_rad": self.theta_launch_rad}


# ============================================================================ theta
def _running_median(x: np.ndarray, window: int) -> np.ndarray:
    return pd.Series(x).rolling(window, center=True, min_periods=1).median().to_numpy()


def theta_from_markers(pivot: np.ndarray, base: np.ndarray, arm: np.ndarray, *,
                       femur: Union[str, int] = "median") -> np.ndarray:
    """Leg angle from the tracked markers.

    Parameters
    ----------
    pivot, base, arm : ndarray, shape (N, 2)
        Image-plane positions [mm] of the knee, the femur marker and the leg marker.
    femur : {"median", "frame"} or int
        ``"median"``: the femur is fixed, use the median pivot and base positions (robust to
        pivot jitter); ``"frame"``: per-frame positions; an int: a centred running median over
        that many frames.

    Returns
    -------
    ndarray, shape (N,)
        ``theta`` [rad]: the counter-clockwise angle at the pivot from the base marker to the arm
        marker, ``atan2(u x v, u . v)`` with ``u = base - pivot``, ``v = arm - pivot``, unwrapped
        in time (the first frame in ``(-pi, pi]``). Rotating or shifting the image frame does not
        change it.
    """
    pivot, base, arm = (np.asarray(a, dtype=float) for a in (pivot, base, arm))
    if femur == "median":
        pv = np.median(pivot, axis=0)[None, :]
        bs = np.median(base, axis=0)[None, :]
    elif femur == "frame":
        pv, bs = pivot, base
    elif isinstance(femur, (int, np.integer)) and femur >= 1:
        pv = np.stack([_running_median(pivot[:, k], int(femur)) for k in range(2)], axis=1)
        bs = np.stack([_running_median(base[:, k], int(femur)) for k in range(2)], axis=1)
    else:
        raise ValueError(f"theta_from_markers: femur must be 'median', 'frame' or a window in frames, got {femur!r}")
    u = bs - pv
    v = arm - pv
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    return np.unwrap(np.arctan2(cross, dot))


def rate(theta: np.ndarray, fps: float, config: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """Savitzky-Golay derivative of ``theta`` [rad], shape ``(N,)``, sampled at ``fps`` [1/s] -> [rad/s]."""
    w = config.window_frames(fps)
    if len(theta) < w:
        raise DatasetError(f"rate: {len(theta)} frames are fewer than the Savitzky-Golay window ({w})")
    return savgol_filter(theta, w, config.savgol_polyorder, deriv=1, delta=1.0 / fps, mode="interp")


def noise_std(theta: np.ndarray) -> float:
    """Robust per-frame noise of ``theta`` [rad]: ``1.4826 MAD(second differences) / sqrt(6)``.

    Second differences cancel the smooth motion (at 6000 fps ``theta_ddot dt^2`` is ~1e-4 rad), and
    white noise of variance ``s^2`` gives second differences of variance ``6 s^2``.
    """
    d2 = np.diff(theta, 2)
    if d2.size == 0:
        return 0.0
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / math.sqrt(6.0))


def rate_noise_std(noise: float, fps: float, config: PreprocessConfig = PreprocessConfig()) -> float:
    """Standard deviation [rad/s] of :func:`rate` for white angle noise ``noise`` [rad]: ``noise fps ||h||``,
    ``h`` the Savitzky-Golay derivative coefficients (about 0.46 rad/s for 1.1e-3 rad at 6000 fps)."""
    from scipy.signal import savgol_coeffs

    h = savgol_coeffs(config.window_frames(fps), config.savgol_polyorder, deriv=1)
    return float(noise * fps * np.linalg.norm(h))


def smooth(theta: np.ndarray, fps: float, config: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """Savitzky-Golay smoothing of ``theta`` [rad], shape ``(N,)``, sampled at ``fps`` [1/s] (same window as :func:`rate`)."""
    return savgol_filter(theta, config.window_frames(fps), config.savgol_polyorder, mode="interp")


def detect_onset(t: np.ndarray, theta: np.ndarray, fps: float, noise: float,
                 config: PreprocessConfig = PreprocessConfig()) -> tuple[float, int, float]:
    """Motion onset.

    Parameters
    ----------
    t, theta : ndarray, shape (N,)
        Time [s] and angle [rad].
    fps : float
        Frame rate [1/s].
    noise : float
        Angle noise [rad] (:func:`noise_std`).

    Returns
    -------
    t_onset : float
        Onset time [s], NaN if the leg never moves.
    i_onset : int
        First frame at or after the onset (-1 if none).
    theta_rest : float
        Rest angle [rad].
    """
    n_rest = max(3, int(round(config.rest_window_s * fps)))
    rest = float(np.median(theta[:n_rest]))
    thr = max(config.onset_sigmas * noise, config.onset_min_rad)
    sm = smooth(theta, fps, config) - rest
    above = sm > thr
    k = config.onset_persist_frames
    if k > 1 and above.size >= k:
        run = np.convolve(above.astype(np.int32), np.ones(k, dtype=np.int32), mode="full")[k - 1:]
        ok = run[: above.size] == np.minimum(k, above.size - np.arange(above.size))
        cand = np.flatnonzero(above & ok)
    else:
        cand = np.flatnonzero(above)
    cand = cand[cand >= n_rest // 2]
    if cand.size == 0:
        return math.nan, -1, rest
    i = int(cand[0])
    if i == 0:
        return float(t[0]), 0, rest
    a, b = sm[i - 1], sm[i]
    frac = (thr - a) / (b - a) if b != a else 1.0
    return float(t[i - 1] + min(max(frac, 0.0), 1.0) * (t[i] - t[i - 1])), i, rest


def detect_launch(t: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, i_onset: int, fps: float,
                  config: PreprocessConfig = PreprocessConfig(), noise: float = 0.0,
                  usable: Optional[np.ndarray] = None) -> tuple[float, float, float]:
    """Launch from the data: ``(t_launch [s], omega [rad/s], theta [rad])``, NaN if none.

    Parameters
    ----------
    t, theta, theta_dot : ndarray, shape (N,)
        Time [s], angle [rad] and smoothed rate [rad/s].
    i_onset : int
        First frame of the motion (:func:`detect_onset`).
    fps : float
        Frame rate [1/s].
    noise : float
        Angle noise [rad] (:func:`noise_std`).
    usable : ndarray of bool, shape (N,), optional
        Frames that enter the launch fit (:func:`process_trial` leaves out interpolated ones).

    Notes
    -----
    The first significant kink of the rate after the onset, then the rate just before it from a
    two-segment fit (:func:`sysid.data.launch.find_launch`, module notes).
    """
    return find_launch(t, theta, theta_dot, i_onset, fps, noise, config.launch_settings(), usable,
                       window_s=config.window_frames(fps) / fps)


def process_trial(trial: Trial, config: PreprocessConfig = PreprocessConfig()) -> Kinematics:
    """theta, theta_dot, onset and launch of one loaded trial.

    Raises
    ------
    DatasetError
        The trial is shorter than the differentiator's window.
    """
    fr = trial.frames
    t = fr["t_s"].to_numpy()
    if trial.source == "markers":
        theta = theta_from_markers(trial.marker("pivot"), trial.marker("base"), trial.marker("arm"), femur=config.femur)
    else:
        theta = np.unwrap(fr["theta_rad"].to_numpy())
    try:
        omega = rate(theta, trial.fps, config)
    except DatasetError as exc:
        raise DatasetError(f"{trial.file}: {exc}") from None
    noise = noise_std(theta)
    t_on, i_on, rest = detect_onset(t, theta, trial.fps, noise, config)
    if i_on < 0:
        status = "stuck"
        t_l = om_l = th_l = math.nan
    else:
        t_l, om_l, th_l = detect_launch(t, theta, omega, i_on, trial.fps, config, noise,
                                        usable=~fr["interpolated"].to_numpy(dtype=bool))
        status = "launched" if math.isfinite(t_l) else "no_launch"
    return Kinematics(trial_id=trial.trial_id, profile_id=trial.profile_id, fps=trial.fps, t_s=t, theta_rad=theta,
                      theta_dot_rad_s=omega, interpolated=fr["interpolated"].to_numpy(), theta_rest_rad=rest,
                      noise_rad=noise, t_onset_s=t_on, t_launch_s=t_l, omega_launch_rad_s=om_l, theta_launch_rad=th_l,
                      status=status)


def process_trials(trials: Sequence[Trial], config: PreprocessConfig = PreprocessConfig(), *,
                   progress: bool = False) -> tuple[list[Kinematics], list[tuple[Trial, str]]]:
    """:func:`process_trial` over many trials; returns the results and the ``(trial, why)`` that failed."""
    items = trials
    if progress:
        from tqdm import tqdm

        items = tqdm(trials, desc="preprocessing", unit="trial", leave=False, disable=None)
    out, failed = [], []
    for tr in items:
        try:
            out.append(process_trial(tr, config))
        except DatasetError as exc:
            failed.append((tr, str(exc)))
    return out, failed
