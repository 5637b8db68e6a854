"""Force to signed PWM duty count: the actuator calibration of the exported tables.

Timer1 runs fast PWM at clk/1 with ``ICR1 = TOP``::

    TOP = 16 MHz / pwm_hz - 1                      (62.5 kHz -> TOP = 255: 256 timer steps)

(:func:`learned.deploy.table_format.pwm_top_for`). A count ``c`` (``0 <= |c| <= TOP``, written to OCR1A,
its sign to the DIR pin) is taken as the duty fraction ``|c| / TOP``: ``c = TOP`` is 100 % and
``c = 0`` is 0 % exactly (the player switches the output off for 0; fast PWM's OCR1A = 0 would
give a one-clock spike). The hardware's true fast-PWM duty is ``(|c| + 1) / (TOP + 1)``; it
differs from ``|c| / TOP`` by ``(TOP - |c|) / (TOP (TOP + 1)) < 1 / (TOP + 1)``: less than one
count, at most 0.4 % of full scale at 62.5 kHz. The stall force of the coil at duty ``D`` is
``F = K_f * D * V_s / R`` (force constant ``K_f`` [N/A], supply ``V_s`` [V], coil resistance
``R`` [ohm], mean coil voltage ``D V_s`` of the DRV8835's PHASE/ENABLE drive), so::

    newtons_per_count = K_f * V_s / (R * TOP)      [N per count]
    count_max         = min(TOP, floor(f_max / newtons_per_count))
    counts            = clip(round(knots_N / newtons_per_count), -count_max, count_max)
    knots_N           = counts * newtons_per_count  (exactly: the force the hardware applies)

With the default driver (2.5 N/A, 4.5 ohm, 7.4 V, 62.5 kHz): 4.111 N at 100 % duty,
0.016122 N per count, ``count_max = 186`` (2.9987 N), so the table needs 16-bit counts
(:attr:`ProfileTable.bits`). This static (stall) map is what the table uses: the coil's back-EMF
damping ``c_emf = K_f^2 / R`` (1.39 N s/m) is part of the model's lumped ``actuator.damping``
(5.75 N s/m, configs/catapult.yaml), so the simulated force command is the static force. The
export reports ``c_emf`` beside ``actuator.damping`` and refuses to run when ``c_emf`` exceeds
it (the lumped damping could not contain the back-EMF: the model or the driver values are wrong).

Hardware limits: the force limit ``actuator.f_max`` and the driver values (``driver.*``) that
set ``count_max`` describe the rig, so they come from the hardware's parameter file
(``configs/catapult.yaml``, or the file the user names), never from a checkpoint: a checkpoint is
data, and a crafted one could otherwise ask for 100 % duty. :func:`calibrate` takes them from
``hardware`` when it is given; :func:`check_hardware_limits` refuses a parameter set whose
``actuator.f_max`` exceeds the hardware's.

Public API: :func:`calibrate` -> :class:`Calibration`, :func:`quantise`, :func:`check_hardware_limits`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from sysid._errors import InputError

__all__ = ["Calibration", "calibrate", "quantise", "check_hardware_limits", "CLOCK_HZ"]

CLOCK_HZ = 16_000_000                      # ATmega328P clock [Hz]


@dataclass(frozen=True)
class Calibration:
    """Force -> signed PWM duty count map of the actuator (see the module notes).

    Attributes
    ----------
    pwm_hz : int
        PWM carrier frequency [Hz].
    pwm_top : int
        Timer1 TOP, ``16 MHz / pwm_hz - 1``.
    force_constant, resistance, supply_voltage : float
        Coil force constant [N/A], resistance [ohm], driver supply [V].
    f_max : float
        Actuator force limit [N].
    newtons_per_count : float
        Stall force per count, ``K_f V_s / (R TOP)`` [N].
    count_max : int
        Largest allowed ``|count|``: ``min(TOP, floor(f_max / newtons_per_count))``.
    c_emf, damping : float
        Back-EMF damping ``K_f^2 / R`` and the model's lumped ``actuator.damping`` [N s/m].
    """

    pwm_hz: int
    pwm_top: int
    force_constant: float
    resistance: float
    supply_voltage: float
    f_max: float
    newtons_per_count: float
    count_max: int
    c_emf: float
    damping: float

    @property
    def full_scale_N(self) -> float:
        """Stall force at 100 % duty, ``K_f V_s / R`` [N]."""
        return self.force_constant * self.supply_voltage / self.resistance

    @property
    def force_max_N(self) -> float:
        """Largest force in the table, ``count_max * newtons_per_count`` [N] (``<= f_max``)."""
        return self.count_max * self.newtons_per_count

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.update(full_scale_N=self.full_scale_N, force_max_N=self.force_max_N, clock_hz=CLOCK_HZ,
                 duty="|count| / pwm_top", newtons_per_count_formula="force_constant*supply_voltage/(resistance*pwm_top)")
        return d


def check_hardware_limits(f_max: float, hardware, what: str, key: str = "actuator.f_max",
                          hardware_source: str = "the hardware's parameter file") -> None:
    """Refuse a force limit ``f_max`` [N] (of ``what``, a checkpoint or file) above ``hardware.actuator.f_max``.

    Raises :class:`~sysid.InputError`: one line naming ``what``, ``key`` and the hardware's limit.
    """
    hw = float(hardware.actuator.f_max)
    v = float(f_max)
    if not math.isfinite(v) or v > hw:
        raise InputError(f"{what}: {key} = {v:g} N exceeds the hardware's force limit actuator.f_max = {hw:g} N "
                         f"({hardware_source}); refusing to export")


def calibrate(params, *, pwm_hz: Optional[float] = None, supply_v: Optional[float] = None,
              hardware=None) -> Calibration:
    """The actuator calibration of the driver (``pwm_hz`` / ``supply_v`` override it).

    ``hardware`` (a parameter set, optional) gives the hardware limits: ``driver.*`` and
    ``actuator.f_max`` (module notes); ``params`` the model's lumped ``actuator.damping``. Without
    ``hardware`` both come from ``params``.

    Raises
    ------
    InputError
        A PWM frequency that gives no integer TOP in range, a non-positive supply, or a back-EMF
        damping ``K_f^2 / R`` above ``actuator.damping``.
    """
    from learned.deploy import table_format
    hw = params if hardware is None else hardware
    drv = hw.driver
    hz = float(drv.pwm_hz) if pwm_hz is None else float(pwm_hz)
    vs = float(drv.supply_voltage) if supply_v is None else float(supply_v)
    if not (math.isfinite(hz) and hz > 0):
        raise InputError(f"export: pwm_hz must be > 0 Hz, got {hz:g}")
    if hz != round(hz):
        raise InputError(f"export: pwm_hz must be a whole number of Hz, got {hz:g}")
    if not (math.isfinite(vs) and vs > 0):
        raise InputError(f"export: supply voltage must be > 0 V, got {vs:g}")
    top = int(table_format.pwm_top_for(int(round(hz))))
    kf, r = float(drv.force_constant), float(drv.resistance)
    f_max = float(hw.actuator.f_max)
    damping = float(params.actuator.damping)
    c_emf = kf * kf / r                                   # back-EMF damping K_f^2 / R [N s/m]
    if c_emf > damping:
        raise InputError(f"export: back-EMF damping K^2/R = {c_emf:.4g} N s/m exceeds actuator.damping = "
                         f"{damping:.4g} N s/m, which must contain it (check driver.force_constant, "
                         "driver.resistance and actuator.damping)")
    npc = kf * vs / (r * top)                             # N per count: K_f V_s / (R TOP)
    cmax = min(top, int(math.floor(f_max / npc)))
    while cmax > 0 and cmax * npc > f_max:                # floating-point guard: cmax * npc <= f_max
        cmax -= 1
    if cmax < 1:
        raise InputError(f"export: one duty count ({npc:.4g} N) exceeds f_max = {f_max:g} N")
    return Calibration(pwm_hz=int(round(hz)), pwm_top=top, force_constant=kf, resistance=r, supply_voltage=vs,
                       f_max=f_max, newtons_per_count=npc, count_max=cmax, c_emf=c_emf, damping=damping)


def quantise(knots_N: np.ndarray, cal: Calibration, lo: float = -math.inf, hi: float = math.inf) -> np.ndarray:
    """Signed duty counts of force knots: ``clip(round(knots_N / newtons_per_count), +-count_max)``.

    Parameters
    ----------
    knots_N : numpy.ndarray, shape ``(N, K)``
        Force knots [N] (any values; non-finite ones are an error).
    cal
        The calibration.
    lo, hi
        The model's command range [N]; counts are further clipped into it (``lo = 0`` for the simple
        model keeps them non-negative).

    Returns
    -------
    numpy.ndarray of int64, shape ``(N, K)``
    """
    k = np.asarray(knots_N, dtype=np.float64)
    if not np.all(np.isfinite(k)):
        raise InputError("export: the knot source returned non-finite knots")
    c_lo = max(-cal.count_max, math.ceil(lo / cal.newtons_per_count) if math.isfinite(lo) else -cal.count_max)
    c_hi = min(cal.count_max, math.floor(hi / cal.newtons_per_count) if math.isfinite(hi) else cal.count_max)
    return np.clip(np.rint(k / cal.newtons_per_count), c_lo, c_hi).astype(np.int64)
