"""Export launch profiles for the Arduino player: ``python -m learned.export``.

Usage::

    python -m learned.export (--checkpoint CKPT | --shoot-grid) [--config configs/catapult.yaml] [--model rotor]
        [--grid W_LO W_HI NW T_LO T_HI NT] [--refine] [--pwm-hz 62500] [--supply-v V]
        [--tol-omega 1.5] [--tol-t 0.003] [--out DIR] [--force] [--no-progress]

For a grid of targets ``(omega* [rad/s], t_launch* [s])`` (default ``--grid 80 98 15 0.06 0.19 15``,
inside the rotordynamics model's full-stroke reachable set, 79.8-99.0 rad/s from 0.06 s on) the
force knots [N] come from

* the shooting solver alone (``--shoot-grid``: :class:`sysid.control.shooting.ShootingProblem`, source
  ``"shooting"``), or
* the inverse model (``--checkpoint``: :func:`learned.inversion.network.load_inverse`, source
  ``"inverse"``), optionally refined by the shooting solver warm-started from its knots
  (``--refine``: ``ShootingProblem(initial_knots=...)``, source ``"inverse+shooting"``).

The knots are converted to signed PWM duty counts (the calibration below), quantised, re-simulated
and written to ``DIR`` (default ``out/export``) as ``profiles.h`` (the C table, rendered by
:mod:`learned.deploy.table_format`), ``profiles.csv`` (one row per profile and knot), ``profiles.json``
(everything, including the left-out targets) and ``report.txt`` (Uno flash/RAM budget,
quantisation and prediction errors). The four files are written atomically
(:class:`sysid._cli.AtomicOutputs`: all or none) and are byte-identical when the command is run
twice (no timestamps or timings, fixed float formatting, sorted keys). An existing ``DIR`` needs
``--force``.

Calibration (newtons to duty counts)
------------------------------------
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

Which targets are kept
----------------------
A target is left out (``profiles.json`` ``left_out``, ``report.txt``, with a reason) when the
source says it is unreachable (shooting: not converged; inverse: ``p_reachable < 0.5``; with
``--refine`` the refinement did not converge), or when its QUANTISED knots, re-simulated with the
model (:func:`sysid.control.evaluation.evaluate_knots`, the same simulator settings as ``python -m
sysid.simulate``), do not launch at full stroke (``theta_launch >= theta_k``) or miss the target
by more than ``--tol-omega`` [rad/s] or ``--tol-t`` [s]. The table holds the kept targets only;
a profile's ``index`` is its row in the table. Targets must satisfy ``t_launch* <= (K - 1) *
knot_dt`` (0.2 s): the player brakes after the last knot.

Safety: the quantisation clips every count to ``+-count_max`` (and to the model's command range:
``>= 0`` for the simple model), and a final, independent check (:func:`learned.deploy.table_format.validate`
plus ``|knots_N| <= f_max``, ``|counts| <= count_max <= TOP``) refuses to write anything otherwise.

``model_hash`` is the first 16 hex digits of the SHA-256 of a canonical JSON description of
what produced the table (source kind, model, the full parameter set as loaded, knot grid, target
grid, calibration, tolerances) followed by the checkpoint file's bytes (if any).

Library API: :func:`export_table` (``source_kind, knots_fn, model, params, grid_omega, grid_t``),
:func:`shooting_source`, :func:`inverse_source`, :func:`calibrate` / :class:`Calibration`,
:func:`quantise`, :func:`main`. Bad input exits with status 2 and one line on stderr
(``error: ...``) and writes no files.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np

from sysid._cli import ArgumentParser, AtomicOutputs, json_ready, parse_float, parse_target_grid, run_cli
from sysid._errors import InputError
from sysid.model.hybrid import FULL_STROKE_EPS

__all__ = [
    "Calibration", "calibrate", "quantise", "grid_targets", "shooting_source", "inverse_source", "model_hash",
    "export_table", "build_parser", "main", "CLOCK_HZ", "DEFAULT_GRID", "DEFAULT_TOLERANCES", "UNO_FLASH_B",
    "UNO_RAM_B", "PLAYER_FLASH_B", "OUTPUT_FILES",
]

PROG = "python -m learned.export"
CLOCK_HZ = 16_000_000                      # ATmega328P clock [Hz]
DEFAULT_GRID = (80.0, 98.0, 15, 0.06, 0.19, 15)
DEFAULT_TOLERANCES = (1.5, 3e-3)           # rad/s, s: quantised profile must land this close
REACHABLE_P = 0.5                          # inverse model: reachable if p_reachable >= this
UNO_FLASH_B = 32_256                       # usable flash (bootloader takes the rest)
UNO_RAM_B = 2_048
PLAYER_FLASH_B = 4_096                     # player + Arduino core + Serial, upper estimate (shared/FIRMWARE.md)
PLAYER_RAM_B = 256                         # player + core RAM, upper estimate (FIRMWARE.md: ~203 B)
OUTPUT_FILES = ("profiles.h", "profiles.csv", "profiles.json", "report.txt")
MAX_TARGETS = 10_000

# knots_fn(targets (N, 2)) -> (knots_N (N, K), reachable (N,) bool, info dict)
KnotsFn = Callable[[np.ndarray], tuple]


# ----------------------------------------------------------------------------- calibration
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


def calibrate(params, *, pwm_hz: Optional[float] = None, supply_v: Optional[float] = None) -> Calibration:
    """The actuator calibration of ``params.driver`` (``pwm_hz`` / ``supply_v`` override it).

    Raises
    ------
    InputError
        A PWM frequency that gives no integer TOP in range, a non-positive supply, or a back-EMF
        damping ``K_f^2 / R`` above ``actuator.damping``.
    """
    from learned.deploy import table_format
    drv = params.driver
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
    f_max = float(params.actuator.f_max)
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


def grid_targets(grid_omega: Sequence[float], grid_t: Sequence[float]) -> np.ndarray:
    """Targets ``(NW * NT, 2)`` of the grid, launch rate major: row ``i * NT + j`` is ``(W[i], T[j])``."""
    W, T = np.asarray(grid_omega, dtype=float), np.asarray(grid_t, dtype=float)
    WW, TT = np.meshgrid(W, T, indexing="ij")
    return np.stack([WW.ravel(), TT.ravel()], axis=1)


def model_hash(description: Mapping[str, Any], checkpoint_bytes: Optional[bytes] = None) -> str:
    """First 16 hex digits of SHA-256 over canonical JSON of ``description`` then the checkpoint bytes."""
    h = hashlib.sha256(json.dumps(json_ready(description), sort_keys=True, separators=(",", ":"),
                                  allow_nan=False).encode("utf-8"))
    if checkpoint_bytes is not None:
        h.update(b"\0checkpoint\0")
        h.update(checkpoint_bytes)
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- sources
def shooting_source(model, params, *, knot_dt: float, n_knots: int, progress: bool = True,
                    initial_knots: Optional[np.ndarray] = None, label: str = "shooting", **problem_kw) -> KnotsFn:
    """Knot source that solves every target with :class:`sysid.control.shooting.ShootingProblem`.

    ``initial_knots`` ``(N, K)`` warm-starts the solver (must match the targets passed later).
    The returned function gives ``(knots (N, K), converged (N,), info)``; ``info["reasons"]``
    names the non-converged targets' closest points.
    """
    from sysid.control.shooting import ShootingProblem

    def knots_fn(targets: np.ndarray):
        horizon = (n_knots - 1) * knot_dt
        prob = ShootingProblem(model, params, targets, knot_dt=knot_dt, horizon=horizon,
                               initial_knots=initial_knots, **problem_kw)
        res = prob.solve(progress=progress)
        reasons = []
        for i in range(res.n_targets):
            if res.converged[i]:
                reasons.append(None)
            elif not res.launched[i]:
                reasons.append(f"{label}: not converged (no launch found)")
            else:
                reasons.append(f"{label}: not converged (closest {res.omega[i]:.3f} rad/s at "
                               f"{res.t_launch[i]:.5f} s, distance {res.distance[i]:.3g})")
        info = {"reasons": reasons, "wall_time_s": res.wall_time_s,
                "summary": {"solver": "sysid.control.shooting.ShootingProblem", "n_converged": int(res.converged.sum()),
                            "tolerance": {"omega_rad_s": res.tolerances[0], "t_s": res.tolerances[1]}}}
        return res.knots, np.asarray(res.converged, dtype=bool), info

    return knots_fn


def inverse_source(policy, *, refine: bool = False, model=None, params=None, progress: bool = True,
                   p_threshold: float = REACHABLE_P) -> KnotsFn:
    """Knot source from an inverse policy (``policy.predict(targets) -> {knots_N, p_reachable}``).

    With ``refine`` the targets the policy deems reachable are solved by the shooting solver
    warm-started from the policy's knots (``model``/``params`` default to the policy's).
    """
    model = policy.model if model is None else model
    params = policy.params if params is None else params

    def knots_fn(targets: np.ndarray):
        out = policy.predict(np.asarray(targets, dtype=float))
        knots = np.asarray(out["knots_N"], dtype=float)
        p = np.asarray(out["p_reachable"], dtype=float).reshape(-1)
        N = targets.shape[0]
        if knots.ndim != 2 or knots.shape[0] != N or p.shape != (N,):
            raise InputError(f"export: the inverse model returned knots {knots.shape} and p_reachable {p.shape} "
                             f"for {N} targets")
        ok = p >= p_threshold
        reasons = [None if ok[i] else f"inverse: predicted unreachable (p_reachable {p[i]:.3f})" for i in range(N)]
        info: dict[str, Any] = {"summary": {"p_threshold": p_threshold, "n_predicted_reachable": int(ok.sum())}}
        if refine and ok.any():
            idx = np.nonzero(ok)[0]
            fn = shooting_source(model, params, knot_dt=float(policy.knot_dt), n_knots=int(policy.n_knots),
                                 progress=progress, initial_knots=knots[idx], label="inverse+shooting")
            k2, conv, inf2 = fn(targets[idx])
            knots = knots.copy()
            knots[idx] = k2
            ok = ok.copy()
            ok[idx] = conv
            for j, i in enumerate(idx):
                reasons[i] = inf2["reasons"][j]
            info["summary"]["refine"] = inf2["summary"]
            info["wall_time_s"] = inf2["wall_time_s"]
        info["reasons"] = reasons
        return knots, ok, info

    return knots_fn


# ----------------------------------------------------------------------------- the export
def _fmt(v: float) -> str:
    return repr(float(v))


def _csv_text(doc: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "knot", "t_s", "target_omega_rad_s", "target_t_launch_s", "count", "force_N",
                "predicted_omega_rad_s", "predicted_t_launch_s"])
    dt = doc["knot_dt_s"]
    for pr in doc["profiles"]:
        for k, (c, f) in enumerate(zip(pr["knots_counts"], pr["knots_N"])):
            w.writerow([pr["index"], k, f"{k * dt:.6f}", _fmt(pr["target_omega_rad_s"]), _fmt(pr["target_t_launch_s"]),
                        int(c), _fmt(f), _fmt(pr["predicted"]["omega_launch_rad_s"]),
                        _fmt(pr["predicted"]["t_launch_s"])])
    return buf.getvalue()


def _stats(x: np.ndarray) -> dict[str, Optional[float]]:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"mean": None, "rms": None, "max_abs": None}
    return {"mean": float(x.mean()), "rms": float(np.sqrt(np.mean(x * x))), "max_abs": float(np.abs(x).max())}


def _budget(table, n_profiles: int, n_knots: int) -> dict[str, Any]:
    """Flash/RAM of the table on an Uno, as :func:`learned.deploy.table_format.render_header` lays it out.

    PROGMEM: the counts (``N K bits / 8`` B, :func:`table_format.table_bytes`), the per-profile
    targets (int16 omega + uint16 t: 4 B each) and the grid axes (2 B per value). Nothing in RAM.
    """
    from learned.deploy import table_format
    counts_b = len(table_format.table_bytes(table))
    axes_b = 2 * (2 * n_profiles + len(table.grid_omega_rad_s) + len(table.grid_t_launch_s))
    total = counts_b + axes_b
    flash = total + PLAYER_FLASH_B
    return {"counts_bytes": counts_b, "axes_bytes": axes_b, "table_bytes": total,
            "player_flash_bytes_estimate": PLAYER_FLASH_B, "flash_total_bytes": flash, "flash_bytes": UNO_FLASH_B,
            "flash_fits": flash <= UNO_FLASH_B, "flash_fraction": flash / UNO_FLASH_B,
            "ram_table_bytes": 0, "ram_player_bytes_estimate": PLAYER_RAM_B, "ram_bytes": UNO_RAM_B,
            "ram_fits": PLAYER_RAM_B <= UNO_RAM_B}


def _report_text(doc: dict, extra: dict) -> str:
    cal, b, st = doc["calibration"], doc["budget"], doc["statistics"]
    L = [f"catapult-sysid profile table export (format {doc['format_version']}, model_hash {doc['model_hash']}, "
         f"crc16 0x{doc['crc16']:04x})",
         f"source: {doc['source']}; model {doc['model']}; {len(doc['profiles'])} profiles kept of {doc['n_targets']} "
         f"targets ({len(doc['left_out'])} left out)",
         f"grid: omega {len(doc['grid']['omega_rad_s'])} values {doc['grid']['omega_rad_s'][0]:.4f}.."
         f"{doc['grid']['omega_rad_s'][-1]:.4f} rad/s x t_launch {len(doc['grid']['t_launch_s'])} values "
         f"{doc['grid']['t_launch_s'][0]:.5f}..{doc['grid']['t_launch_s'][-1]:.5f} s; {doc['n_knots']} knots every "
         f"{doc['knot_dt_s'] * 1e3:g} ms",
         "",
         "calibration",
         f"  PWM {cal['pwm_hz']} Hz fast PWM clk/1: TOP = {CLOCK_HZ} / {cal['pwm_hz']} - 1 = {cal['pwm_top']}; "
         f"duty = |count| / TOP",
         f"  stall force at 100 % = K_f V_s / R = {cal['force_constant']:g} * {cal['supply_voltage']:g} / "
         f"{cal['resistance']:g} = {cal['full_scale_N']:.6f} N",
         f"  newtons_per_count = {cal['newtons_per_count']:.9g} N; count_max = {cal['count_max']} "
         f"({cal['force_max_N']:.6f} N <= f_max {cal['f_max']:g} N); {doc['bits']}-bit counts",
         f"  back-EMF damping c_emf = K_f^2 / R = {cal['c_emf']:.4f} N s/m <= actuator.damping "
         f"{cal['damping']:.4f} N s/m (lumped; the table uses the static map)",
         "",
         "Arduino Uno budget (ATmega328P)",
         f"  table: {b['counts_bytes']} B counts + {b['axes_bytes']} B targets/axes = {b['table_bytes']} B PROGMEM",
         f"  flash: table + player/core ~{b['player_flash_bytes_estimate']} B = {b['flash_total_bytes']} B of "
         f"{b['flash_bytes']} B ({100 * b['flash_fraction']:.1f} %): {'fits' if b['flash_fits'] else 'DOES NOT FIT'}",
         f"  RAM: table 0 B (PROGMEM), player/core ~{b['ram_player_bytes_estimate']} B of {b['ram_bytes']} B: "
         f"{'fits' if b['ram_fits'] else 'DOES NOT FIT'}",
         "",
         "quantisation (kept profiles, against the source's knots clipped to the command range)"]
    q = st["quantisation"]
    if q["max_abs_N"] is None:
        L.append("  -")
    else:
        L.append(f"  worst error {q['max_abs_N']:.6f} N = {q['max_abs_counts']:.4f} counts; RMS {q['rms_N']:.6f} N")
        L.append(f"  knots the source put outside the command range (clipped): {q['n_clipped_knots']}, "
                 f"worst excess {q['max_excess_N']:.6f} N")
    L += ["", f"prediction (quantised knots re-simulated; tolerance {doc['tolerances']['omega_rad_s']:g} rad/s, "
              f"{doc['tolerances']['t_s'] * 1e3:g} ms)"]
    for key, name, unit, scale in (("omega_error_rad_s", "omega - target", "rad/s", 1.0),
                                   ("t_error_s", "t_launch - target", "ms", 1e3),
                                   ("omega_quantisation_shift_rad_s", "omega shift by quantisation", "rad/s", 1.0),
                                   ("t_quantisation_shift_s", "t_launch shift by quantisation", "ms", 1e3)):
        s = st[key]
        if s["max_abs"] is None:
            L.append(f"  {name}: -")
        else:
            L.append(f"  {name}: mean {s['mean'] * scale:+.4f}, RMS {s['rms'] * scale:.4f}, max |.| "
                     f"{s['max_abs'] * scale:.4f} {unit}")
    L += ["", f"left out ({len(doc['left_out'])})"]
    for lo in doc["left_out"]:
        L.append(f"  omega {lo['target_omega_rad_s']:.4f} rad/s, t_launch {lo['target_t_launch_s']:.5f} s: {lo['reason']}")
    return "\n".join(L) + "\n"


def _final_check(table, cal: Calibration, knots_q: np.ndarray) -> None:
    """Refuse anything outside the duty range or the force limit (independent of the quantiser)."""
    from learned.deploy import table_format
    table_format.validate(table)
    c = np.asarray(table.counts)
    if c.dtype.kind not in "iu":
        raise InputError(f"export: refusing to write: counts must be integers, got {c.dtype}")
    if not (0 < cal.count_max <= cal.pwm_top):
        raise InputError(f"export: refusing to write: count_max {cal.count_max} outside 1..TOP {cal.pwm_top}")
    if c.size and int(np.abs(c).max()) > cal.count_max:
        raise InputError(f"export: refusing to write: a count of {int(np.abs(c).max())} exceeds count_max "
                         f"{cal.count_max}")
    if knots_q.size and not (np.all(np.isfinite(knots_q)) and float(np.abs(knots_q).max()) <= cal.f_max):
        raise InputError(f"export: refusing to write: a knot of {float(np.abs(knots_q).max()):.6g} N exceeds "
                         f"f_max {cal.f_max:g} N")
    if knots_q.shape != c.shape or not np.array_equal(knots_q, c.astype(np.float64) * cal.newtons_per_count):
        raise InputError("export: refusing to write: knots_N differ from counts * newtons_per_count")


def export_table(source_kind: str, knots_fn: KnotsFn, model, params, grid_omega: Sequence[float],
                 grid_t: Sequence[float], *, out_dir: Union[str, Path, None], pwm_hz: Optional[float] = None,
                 supply_v: Optional[float] = None, tolerances: tuple[float, float] = DEFAULT_TOLERANCES,
                 progress: bool = True, knot_dt: Optional[float] = None, n_knots: int = 41,
                 checkpoint: Union[str, Path, None] = None, force: bool = True,
                 extra_description: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
    """Build, check and write the profile table of a target grid; returns the profiles.json content.

    Parameters
    ----------
    source_kind : {"shooting", "inverse", "inverse+shooting"}
        What produced the knots (recorded and hashed).
    knots_fn : callable
        ``knots_fn(targets (N, 2)) -> (knots_N (N, K) [N], reachable (N,) bool, info dict)``;
        ``info["reasons"]`` (optional, list of N ``str | None``) says why a target is unreachable,
        ``info["summary"]`` (optional, JSON-ready, deterministic) is recorded as ``source_info``.
    model, params
        Hybrid model and parameter set used for the re-simulation, the limits and the calibration.
    grid_omega : sequence of float, shape ``(NW,)``
        Target launch rates [rad/s], increasing.
    grid_t : sequence of float, shape ``(NT,)``
        Target launch times [s], increasing, ``<= (n_knots - 1) * knot_dt``.
    out_dir
        Folder of the four files (``None``: build and check only, write nothing).
    pwm_hz, supply_v
        Override ``params.driver.pwm_hz`` [Hz] / ``supply_voltage`` [V].
    tolerances
        ``(omega [rad/s], t [s])``: a quantised profile must land this close to its target.
    progress
        Progress bars of the knot source (passed by the caller to the source; unused here).
    knot_dt, n_knots
        Knot grid (default 5 ms, 41 knots).
    checkpoint
        Checkpoint file whose bytes enter ``model_hash``.
    force
        Allow ``out_dir`` to exist already (the four files in it are replaced).
    extra_description
        More JSON-ready items for the hash (and ``profiles.json`` ``source_info``).

    Returns
    -------
    dict
        The ``profiles.json`` content (JSON-ready).

    Raises
    ------
    InputError
        Bad grid or tolerances, calibration refused, nothing kept, or a table that fails the final
        safety check; nothing is written then.
    """
    import torch

    from sysid.model.profiles import DEFAULT_KNOT_DT
    from sysid.control.evaluation import evaluate_knots, knot_bounds

    from learned.deploy import table_format
    t_start = time.perf_counter()
    if source_kind not in ("shooting", "inverse", "inverse+shooting"):
        raise InputError(f"export: unknown source kind {source_kind!r}")
    knot_dt = DEFAULT_KNOT_DT if knot_dt is None else float(knot_dt)
    n_knots = int(n_knots)
    if not (knot_dt > 0 and n_knots >= 2):
        raise InputError(f"export: need knot_dt > 0 and at least 2 knots, got {knot_dt:g} s, {n_knots}")
    horizon = (n_knots - 1) * knot_dt
    W, T = np.asarray(grid_omega, dtype=float).reshape(-1), np.asarray(grid_t, dtype=float).reshape(-1)
    for name, a, unit in (("omega", W, "rad/s"), ("t_launch", T, "s")):
        if a.size < 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise InputError(f"export: grid {name} values must be finite and > 0 {unit}")
        if np.any(np.diff(a) <= 0):
            raise InputError(f"export: grid {name} values must be strictly increasing")
    if T.max() > horizon + 1e-12:
        raise InputError(f"export: target t_launch {T.max():g} s is past the knot horizon {horizon:g} s "
                         "(the player brakes after the last knot)")
    if W.size * T.size > MAX_TARGETS:
        raise InputError(f"export: at most {MAX_TARGETS} targets, got {W.size * T.size}")
    tol_w, tol_t = (float(v) for v in tolerances)
    if not (tol_w > 0 and tol_t > 0 and math.isfinite(tol_w) and math.isfinite(tol_t)):
        raise InputError(f"export: tolerances must be > 0, got {tolerances}")
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        if out.exists() and not out.is_dir():
            raise InputError(f"export: --out {str(out)!r} exists and is not a folder")
        if out.exists() and not force:
            raise InputError(f"export: --out {str(out)!r} exists (use --force to replace its files)")
    ckpt_bytes = None
    if checkpoint is not None:
        try:
            ckpt_bytes = Path(checkpoint).read_bytes()
        except OSError as exc:
            raise InputError(f"export: cannot read checkpoint {str(checkpoint)!r} ({exc.strerror or exc})") from None

    cal = calibrate(params, pwm_hz=pwm_hz, supply_v=supply_v)
    lo, hi = knot_bounds(model, params)
    targets = grid_targets(W, T)
    N = targets.shape[0]

    # --- the source
    knots_raw, reach, info = knots_fn(targets)
    knots_raw = np.asarray(knots_raw, dtype=np.float64)
    reach = np.asarray(reach, dtype=bool).reshape(-1)
    info = dict(info or {})
    if knots_raw.shape != (N, n_knots) or reach.shape != (N,):
        raise InputError(f"export: the knot source returned knots {knots_raw.shape} and a mask {reach.shape}; "
                         f"expected ({N}, {n_knots}) and ({N},)")
    reasons = list(info.get("reasons") or [None] * N)
    finite = np.all(np.isfinite(knots_raw), axis=1)
    for i in np.nonzero(reach & ~finite)[0]:
        reasons[i] = "source returned non-finite knots"
    reach = reach & finite
    knots_src = np.where(finite[:, None], knots_raw, 0.0)

    # --- quantise (clip) and re-simulate the quantised and the unquantised knots in one batch
    counts_all = quantise(knots_src, cal, lo, hi)
    knots_q_all = counts_all.astype(np.float64) * cal.newtons_per_count     # exactly what the hardware applies
    clipped_src = np.clip(knots_src, lo, hi)
    idx = np.nonzero(reach)[0]
    theta_k = float(params.extensor.theta_k)
    om_q = np.full(N, np.nan)
    t_q = np.full(N, np.nan)
    om_u = np.full(N, np.nan)
    t_u = np.full(N, np.nan)
    if idx.size:
        batch = torch.as_tensor(np.concatenate([knots_q_all[idx], clipped_src[idx]]), dtype=torch.float64)
        ev = evaluate_knots(model, params, batch, knot_dt)
        om, tl, th, la = (ev.omega.numpy(), ev.t.numpy(), ev.theta.numpy(), ev.launched.numpy())
        m = idx.size
        for j, i in enumerate(idx):
            if not la[j]:
                reach[i], reasons[i] = False, "quantised profile does not launch"
            elif not th[j] >= theta_k - FULL_STROKE_EPS:
                reach[i], reasons[i] = False, (f"quantised profile launches before the spring's end (theta "
                                               f"{th[j]:.4f} < theta_k {theta_k:g} rad)")
            elif abs(om[j] - targets[i, 0]) > tol_w or abs(tl[j] - targets[i, 1]) > tol_t:
                reach[i], reasons[i] = False, (f"quantised profile misses the target: {om[j]:.3f} rad/s at "
                                               f"{tl[j]:.5f} s (tolerance {tol_w:g} rad/s, {tol_t * 1e3:g} ms)")
            om_q[i], t_q[i] = om[j], tl[j]
            om_u[i], t_u[i] = om[m + j], tl[m + j]
    keep = np.nonzero(reach)[0]
    left = np.nonzero(~reach)[0]
    if keep.size == 0:
        raise InputError(f"export: none of the {N} targets was kept (first: {reasons[0] if reasons else '-'}); "
                         "nothing to write")
    for i in left:
        if reasons[i] is None:
            reasons[i] = f"{source_kind}: unreachable"

    counts = counts_all[keep]
    knots_q = knots_q_all[keep]
    grid = {"omega_rad_s": [float(v) for v in W], "t_launch_s": [float(v) for v in T]}
    tol = {"omega_rad_s": tol_w, "t_s": tol_t}
    source_info = json_ready(info.get("summary") or {})
    description = {"export": "learned.export", "format_version": 1, "source": source_kind, "model": model.name,
                   "params": params.to_dict(), "knot_dt_s": knot_dt, "n_knots": n_knots, "grid": grid,
                   "calibration": cal.to_dict(), "tolerances": tol, "extra": json_ready(dict(extra_description or {}))}
    mhash = model_hash(description, ckpt_bytes)
    table = table_format.ProfileTable(
        counts=counts, knot_dt_s=knot_dt, pwm_hz=cal.pwm_hz, pwm_top=cal.pwm_top, count_max=cal.count_max,
        newtons_per_count=cal.newtons_per_count, model_hash=mhash, target_omega_rad_s=targets[keep, 0].copy(),
        target_t_launch_s=targets[keep, 1].copy(), grid_omega_rad_s=W.copy(), grid_t_launch_s=T.copy())
    _final_check(table, cal, knots_q)
    header = table_format.render_header(table)
    crc = int(table_format.table_crc16(table))

    # --- statistics
    q_err = knots_q - clipped_src[keep]
    excess = np.abs(knots_src[keep]) - np.where(knots_src[keep] >= 0, hi, -lo)
    n_clip = int(np.sum((knots_src[keep] > hi) | (knots_src[keep] < lo)))
    stats = {
        "quantisation": {"max_abs_N": float(np.abs(q_err).max()),
                         "max_abs_counts": float(np.abs(q_err).max() / cal.newtons_per_count),
                         "rms_N": float(np.sqrt(np.mean(q_err ** 2))), "n_clipped_knots": n_clip,
                         "max_excess_N": float(max(0.0, excess.max()))},
        "omega_error_rad_s": _stats(om_q[keep] - targets[keep, 0]),
        "t_error_s": _stats(t_q[keep] - targets[keep, 1]),
        "omega_quantisation_shift_rad_s": _stats((om_q - om_u)[keep][np.isfinite(om_u[keep])]),
        "t_quantisation_shift_s": _stats((t_q - t_u)[keep][np.isfinite(t_u[keep])]),
    }
    profiles = [{"index": r, "target_omega_rad_s": float(targets[i, 0]), "target_t_launch_s": float(targets[i, 1]),
                 "knots_counts": [int(c) for c in counts[r]], "knots_N": [float(v) for v in knots_q[r]],
                 "predicted": {"omega_launch_rad_s": float(om_q[i]), "t_launch_s": float(t_q[i])}}
                for r, i in enumerate(keep)]
    left_out = [{"target_omega_rad_s": float(targets[i, 0]), "target_t_launch_s": float(targets[i, 1]),
                 "reason": reasons[i]} for i in left]
    doc = {"format_version": int(getattr(table, "format_version", 1)), "knot_dt_s": knot_dt, "n_knots": n_knots,
           "pwm_hz": cal.pwm_hz, "pwm_top": cal.pwm_top, "count_max": cal.count_max,
           "newtons_per_count": cal.newtons_per_count, "bits": int(table.bits), "model_hash": mhash, "crc16": crc,
           "source": source_kind, "source_info": source_info, "model": model.name, "grid": grid,
           "calibration": cal.to_dict(), "tolerances": tol, "n_targets": N, "statistics": stats,
           "budget": _budget(table, keep.size, n_knots), "profiles": profiles, "left_out": left_out}
    doc = json_ready(doc)
    json_text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
    csv_text = _csv_text(doc)
    report = _report_text(doc, info)
    if out is not None:
        texts = dict(zip(OUTPUT_FILES, (header, csv_text, json_text, report)))
        with AtomicOutputs() as ao:
            for name, text in texts.items():
                ao.stage(out / name, lambda tmp, text=text: tmp.write_bytes(text.encode("utf-8")), what="--out")
    info["export_wall_time_s"] = time.perf_counter() - t_start
    return doc


# ----------------------------------------------------------------------------- CLI
def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m learned.export``."""
    ap = ArgumentParser(prog=PROG, description="Export launch profiles (signed PWM duty counts) for the Arduino "
                                               "player: C header, CSV, JSON and a budget report.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", default=None, metavar="CKPT", help="inverse-model checkpoint (learned.inverse_net)")
    src.add_argument("--shoot-grid", action="store_true", help="solve every target with the shooting solver")
    ap.add_argument("--config", default=None, metavar="PATH",
                    help="parameter file (default: configs/catapult.yaml; with --checkpoint: the checkpoint's)")
    ap.add_argument("--model", default=None, metavar="{simple,rotor}",
                    help="hybrid model of --shoot-grid (default rotor; with --checkpoint: the checkpoint's)")
    ap.add_argument("--grid", nargs=6, default=None, metavar=("W_LO", "W_HI", "NW", "T_LO", "T_HI", "NT"),
                    help="targets: NW rates in [W_LO, W_HI] rad/s times NT launch times in [T_LO, T_HI] s "
                         "(default 80 98 15 0.06 0.19 15)")
    ap.add_argument("--refine", action="store_true", help="--checkpoint: refine with the shooting solver")
    ap.add_argument("--pwm-hz", default=None, metavar="HZ", help="PWM frequency [Hz] (default: driver.pwm_hz)")
    ap.add_argument("--supply-v", default=None, metavar="V", help="driver supply [V] (default: driver.supply_voltage)")
    ap.add_argument("--tol-omega", default=None, metavar="RAD_S",
                    help=f"keep a quantised profile within this of the target rate (default {DEFAULT_TOLERANCES[0]})")
    ap.add_argument("--tol-t", default=None, metavar="S",
                    help=f"... and within this of the target time [s] (default {DEFAULT_TOLERANCES[1]})")
    ap.add_argument("--out", default="out/export", metavar="DIR", help="output folder (default out/export)")
    ap.add_argument("--force", action="store_true", help="replace the files of an existing --out folder")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def _parse_grid(items: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    return parse_target_grid(items, MAX_TARGETS)


def _load_inverse(path: Path):
    try:
        from learned.inversion.network import load_inverse
    except ImportError as exc:
        raise InputError(f"--checkpoint: the inverse model (learned.inverse_net) is not available ({exc})") from None
    return load_inverse(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m learned.export`` (see the module docstring)."""
    from sysid import load_params, make_model
    from sysid.model.params import default_config_path
    from sysid.model.profiles import DEFAULT_KNOT_DT
    from sysid._threads import torch_threads

    args = build_parser().parse_args(argv)
    W, T = _parse_grid(args.grid if args.grid is not None else [str(v) for v in DEFAULT_GRID])
    pwm_hz = None if args.pwm_hz is None else parse_float(args.pwm_hz, "--pwm-hz")
    supply_v = None if args.supply_v is None else parse_float(args.supply_v, "--supply-v")
    if pwm_hz is not None and pwm_hz <= 0:
        raise InputError(f"--pwm-hz must be > 0, got {args.pwm_hz}")
    if supply_v is not None and supply_v <= 0:
        raise InputError(f"--supply-v must be > 0, got {args.supply_v}")
    tol_w = DEFAULT_TOLERANCES[0] if args.tol_omega is None else parse_float(args.tol_omega, "--tol-omega")
    tol_t = DEFAULT_TOLERANCES[1] if args.tol_t is None else parse_float(args.tol_t, "--tol-t")
    if tol_w <= 0 or tol_t <= 0:
        raise InputError("--tol-omega and --tol-t must be > 0")
    if args.refine and args.checkpoint is None:
        raise InputError("--refine applies to --checkpoint only")
    if not args.out.strip():
        raise InputError("--out: empty path")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {args.out!r} exists and is not a folder")
    if out.exists() and not args.force:
        raise InputError(f"--out: {args.out!r} exists (use --force to replace its files)")
    progress = not args.no_progress
    ckpt = None
    if args.checkpoint is not None:
        ckpt = Path(args.checkpoint)
        if not ckpt.is_file():
            raise InputError(f"--checkpoint: no such file {args.checkpoint!r}")
    t0 = time.perf_counter()
    with torch_threads(1):
        if ckpt is None:
            model = make_model(args.model or "rotor")
            params = load_params(Path(args.config) if args.config is not None else default_config_path())
            kind, knot_dt, n_knots = "shooting", DEFAULT_KNOT_DT, 41
            fn = shooting_source(model, params, knot_dt=knot_dt, n_knots=n_knots, progress=progress)
        else:
            policy = _load_inverse(ckpt)
            model = policy.model
            if args.model is not None and args.model != model.name:
                raise InputError(f"--model {args.model}: the checkpoint's model is {model.name!r}")
            params = policy.params if args.config is None else load_params(Path(args.config))
            knot_dt, n_knots = float(policy.knot_dt), int(policy.n_knots)
            kind = "inverse+shooting" if args.refine else "inverse"
            fn = inverse_source(policy, refine=args.refine, model=model, params=params, progress=progress)
        doc = export_table(kind, fn, model, params, W, T, out_dir=out, pwm_hz=pwm_hz, supply_v=supply_v,
                           tolerances=(tol_w, tol_t), progress=progress, knot_dt=knot_dt, n_knots=n_knots,
                           checkpoint=ckpt, force=args.force)
    wall = time.perf_counter() - t0
    b = doc["budget"]
    sys.stdout.write(f"{len(doc['profiles'])}/{doc['n_targets']} targets exported ({len(doc['left_out'])} left out), "
                     f"source {kind}, {doc['bits']}-bit counts (count_max {doc['count_max']}, "
                     f"{doc['newtons_per_count']:.6g} N/count), table {b['table_bytes']} B, flash "
                     f"{b['flash_total_bytes']}/{b['flash_bytes']} B; model_hash {doc['model_hash']}; "
                     f"{wall:.1f} s; wrote {', '.join(OUTPUT_FILES)} in {out}\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
