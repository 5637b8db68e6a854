"""Zero-phase position filters (strategy objects) and the parallel decimation of the regression.

A filter turns a sampled position into the filtered position, velocity and acceleration without
phase shift (:class:`Butterworth`: ``sosfiltfilt`` then central differences; :class:`SavitzkyGolay`:
the local polynomial and its derivatives). Both have the interface of :class:`AbstractPositionFilter`,
``differentiate(x, dt) -> (q, qd, qdd)`` and ``describe() -> dict``. :func:`decimate` is the parallel low-pass and
down-sampling applied to every regressor column and to the force alike.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from scipy import signal

from sysid._errors import InputError, finite_float

__all__ = ["AbstractPositionFilter", "Butterworth", "SavitzkyGolay", "decimate", "decimation_stages"]


class AbstractPositionFilter(abc.ABC):
    """The interface of a zero-phase position filter and differentiator."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The filter as a JSON-ready dict (``kind``, its settings, ``zero_phase``, ``derivatives``)."""

    @abc.abstractmethod
    def differentiate(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Filtered position [m], velocity [m/s] and acceleration [m/s^2], each shape (n,).

        Parameters
        ----------
        x : ndarray, shape (n,)
            Position [m] sampled every ``dt``.
        dt : float
            Sampling step [s].

        Raises
        ------
        InputError
            The record is too short for the filter, or the filter does not fit its sampling rate.
        """


@dataclass(frozen=True)
class Butterworth(AbstractPositionFilter):
    """Zero-phase Butterworth low-pass of the position, then central differences.

    ``q = sosfiltfilt(butter(order, cutoff_hz), x)``, ``qd = gradient(q) / dt``, ``qdd =
    gradient(qd) / dt`` (second-order central differences). The forward-backward pass doubles
    the order (the magnitude response is squared) and has no phase shift.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off frequency [Hz] of the designed filter (-3 dB for one pass). The EMPS recipe uses
        100 Hz, five times the 20 Hz bandwidth of the position loop: well above the motion, well
        below the quantisation noise of the double derivative. Must be below the Nyquist frequency.
    order : int
        Filter order (1 to 10); 4 in the benchmark.
    """

    cutoff_hz: float = 100.0
    order: int = 4

    def __post_init__(self) -> None:
        c = finite_float(self.cutoff_hz, "filter cutoff_hz")
        if c <= 0:
            raise InputError(f"filter cutoff_hz must be > 0 Hz, got {self.cutoff_hz!r}")
        object.__setattr__(self, "cutoff_hz", c)
        if not isinstance(self.order, (int, np.integer)) or isinstance(self.order, bool) or not 1 <= self.order <= 10:
            raise InputError(f"filter order must be an integer from 1 to 10, got {self.order!r}")

    def describe(self) -> dict:
        """The filter as a JSON-ready dict (:meth:`AbstractPositionFilter.describe`)."""
        return {"kind": "butterworth", "cutoff_hz": self.cutoff_hz, "order": int(self.order), "zero_phase": True,
                "derivatives": "central differences (numpy.gradient) of the filtered position"}

    def differentiate(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Butterworth-filtered position and its central differences (:meth:`AbstractPositionFilter.differentiate`)."""
        nyquist = 0.5 / dt
        if self.cutoff_hz >= nyquist:
            raise InputError(f"filter cutoff {self.cutoff_hz:g} Hz is not below the Nyquist frequency "
                             f"{nyquist:g} Hz of the record (choose a lower cutoff)")
        sos = signal.butter(int(self.order), self.cutoff_hz / nyquist, output="sos")
        padlen = 3 * (2 * len(sos) + 1)
        if x.size <= padlen:
            raise InputError(f"record too short for the filter: {x.size} samples, need more than {padlen}")
        q = signal.sosfiltfilt(sos, x)
        qd = np.gradient(q, dt)                 # central differences
        qdd = np.gradient(qd, dt)
        return q, qd, qdd


@dataclass(frozen=True)
class SavitzkyGolay(AbstractPositionFilter):
    """Savitzky-Golay smoothing and differentiation of the position (Savitzky & Golay 1964).

    A polynomial of degree ``polyorder`` is fitted by least squares over a centred window of
    ``window_s`` and evaluated, with its first and second derivatives, at the centre
    (:func:`scipy.signal.savgol_filter`): zero phase, like :class:`Butterworth`.

    Parameters
    ----------
    window_s : float
        Window length [s], rounded to an odd number of samples (at least ``polyorder + 2``).
        The default 0.011 s is 11 samples at 1 kHz; a cubic over ``2M + 1`` samples has its -3 dB
        point near ``(polyorder + 1) / (3.2 M - 4.6)`` times the Nyquist frequency (Schafer 2011),
        about 170 Hz here, and the second derivative is smoothed more than that. On EMPS a 21 ms
        window already biases the mass by +1.5 %.
    polyorder : int
        Degree of the local polynomial, 2 to 6.
    """

    window_s: float = 0.011
    polyorder: int = 3

    def __post_init__(self) -> None:
        w = finite_float(self.window_s, "filter window_s")
        if w <= 0:
            raise InputError(f"filter window_s must be > 0 s, got {self.window_s!r}")
        object.__setattr__(self, "window_s", w)
        if not isinstance(self.polyorder, (int, np.integer)) or isinstance(self.polyorder, bool) \
                or not 2 <= self.polyorder <= 6:
            raise InputError(f"filter polyorder must be an integer from 2 to 6, got {self.polyorder!r}")

    def window(self, dt: float) -> int:
        """The window in samples (odd) for the sampling step ``dt`` [s]."""
        w = int(round(self.window_s / dt))
        w += 1 - w % 2
        return max(w, self.polyorder + 2 + (self.polyorder % 2))

    def describe(self) -> dict:
        """The filter as a JSON-ready dict (:meth:`AbstractPositionFilter.describe`)."""
        return {"kind": "savitzky_golay", "window_s": self.window_s, "polyorder": int(self.polyorder),
                "zero_phase": True, "derivatives": "analytic derivatives of the local polynomial"}

    def differentiate(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Savitzky-Golay position and its analytic derivatives (:meth:`AbstractPositionFilter.differentiate`)."""
        w = self.window(dt)
        if x.size < w:
            raise InputError(f"record too short for the Savitzky-Golay window: {x.size} samples, need {w}")
        p = int(self.polyorder)
        return (signal.savgol_filter(x, w, p), signal.savgol_filter(x, w, p, deriv=1, delta=dt),
                signal.savgol_filter(x, w, p, deriv=2, delta=dt))


def decimation_stages(q: int) -> list[int]:
    """Factor ``q`` into stages of at most 13 (scipy's advice for one IIR decimation step)."""
    stages, rest = [], q
    for f in (13, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2):
        while rest % f == 0 and rest > 1:
            stages.append(f)
            rest //= f
    if rest != 1:
        raise InputError(f"decimation {q} has a prime factor above 13; choose a product of factors up to 13")
    return stages


def decimate(a: np.ndarray, q: int) -> np.ndarray:
    """Parallel low-pass and down-sampling of ``a`` (shape (n,) or (n, p)) along axis 0."""
    if q == 1:
        return a
    for f in decimation_stages(q):
        a = signal.decimate(a, f, ftype="iir", axis=0, zero_phase=True)
    return a
