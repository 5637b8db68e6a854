"""The actuator plant ``m xdd = u - c xd - F_f(xd) - offset`` and its simulation at a record's sample times.

The mass-damper is integrated exactly under a force held over each sample (zero-order hold),
with stick-slip at zero velocity; in closed loop the record's controller
(:class:`~sysid.identify.actuator.records.EMPSController`) computes the force from the simulated
position. :func:`simulate_actuator` returns an :class:`ActuatorSimulation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from sysid._errors import InputError, SimulationError
from sysid.identify.actuator.records import ActuatorRecord

__all__ = ["ActuatorSimulation", "simulate_actuator"]


@dataclass(frozen=True)
class ActuatorSimulation:
    """A simulated record: the model's response, sampled at the record's times.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times [s].
    position : ndarray, shape (n,)
        Simulated position [m].
    velocity : ndarray, shape (n,)
        Simulated velocity [m/s].
    force : ndarray, shape (n,)
        Force applied over ``[t_k, t_{k+1})`` [N]: the simulated controller output (closed loop)
        or the record's force (open loop).
    closed_loop : bool
        Whether the loop was simulated from its reference.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    closed_loop: bool


class _Plant:
    """Scalar constants of ``m xdd = u - c xd - F_f(xd) - offset`` for the simulator."""

    def __init__(self, p: dict) -> None:
        get = p.get
        self.m = float(p["mass"])
        if not self.m > 0:
            raise InputError(f"cannot simulate with mass {self.m!r} kg (must be > 0)")
        self.off = float(get("offset", 0.0))
        self.cp = float(get("viscous_pos", get("viscous", 0.0)))
        self.cn = float(get("viscous_neg", get("viscous", 0.0)))
        self.fcp = float(get("coulomb_pos", get("coulomb", 0.0)))
        self.fcn = float(get("coulomb_neg", get("coulomb", 0.0)))
        self.fsp = float(get("static_pos", get("static", self.fcp)))
        self.fsn = float(get("static_neg", get("static", self.fcn)))
        vs = get("stribeck_velocity")
        self.vs = float(vs) if vs is not None else None
        # breakaway thresholds while stuck: never below zero
        self.stick_p, self.stick_n = max(self.fsp, 0.0), max(self.fsn, 0.0)

    def step(self, x: float, v: float, a: float, h: float) -> tuple[float, float]:
        """Advance ``(x, v)`` by ``h`` [s] under the applied force ``a = u - offset`` [N].

        The viscous part is integrated exactly, the dry friction is constant over the step (exact
        for Coulomb; frozen at the step's start for Stribeck). A velocity reaching zero stops at
        the crossing time, then sticks while ``-static_neg <= a <= static_pos``.
        """
        m, rem = self.m, h
        for _ in range(3):                                   # at most: slide, stop, break away
            if v == 0.0:
                if -self.stick_n <= a <= self.stick_p:
                    return x, 0.0                            # stuck
                s = 1.0 if a > 0 else -1.0
                fd = self.fsp if s > 0 else self.fsn         # dry friction at breakaway
            else:
                s = 1.0 if v > 0 else -1.0
                if self.vs is None:
                    fd = self.fcp if s > 0 else self.fcn
                elif s > 0:
                    fd = self.fcp + (self.fsp - self.fcp) * math.exp(-(v / self.vs) ** 2)
                else:
                    fd = self.fcn + (self.fsn - self.fcn) * math.exp(-(v / self.vs) ** 2)
            c = self.cp if s > 0 else self.cn
            f = a - s * fd                                   # m vd = f - c v
            tau = rem
            stop = False
            if v != 0.0 and s * f < 0.0:                     # decelerating towards v = 0
                z = -c * v / f
                if abs(z) < 1e-12:
                    t0 = -m * v / f
                elif z > -1.0:
                    t0 = m / c * math.log1p(z)               # v(t0) = 0
                else:
                    t0 = math.inf
                if t0 < rem:
                    tau, stop = t0, True
            al = c / m
            at = al * tau
            if abs(at) < 1e-5:
                e = tau * (1.0 - at / 2.0 + at * at / 6.0)               # (1 - exp(-al tau)) / al
                w = tau * tau * (0.5 - at / 6.0 + at * at / 24.0)        # (tau - e) / al
            else:
                e = -math.expm1(-at) / al
                w = (tau - e) / al
            x = x + v * e + f / m * w
            if stop:
                v = 0.0
                rem -= tau
                if rem <= 0.0:
                    return x, v
                continue
            v = v * math.exp(-at) + f / m * e
            return x, v
        return x, v


def simulate_actuator(params: dict, record: ActuatorRecord, *, closed_loop: Optional[bool] = None,
                      x0: Optional[float] = None, v0: float = 0.0, substeps: Optional[int] = None) -> ActuatorSimulation:
    """Simulate ``m xdd = u - c xd - F_f(xd) - offset`` at the record's sample times.

    Parameters
    ----------
    params : dict
        Parameter values by name (:func:`parameter_names`; SI units, :data:`PARAM_UNITS`).
    record : ActuatorRecord
        Gives the times and either the force (open loop) or the reference, controller and pulses
        (closed loop).
    closed_loop : bool, optional
        Simulate the loop from its reference with the record's controller (default: when the
        record has one); ``False`` drives the model with the recorded force.
    x0 : float, optional
        Initial position [m] (default: the first recorded position).
    v0 : float
        Initial velocity [m/s].
    substeps : int, optional
        Integration steps per sample (default 1 for Coulomb friction, which is integrated exactly
        under a force held over the sample, and 10 for Stribeck friction).

    Returns
    -------
    ActuatorSimulation

    Notes
    -----
    The force is held over each sample interval (zero-order hold). In closed loop the command
    ``u_k`` is computed from the simulated position at ``t_k`` (:class:`EMPSController`).
    """
    plant = _Plant(params)
    if closed_loop is None:
        closed_loop = record.closed_loop
    if closed_loop and not record.closed_loop:
        raise InputError(f"{record.name}: cannot simulate the loop: the record has no controller and reference "
                         "(closed-loop records are EMPS .mat files with qg, kp and kv)")
    if substeps is None:
        substeps = 1 if plant.vs is None else 10
    t = record.t
    n = t.size
    xs, vs_, fs = np.empty(n), np.empty(n), np.empty(n)
    x = float(record.position[0]) if x0 is None else float(x0)
    v = float(v0)
    force = record.force
    if closed_loop:
        ctl = record.controller
        kp, kv, gain, lim = ctl.kp, ctl.kv, ctl.gain, ctl.limit
        ref = record.reference
        pulses = record.pulses
        two_dt = 2.0 * record.dt
        q1 = q2 = x                                          # q_{k-1}, q_{k-2}
    off, step = plant.off, plant.step
    tl = t.tolist()
    for k in range(n):
        xs[k], vs_[k] = x, v
        if closed_loop:
            cmd = kv * (kp * (ref[k] - x) - (x - q2) / two_dt)   # v_k = kv (kp (qg - q) - qd)
            cmd = lim if cmd > lim else (-lim if cmd < -lim else cmd)
            if pulses is not None:
                cmd += pulses[k]
            u = gain * cmd                                    # u_k = gtau v_k
            q2, q1 = q1, x
        else:
            u = force[k]
        fs[k] = u
        if k == n - 1:
            break
        h = (tl[k + 1] - tl[k]) / substeps
        a = u - off
        for _ in range(substeps):
            x, v = step(x, v, a, h)
        if not (math.isfinite(x) and math.isfinite(v)):
            raise SimulationError(f"{record.name}: the simulation diverged at t = {tl[k]:g} s")
    return ActuatorSimulation(t=t, position=xs, velocity=vs_, force=fs, closed_loop=bool(closed_loop))
