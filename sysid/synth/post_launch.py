"""What the unloaded arm does after the launch on the virtual rig: typed, validated behaviours.

The simulator stops at the launch (the ball is gone; docs/physics.md, state ``post``), so the rig
continues the arm kinematically from its launch angle ``theta_L`` and rate ``omega_L``. Real arms
differ a lot here, and a launch detector must not depend on which one it sees:

* :class:`GentleStop` (``"gentle"``, the default and the bundled datasets' behaviour): uniform
  deceleration to rest at ``theta_max``, ``a = max(omega_L^2 / (2 (theta_max - theta_L)), a_min)``
  with ``a_min`` = :attr:`~sysid.synth.settings.RigSettings.post_decel_min_rad_s2` (~10^4 rad/s^2
  after a full stroke: the arm takes ~8 ms to stop);
* :class:`HardStop` (``"hard-stop"``): an arm much lighter than arm + ball, caught by its line or
  an end stop: uniform deceleration to rest within ``stop_s`` (1-3 ms: ~3x10^4-10^5 rad/s^2);
* :class:`Bounce` (``"bounce"``): the arm turns on (decelerating by ``decel_rad_s2``), hits an end
  stop at ``theta_max`` (or ``gap_rad`` past its launch angle, if nearer), rebounds with the
  coefficient of restitution ``restitution`` and is pushed back onto the stop by ``return_rad_s2``
  (the line, the spring): a train of ever smaller bounces until it rests on the stop;
* :class:`FreeSwing` (``"free"``): the spring is gone and nothing holds the arm: it swings on at
  nearly its launch rate (deceleration ``decel_rad_s2``, a little friction and drag), beyond
  ``theta_max`` if the recording lasts (an end stop outside the recording).

Every behaviour maps times after the launch to angles (:meth:`GentleStop.angle`, shape in, shape
out), continuous in the angle and its rate at the launch; the rate jumps only at an impact. A
behaviour is part of :class:`~sysid.synth.settings.RigSettings` (``post_launch``);
:func:`parse_post_launch` reads the spec string ``NAME[:V1[:V2...]]`` (the fields in order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Optional, Union

import numpy as np

from sysid._errors import InputError

__all__ = ["GentleStop", "HardStop", "Bounce", "FreeSwing", "PostLaunch", "POST_LAUNCH", "parse_post_launch"]


def _check(obj, name: str, lo: float = 0.0, hi: float = math.inf, *, strict: bool = True) -> None:
    v = getattr(obj, name)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if strict else v >= lo) and v <= hi
    if not ok:
        rel = ">" if strict else ">="
        rng = f"{rel} {lo:g}" + ("" if hi == math.inf else f" and <= {hi:g}")
        raise InputError(f"post_launch {obj.name}: {name} must be a number {rng}, got {v!r}")


@dataclass(frozen=True)
class GentleStop:
    """Uniform deceleration from the launch rate to rest at ``theta_max`` (at least ``a_min``; module notes)."""

    name = "gentle"

    def angle(self, s: np.ndarray, theta_l: float, omega_l: float, theta_max: float, decel_min: float) -> np.ndarray:
        """Angle [rad] at times ``s`` [s] after the launch, shape ``(N,)``.

        ``theta_l`` [rad], ``omega_l`` [rad/s]: the launch; ``theta_max`` [rad]: the extension
        limit; ``decel_min`` [rad/s^2]: the smallest deceleration.
        """
        a = max(omega_l * omega_l / (2.0 * (theta_max - theta_l)), decel_min)
        tau = np.minimum(s, omega_l / a)
        return theta_l + omega_l * tau - 0.5 * a * tau * tau

    def describe(self) -> str:
        return ("unloaded arm decelerates uniformly from its launch rate to rest at theta_max "
                "(deceleration at least post_decel_min_rad_s2)")


@dataclass(frozen=True)
class HardStop:
    """Uniform deceleration to rest within ``stop_s`` [s] (and before ``theta_max``; module notes)."""

    stop_s: float = 0.002
    name = "hard-stop"

    def __post_init__(self) -> None:
        _check(self, "stop_s", 0.0, 1.0)

    def angle(self, s: np.ndarray, theta_l: float, omega_l: float, theta_max: float, decel_min: float) -> np.ndarray:
        """Angle [rad] at times ``s`` [s] after the launch (:meth:`GentleStop.angle`)."""
        room = theta_max - theta_l
        a = omega_l / self.stop_s
        if room > 0:
            a = max(a, omega_l * omega_l / (2.0 * room))
        tau = np.minimum(s, omega_l / a)
        return theta_l + omega_l * tau - 0.5 * a * tau * tau

    def describe(self) -> str:
        return f"unloaded arm decelerates uniformly from its launch rate to rest within {self.stop_s:g} s (hard stop)"


@dataclass(frozen=True)
class Bounce:
    """Turns on to an end stop, rebounds with restitution, bounces to rest on the stop (module notes).

    Attributes
    ----------
    gap_rad : float or None
        End stop's distance past the launch angle [rad], capped at ``theta_max`` (None: at ``theta_max``).
    restitution : float
        Coefficient of restitution of an impact (rebound speed / impact speed), in ``[0, 1)``.
    decel_rad_s2 : float
        Deceleration on the way to the stop [rad/s^2].
    return_rad_s2 : float
        Acceleration back onto the stop after a rebound [rad/s^2].
    """

    gap_rad: Optional[float] = None
    restitution: float = 0.5
    decel_rad_s2: float = 500.0
    return_rad_s2: float = 20000.0
    name = "bounce"

    def __post_init__(self) -> None:
        if self.gap_rad is not None:
            _check(self, "gap_rad", 0.0, 10.0)
        _check(self, "restitution", 0.0, 0.95, strict=False)
        _check(self, "decel_rad_s2", 0.0, strict=False)
        _check(self, "return_rad_s2", 0.0)

    def angle(self, s: np.ndarray, theta_l: float, omega_l: float, theta_max: float, decel_min: float) -> np.ndarray:
        """Angle [rad] at times ``s`` [s] after the launch (:meth:`GentleStop.angle`)."""
        s = np.asarray(s, dtype=float)
        gap = math.inf if self.gap_rad is None else self.gap_rad
        stop = theta_l + gap if theta_max <= theta_l else min(theta_l + gap, theta_max)
        d, gap = self.decel_rad_s2, stop - theta_l
        out = np.empty(s.shape)
        # approach: theta_l + omega s - d s^2 / 2 until the stop (or rest short of it)
        disc = omega_l * omega_l - 2.0 * d * gap
        if disc < 0:                                       # comes to rest before the stop
            tau = np.minimum(s, omega_l / d)
            return theta_l + omega_l * tau - 0.5 * d * tau * tau
        v = math.sqrt(disc)                                # impact speed
        t_hit = (omega_l - v) / d if d > 0 else gap / omega_l
        before = s < t_hit
        out[before] = theta_l + omega_l * s[before] - 0.5 * d * s[before] ** 2
        # bounces: leaves at e v away from the stop, pushed back by g; flight 2 e v / g
        g, t0 = self.return_rad_s2, t_hit
        out[~before] = stop
        v = self.restitution * v
        while v > 1e-3 and t0 < float(s.max(initial=0.0)):
            flight = 2.0 * v / g
            m = (s >= t0) & (s < t0 + flight)
            u = s[m] - t0
            out[m] = stop - v * u + 0.5 * g * u * u
            t0 += flight
            v *= self.restitution
        return out

    def describe(self) -> str:
        where = "at theta_max" if self.gap_rad is None else f"{self.gap_rad:g} rad past its launch angle (at most theta_max)"
        return (f"unloaded arm turns on (deceleration {self.decel_rad_s2:g} rad/s^2) to an end stop {where}, rebounds with restitution {self.restitution:g} and "
                f"bounces to rest on it (pushed back at {self.return_rad_s2:g} rad/s^2)")


@dataclass(frozen=True)
class FreeSwing:
    """Swings on at nearly its launch rate, decelerating by ``decel_rad_s2`` [rad/s^2] (module notes)."""

    decel_rad_s2: float = 100.0
    name = "free"

    def __post_init__(self) -> None:
        _check(self, "decel_rad_s2", 0.0, strict=False)

    def angle(self, s: np.ndarray, theta_l: float, omega_l: float, theta_max: float, decel_min: float) -> np.ndarray:
        """Angle [rad] at times ``s`` [s] after the launch (:meth:`GentleStop.angle`); no end stop."""
        tau = np.minimum(s, omega_l / self.decel_rad_s2) if self.decel_rad_s2 > 0 else s
        return theta_l + omega_l * tau - 0.5 * self.decel_rad_s2 * tau * tau

    def describe(self) -> str:
        return (f"unloaded arm swings on freely from its launch rate (deceleration {self.decel_rad_s2:g} rad/s^2, "
                "no end stop within the recording)")


PostLaunch = Union[GentleStop, HardStop, Bounce, FreeSwing]
#: The behaviours by spec name.
POST_LAUNCH: dict[str, type] = {c.name: c for c in (GentleStop, HardStop, Bounce, FreeSwing)}


def parse_post_launch(spec: str, what: str = "post_launch") -> PostLaunch:
    """A behaviour from ``NAME[:V1[:V2...]]``: ``gentle``, ``hard-stop:0.001``, ``bounce:0.03:0.5``, ``free:100``.

    The values are the behaviour's fields in order (:class:`HardStop` ``stop_s``; :class:`Bounce`
    ``gap_rad, restitution, decel_rad_s2, return_rad_s2``; :class:`FreeSwing` ``decel_rad_s2``);
    omitted ones keep their defaults.

    Raises
    ------
    InputError
        Unknown name, a value that is not a number, too many values, or a value out of range.
    """
    name, _, rest = str(spec).strip().partition(":")
    cls = POST_LAUNCH.get(name)
    if cls is None:
        raise InputError(f"{what}: unknown behaviour {name!r} (expected {', '.join(POST_LAUNCH)})")
    names = [f.name for f in fields(cls)]
    values = [v for v in rest.split(":")] if rest else []
    if len(values) > len(names):
        raise InputError(f"{what}: {name} takes at most {len(names)} values ({', '.join(names) or 'none'}), "
                         f"got {len(values)}")
    kw = {}
    for n, v in zip(names, values):
        try:
            kw[n] = float(v)
        except ValueError:
            raise InputError(f"{what}: {name}: {n} must be a number, got {v!r}") from None
    try:
        return cls(**kw)
    except InputError as exc:
        raise InputError(f"{what}: {str(exc).partition(': ')[2]}") from None
