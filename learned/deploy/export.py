"""The profile table export: force knots to a checked, deterministic table for the Arduino player.

:func:`export_table` takes a grid of targets ``(omega* [rad/s], t_launch* [s])`` (axes
``grid_omega`` x ``grid_t``; rows launch rate major, :func:`sysid.control.targets.grid_targets`),
a knot source (:mod:`learned.deploy.sources`: the shooting solver, or an inverse model optionally
refined by it) and the model, and returns an :class:`ExportResult`. The knots are converted to
signed PWM duty counts (:mod:`learned.deploy.calibration`), quantised, re-simulated and laid out
as four files, which :meth:`ExportResult.write` writes atomically (all or none):
``profiles.h`` (the C table, rendered by :mod:`learned.deploy.table_format`), ``profiles.csv``
(one row per profile and knot), ``profiles.json`` (everything, including the left-out targets)
and ``report.txt`` (Uno flash/RAM budget, quantisation and prediction errors). They are
byte-identical for identical inputs (no timestamps or timings, fixed float formatting, sorted
keys). The command line over this module is :mod:`learned.export`.

Which targets are kept
----------------------
A target is left out (``profiles.json`` ``left_out``, ``report.txt``, with a reason) when the
source says it is unreachable (shooting: not converged; inverse: ``p_reachable < 0.5``; refined:
the refinement did not converge), or when its QUANTISED knots, re-simulated with the model
(:func:`sysid.control.shooting.evaluate_knots`, the same simulator settings as ``python -m
sysid.simulate``), do not launch at full stroke (``theta_launch >= theta_k``) or miss the target
by more than the tolerances (``omega`` [rad/s], ``t`` [s]). The table holds the kept targets only;
a profile's ``index`` is its row in the table. Targets must satisfy ``t_launch* <= (K - 1) *
knot_dt`` (0.2 s): the player brakes after the last knot.

Safety: the hardware limits (``actuator.f_max``, ``driver.*``: ``count_max``) come from the
``hardware`` parameter set when given (:mod:`learned.deploy.calibration`), never from a checkpoint;
a model whose ``actuator.f_max`` exceeds the hardware's is refused, and so is an inverse-model
checkpoint whose force limit or output bounds do (:func:`check_checkpoint_limits`). The
quantisation clips every count to ``+-count_max`` (and to the model's command range:
``>= 0`` for the simple model), and a final, independent check (:func:`learned.deploy.table_format.validate`
plus ``|knots_N| <= f_max``, ``|counts| <= count_max <= TOP``) refuses the table otherwise.

Landing-keyed tables
--------------------
With ``landing_grid = (ranges (NR,) [m], arrival times (NT,) [s])`` instead of a launch grid, the
targets are landing targets (rows range major) and the table is keyed by them
(:mod:`learned.deploy.table_format`, ``key="landing"``): each is first turned into its full-stroke
launch target (:func:`sysid.control.landing.launch_for_landing`; a landing no launch gives, or
whose launch comes after the knot horizon, is left out with the reason), the knot source solves
those launch targets, and a profile is kept when its quantised knots, re-simulated, launch at full
stroke and the ball, flown (:func:`sysid.control.landing.landing_of`), lands within
``landing_tolerances`` (range [m], arrival time [s]) of the landing target. The hardware limits
and the final safety check are those of every table.

``model_hash`` is the first 16 hex digits of the SHA-256 of a canonical JSON description of
what produced the table (source kind, model, the full parameter set as loaded, knot grid, target
grid, calibration, tolerances) followed by the checkpoint file's bytes (if any).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from sysid._cli import AtomicOutputs, json_ready
from sysid._errors import InputError
from sysid.model.hybrid import FULL_STROKE_EPS, full_stroke
from sysid.control.targets import grid_targets

from learned._defaults import (DEFAULT_EXPORT_GRID, DEFAULT_LANDING_TOLERANCES, DEFAULT_TOLERANCES, MAX_TARGETS,
                              OUTPUT_FILES)
from learned.deploy import table_format
from learned.deploy.calibration import CLOCK_HZ, Calibration, calibrate, check_hardware_limits, quantise
from learned.deploy.sources import KnotsFn

__all__ = ["ExportResult", "check_checkpoint_limits", "export_table", "model_hash", "DEFAULT_GRID", "DEFAULT_TOLERANCES", "UNO_FLASH_B",
           "UNO_RAM_B", "PLAYER_FLASH_B", "PLAYER_RAM_B", "OUTPUT_FILES", "MAX_TARGETS", "DEFAULT_LANDING_TOLERANCES"]

DEFAULT_GRID = DEFAULT_EXPORT_GRID   # inside the rotor model's full-stroke set; with DEFAULT_TOLERANCES: learned._defaults
UNO_FLASH_B = 32_256                       # usable flash (bootloader takes the rest)
UNO_RAM_B = 2_048
PLAYER_FLASH_B = 4_096                     # player + Arduino core + Serial, upper estimate (docs/firmware.md)
PLAYER_RAM_B = 256                         # player + core RAM, upper estimate (docs/firmware.md: ~203 B)


@dataclass(frozen=True)
class ExportResult:
    """An exported profile table and the contents of its four files (:func:`export_table`).

    Attributes
    ----------
    doc : dict
        ``profiles.json``'s content (JSON-ready): the table, calibration, statistics, budget,
        the kept ``profiles`` and the ``left_out`` targets with their reasons.
    table : learned.deploy.table_format.ProfileTable
        The table (counts ``(P, K)`` of the ``P`` kept profiles).
    header, csv_text, json_text, report_text : str
        ``profiles.h``, ``profiles.csv``, ``profiles.json`` and ``report.txt``.
    """

    doc: dict
    table: Any
    header: str
    csv_text: str
    json_text: str
    report_text: str

    @property
    def files(self) -> dict[str, str]:
        """``{file name: text}`` in the order of :data:`OUTPUT_FILES`."""
        return dict(zip(OUTPUT_FILES, (self.header, self.csv_text, self.json_text, self.report_text)))

    @property
    def n_profiles(self) -> int:
        """Profiles kept in the table."""
        return len(self.doc["profiles"])

    @property
    def n_left_out(self) -> int:
        """Targets left out."""
        return len(self.doc["left_out"])

    def write(self, out_dir: Union[str, Path], *, force: bool = True, what: str = "export") -> "ExportResult":
        """Write the four files into ``out_dir`` (created if missing), all or none; returns ``self``.

        ``force=False`` refuses an existing folder; ``what`` names the folder in error messages.
        """
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise InputError(f"{what}: {str(out)!r} exists and is not a folder")
        if out.exists() and not force:
            raise InputError(f"{what}: {str(out)!r} exists (force=True replaces its files)")
        with AtomicOutputs() as ao:
            for name, text in self.files.items():
                ao.stage(out / name, lambda tmp, text=text: tmp.write_bytes(text.encode("utf-8")), what=what)
        return self


def check_checkpoint_limits(policy, hardware, checkpoint: Union[str, Path],
                            hardware_source: str = "the hardware's parameter file") -> None:
    """Refuse an inverse model (:class:`learned.inversion.network.InversePolicy`) read from ``checkpoint``
    whose force limit (``actuator.f_max`` of its stored parameter set) or knot bounds (``bounds``)
    exceed the hardware's ``actuator.f_max``: one-line :class:`~sysid.InputError` naming the
    checkpoint and the key."""
    what = f"checkpoint {checkpoint}"
    check_hardware_limits(policy.params.actuator.f_max, hardware, what, "actuator.f_max", hardware_source)
    net = getattr(policy, "net", None)
    if net is not None and hasattr(net, "lo"):
        check_hardware_limits(max(abs(float(net.lo)), abs(float(net.hi))), hardware, what, "bounds", hardware_source)


def model_hash(description: Mapping[str, Any], checkpoint_bytes: Optional[bytes] = None) -> str:
    """First 16 hex digits of SHA-256 over canonical JSON of ``description`` then the checkpoint bytes."""
    h = hashlib.sha256(json.dumps(json_ready(description), sort_keys=True, separators=(",", ":"),
                                  allow_nan=False).encode("utf-8"))
    if checkpoint_bytes is not None:
        h.update(b"\0checkpoint\0")
        h.update(checkpoint_bytes)
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- file contents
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
    targets (int16 omega + uint16 t: 4 B each; a landing-keyed table adds uint16 range + uint32
    arrival time, 6 B each) and the grid axes (2 B per value, 4 B per arrival time). Nothing in RAM.
    """
    counts_b = len(table_format.table_bytes(table))
    axes_b = 2 * (2 * n_profiles + len(table.grid_omega_rad_s) + len(table.grid_t_launch_s))
    if table.key == "landing":
        axes_b += 6 * n_profiles + 2 * len(table.grid_range_m) + 4 * len(table.grid_t_arrival_s)
    total = counts_b + axes_b
    flash = total + PLAYER_FLASH_B
    return {"counts_bytes": counts_b, "axes_bytes": axes_b, "table_bytes": total,
            "player_flash_bytes_estimate": PLAYER_FLASH_B, "flash_total_bytes": flash, "flash_bytes": UNO_FLASH_B,
            "flash_fits": flash <= UNO_FLASH_B, "flash_fraction": flash / UNO_FLASH_B,
            "ram_table_bytes": 0, "ram_player_bytes_estimate": PLAYER_RAM_B, "ram_bytes": UNO_RAM_B,
            "ram_fits": PLAYER_RAM_B <= UNO_RAM_B}


def _grid_line(doc: dict) -> str:
    g = doc["grid"]
    if doc.get("key") == "landing":
        text = (f"grid (landing targets): range {len(g['range_m'])} values {g['range_m'][0]:.4f}..{g['range_m'][-1]:.4f} m"
                f" x t_arrival {len(g['t_arrival_s'])} values {g['t_arrival_s'][0]:.5f}..{g['t_arrival_s'][-1]:.5f} s")
    else:
        text = (f"grid: omega {len(g['omega_rad_s'])} values {g['omega_rad_s'][0]:.4f}..{g['omega_rad_s'][-1]:.4f} rad/s"
                f" x t_launch {len(g['t_launch_s'])} values {g['t_launch_s'][0]:.5f}..{g['t_launch_s'][-1]:.5f} s")
    return text + f"; {doc['n_knots']} knots every {doc['knot_dt_s'] * 1e3:g} ms"


def _left_out_line(lo: dict) -> str:
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)
    text = f"omega {num(lo['target_omega_rad_s'], '.4f')} rad/s, t_launch {num(lo['target_t_launch_s'], '.5f')} s"
    if "target_range_m" in lo:
        text = f"landing {lo['target_range_m']:.4f} m at {lo['target_t_arrival_s']:.5f} s (launch {text})"
    return f"  {text}: {lo['reason']}"


def _report_text(doc: dict, extra: dict) -> str:
    cal, b, st = doc["calibration"], doc["budget"], doc["statistics"]
    L = [f"catapult-sysid profile table export (format {doc['format_version']}, model_hash {doc['model_hash']}, "
         f"crc16 0x{doc['crc16']:04x})",
         f"source: {doc['source']}; model {doc['model']}; {len(doc['profiles'])} profiles kept of {doc['n_targets']} "
         f"targets ({len(doc['left_out'])} left out)",
         _grid_line(doc),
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
    if doc.get("key") == "landing":
        L += ["", f"landing (quantised knots re-simulated and flown; tolerance {doc['tolerances']['range_m'] * 100:g} cm, "
                  f"{doc['tolerances']['t_arrival_s'] * 1e3:g} ms)"]
        for key, name, unit, scale in (("range_error_m", "range - target", "cm", 100.0),
                                       ("t_arrival_error_s", "t_arrival - target", "ms", 1e3)):
            s_ = st[key]
            L.append(f"  {name}: -" if s_["max_abs"] is None else
                     f"  {name}: mean {s_['mean'] * scale:+.4f}, RMS {s_['rms'] * scale:.4f}, max |.| "
                     f"{s_['max_abs'] * scale:.4f} {unit}")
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
        L.append(_left_out_line(lo))
    return "\n".join(L) + "\n"


def _final_check(table, cal: Calibration, knots_q: np.ndarray) -> None:
    """Refuse anything outside the duty range or the force limit (independent of the quantiser)."""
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
                 grid_t: Sequence[float], *, pwm_hz: Optional[float] = None,
                 supply_v: Optional[float] = None, tolerances: tuple[float, float] = DEFAULT_TOLERANCES,
                 progress: bool = True, knot_dt: Optional[float] = None, n_knots: int = 41,
                 checkpoint: Union[str, Path, None] = None,
                 extra_description: Optional[Mapping[str, Any]] = None, hardware=None,
                 hardware_source: str = "the hardware's parameter file",
                 landing_grid: Optional[tuple[Sequence[float], Sequence[float]]] = None,
                 landing_tolerances: tuple[float, float] = DEFAULT_LANDING_TOLERANCES) -> ExportResult:
    """Build and check the profile table of a target grid (module notes); writes nothing.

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
    extra_description
        More JSON-ready items for the hash (and ``profiles.json`` ``source_info``).
    hardware, hardware_source
        The hardware's parameter set (its ``actuator.f_max`` and ``driver.*`` make the calibration;
        None: those of ``params``) and how errors name it.
    landing_grid : (ranges (NR,), arrival times (NT,)), optional
        Landing targets [m], [s] instead of the launch grid (``grid_omega`` and ``grid_t`` None): a
        landing-keyed table (module notes).
    landing_tolerances
        ``(range [m], t_arrival [s])``: with ``landing_grid``, a quantised profile's flown landing
        must be this close to its landing target.

    Returns
    -------
    ExportResult
        The table and its four files' contents (:meth:`ExportResult.write` writes them).

    Raises
    ------
    InputError
        Bad grid or tolerances, calibration refused, nothing kept, or a table that fails the final
        safety check.
    """
    import torch

    from sysid.control.evaluation import evaluate_knots, knot_bounds
    from sysid.model.profiles import DEFAULT_KNOT_DT

    if source_kind not in ("shooting", "inverse", "inverse+shooting"):
        raise InputError(f"export: unknown source kind {source_kind!r}")
    knot_dt = DEFAULT_KNOT_DT if knot_dt is None else float(knot_dt)
    n_knots = int(n_knots)
    if not (knot_dt > 0 and n_knots >= 2):
        raise InputError(f"export: need knot_dt > 0 and at least 2 knots, got {knot_dt:g} s, {n_knots}")
    horizon = (n_knots - 1) * knot_dt
    land = landing_grid is not None
    if land and (grid_omega is not None or grid_t is not None):
        raise InputError("export: give a launch grid or a landing grid, not both")
    axes = ((("range", "m"), ("t_arrival", "s")) if land else (("omega", "rad/s"), ("t_launch", "s")))
    W, T = (np.asarray(a, dtype=float).reshape(-1) for a in (landing_grid if land else (grid_omega, grid_t)))
    for (name, unit), a in zip(axes, (W, T)):
        if a.size < 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise InputError(f"export: grid {name} values must be finite and > 0 {unit}")
        if np.any(np.diff(a) <= 0):
            raise InputError(f"export: grid {name} values must be strictly increasing")
    if not land and T.max() > horizon + 1e-12:
        raise InputError(f"export: target t_launch {T.max():g} s is past the knot horizon {horizon:g} s "
                         "(the player brakes after the last knot)")
    if W.size * T.size > MAX_TARGETS:
        raise InputError(f"export: at most {MAX_TARGETS} targets, got {W.size * T.size}")
    tol_r, tol_ta = (float(v) for v in landing_tolerances)
    if land and not (tol_r > 0 and tol_ta > 0 and math.isfinite(tol_r) and math.isfinite(tol_ta)):
        raise InputError(f"export: landing tolerances must be > 0, got {landing_tolerances}")
    tol_w, tol_t = (float(v) for v in tolerances)
    if not (tol_w > 0 and tol_t > 0 and math.isfinite(tol_w) and math.isfinite(tol_t)):
        raise InputError(f"export: tolerances must be > 0, got {tolerances}")
    ckpt_bytes = None
    if checkpoint is not None:
        try:
            ckpt_bytes = Path(checkpoint).read_bytes()
        except OSError as exc:
            raise InputError(f"export: cannot read checkpoint {str(checkpoint)!r} ({exc.strerror or exc})") from None

    if hardware is not None:
        check_hardware_limits(params.actuator.f_max, hardware, "export: the model's parameter set",
                              hardware_source=hardware_source)
    cal = calibrate(params, pwm_hz=pwm_hz, supply_v=supply_v, hardware=hardware)
    lo, hi = knot_bounds(model, params)
    landing_targets = None
    if land:
        from sysid.control.landing import launch_for_landing

        landing_targets = grid_targets(W, T)
        lt = launch_for_landing(landing_targets[:, 0], landing_targets[:, 1], params)
        targets = np.stack([lt.omega_rad_s, lt.t_launch_s], 1)
        has = lt.ok & (np.nan_to_num(lt.t_launch_s, nan=np.inf) <= horizon + 1e-12)
        pre = [None if has[i] else (lt.reasons[i] or f"its launch at {lt.t_launch_s[i]:.4f} s is past the knot "
                                    f"horizon {horizon:g} s") for i in range(len(has))]
    else:
        targets = grid_targets(W, T)
        has = np.ones(targets.shape[0], dtype=bool)
        pre = [None] * targets.shape[0]
    N = targets.shape[0]

    # --- the source (on the targets that have a launch target)
    sub = np.nonzero(has)[0]
    if sub.size == 0:
        raise InputError(f"export: none of the {N} landing targets has a launch (first: {pre[0]}); nothing to write")
    k_sub, r_sub, info = knots_fn(targets[sub])
    k_sub = np.asarray(k_sub, dtype=np.float64)
    r_sub = np.asarray(r_sub, dtype=bool).reshape(-1)
    info = dict(info or {})
    if k_sub.shape != (sub.size, n_knots) or r_sub.shape != (sub.size,):
        raise InputError(f"export: the knot source returned knots {k_sub.shape} and a mask {r_sub.shape}; "
                         f"expected ({sub.size}, {n_knots}) and ({sub.size},)")
    knots_raw = np.full((N, n_knots), np.nan)
    knots_raw[sub] = k_sub
    reach = np.zeros(N, dtype=bool)
    reach[sub] = r_sub
    reasons = list(pre)
    for j, i in enumerate(sub):
        reasons[i] = (info.get("reasons") or [None] * sub.size)[j]
    finite = np.all(np.isfinite(knots_raw), axis=1)
    for i in np.nonzero(reach & ~finite)[0]:
        reasons[i] = "source returned non-finite knots"
    knots_raw = np.where(has[:, None], knots_raw, 0.0)
    finite = finite | ~has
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
    r_q = np.full(N, np.nan)
    ta_q = np.full(N, np.nan)
    if idx.size:
        batch = torch.as_tensor(np.concatenate([knots_q_all[idx], clipped_src[idx]]), dtype=torch.float64)
        ev = evaluate_knots(model, params, batch, knot_dt)
        om, tl, th, la = (ev.omega.numpy(), ev.t.numpy(), ev.theta.numpy(), ev.launched.numpy())
        m = idx.size
        if land:
            from sysid.control.landing import landing_of

            full_q = full_stroke(la[:m], th[:m], theta_k)
            r_q[idx], ta_q[idx] = landing_of(np.where(full_q, om[:m], np.nan), th[:m], tl[:m], params)
        for j, i in enumerate(idx):
            if not la[j]:
                reach[i], reasons[i] = False, "quantised profile does not launch"
            elif not th[j] >= theta_k - FULL_STROKE_EPS:
                reach[i], reasons[i] = False, (f"quantised profile launches before the spring's end (theta "
                                               f"{th[j]:.4f} < theta_k {theta_k:g} rad)")
            elif land and not (abs(r_q[i] - landing_targets[i, 0]) <= tol_r
                               and abs(ta_q[i] - landing_targets[i, 1]) <= tol_ta):
                reach[i], reasons[i] = False, (f"quantised profile misses the landing: {r_q[i]:.4f} m at "
                                               f"{ta_q[i]:.5f} s (tolerance {tol_r * 100:g} cm, {tol_ta * 1e3:g} ms)")
            elif not land and (abs(om[j] - targets[i, 0]) > tol_w or abs(tl[j] - targets[i, 1]) > tol_t):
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
    if land:
        grid = {"range_m": [float(v) for v in W], "t_arrival_s": [float(v) for v in T]}
        tol = {"range_m": tol_r, "t_arrival_s": tol_ta, "omega_rad_s": tol_w, "t_s": tol_t}
    else:
        grid = {"omega_rad_s": [float(v) for v in W], "t_launch_s": [float(v) for v in T]}
        tol = {"omega_rad_s": tol_w, "t_s": tol_t}
    source_info = json_ready(info.get("summary") or {})
    description = {"export": "learned.export", "format_version": 1, "source": source_kind, "model": model.name,
                   "params": params.to_dict(), "knot_dt_s": knot_dt, "n_knots": n_knots, "grid": grid,
                   "calibration": cal.to_dict(), "tolerances": tol, "extra": json_ready(dict(extra_description or {}))}
    mhash = model_hash(description, ckpt_bytes)
    if land:
        kw_key = {"key": "landing", "target_range_m": landing_targets[keep, 0].copy(),
                  "target_t_arrival_s": landing_targets[keep, 1].copy(), "grid_range_m": W.copy(),
                  "grid_t_arrival_s": T.copy(),
                  # the launch "axes" of a landing-keyed table: the extremes of its launch targets
                  "grid_omega_rad_s": np.array([targets[keep, 0].min(), targets[keep, 0].max()]),
                  "grid_t_launch_s": np.array([targets[keep, 1].min(), targets[keep, 1].max()])}
    else:
        kw_key = {"grid_omega_rad_s": W.copy(), "grid_t_launch_s": T.copy()}
    table = table_format.ProfileTable(
        counts=counts, knot_dt_s=knot_dt, pwm_hz=cal.pwm_hz, pwm_top=cal.pwm_top, count_max=cal.count_max,
        newtons_per_count=cal.newtons_per_count, model_hash=mhash, target_omega_rad_s=targets[keep, 0].copy(),
        target_t_launch_s=targets[keep, 1].copy(), **kw_key)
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
    if land:
        for pr, i in zip(profiles, keep):
            pr.update(target_range_m=float(landing_targets[i, 0]), target_t_arrival_s=float(landing_targets[i, 1]),
                      predicted_landing={"range_m": float(r_q[i]), "t_arrival_s": float(ta_q[i])})
        for lo_, i in zip(left_out, left):
            lo_.update(target_range_m=float(landing_targets[i, 0]), target_t_arrival_s=float(landing_targets[i, 1]))
    doc = {"format_version": int(getattr(table, "format_version", 1)), "knot_dt_s": knot_dt, "n_knots": n_knots,
           "pwm_hz": cal.pwm_hz, "pwm_top": cal.pwm_top, "count_max": cal.count_max,
           "newtons_per_count": cal.newtons_per_count, "bits": int(table.bits), "model_hash": mhash, "crc16": crc,
           "source": source_kind, "source_info": source_info, "model": model.name, "key": table.key, "grid": grid,
           "calibration": cal.to_dict(), "tolerances": tol, "n_targets": N, "statistics": stats,
           "budget": _budget(table, keep.size, n_knots), "profiles": profiles, "left_out": left_out}
    if land:
        doc["statistics"]["range_error_m"] = _stats(r_q[keep] - landing_targets[keep, 0])
        doc["statistics"]["t_arrival_error_s"] = _stats(ta_q[keep] - landing_targets[keep, 1])
    doc = json_ready(doc)
    json_text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
    csv_text = _csv_text(doc)
    report = _report_text(doc, info)
    return ExportResult(doc=doc, table=table, header=header, csv_text=csv_text, json_text=json_text,
                        report_text=report)
