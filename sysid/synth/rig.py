"""The virtual rig: synthetic camera-tracking recordings of the catapult, in the dataset format.

Until the lab's recordings arrive, the rig stands in for the real catapult and its 6000 fps
camera. It simulates every trial with the rotordynamics model (:class:`sysid.model.rotor.RotorModel`)
and renders what the tracking software would export (``datasets/README.md``), with the
imperfections of a real recording and a low-speed friction effect that the plain model of
``configs/catapult.yaml`` does not have. Command line::

    python -m sysid.rig --config configs/catapult.yaml --profiles SPEC --trials 5 --seed S --out DIR
        [--format csv.gz|csv|parquet]

``SPEC`` is ``v1`` or ``v2`` (the 20 and 30 profiles of ``datasets/virtual-rig-v1``, ``-v2``), a YAML file (a list of
``{id, kind: poly, f0_N, t_d_s, n}`` / ``{id, kind: knots, knot_dt_s, knots_N: [...]}``), or an
inline list ``poly:T_D:N[:F0],knots:F1;F2;...[@DT]``. ``DIR`` receives ``manifest.csv``,
``trials/<trial_id>.csv.gz``, ``README.md`` and ``truth.json`` (the rig's true parameters: no
fitter or network may read it). All files are written atomically; the same command reproduces
them byte for byte (fixed seed, fixed float formatting, gzip with ``mtime=0``) on a machine with
the same library versions.

What the rig does (all trials of a run in ONE batched :func:`sysid.solver.simulator.simulate` call)
----------------------------------------------------------------------------------------------
* **Friction** (:class:`LowSpeedFriction`, law ``rig_low_speed``): besides the config's Coulomb
  level and a Stribeck drop from the breakaway level, the rotor's sleeve bearing carries a
  viscous film (grease, or the ferrofluid of a voice-coil gap) that shears thin::

      F(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2) + c_f (sqrt(v^2 + eps^2) - eps) exp(-(v/v_f)^2)

  with ``F_c, F_s, v_s`` = ``friction.coulomb, static, stribeck_velocity``, ``eps = v_s / 10``,
  ``c_f = kappa * actuator.damping`` and ``v_f = lam * v_s`` (``kappa, lam``: constants of the
  rig, in ``truth.json``). At low sliding speed the film drags like a very stiff damper
  (``c_f`` several times the lumped damping); above ``~v_f`` its apparent viscosity collapses
  (shear thinning, film heating) and the extra drag fades. The breakaway force is unchanged, so
  release times are the model's; but a leg released while the command is still high cannot push
  the rotor through the film's drag peak (~2 N at ~0.1 m/s): it creeps, slowly turning the spring
  (the velocity-strengthening branch is stable, so this is creep, not stick-slip), until the
  command has fallen or the growing spring force breaks it through, then snaps out as usual.
  Slow releases (commands that stay above ~1 N) thus actuate tens of milliseconds later, while a
  fast drop to zero or below passes the peak within a few milliseconds and launches almost as
  the plain model says. A command that rises again during the creep stops the leg (a stuck trial).
* **Trial-to-trial variation**: each trial draws its own friction, damping, rotor mass and spring
  parameters (log-normal, ~1-3 %, :attr:`RigSettings.variation`).
* **Camera**: 6000 fps; the trigger is not synchronised: the command starts 5-25 ms after the
  first frame (uniform). The image frame is rotated and offset relative to the femur frame (fixed
  per run, plus a few hundredths of a millimetre per trial). Markers: the pivot at the knee, the
  base marker on the femur axis at ``r_base_mm``, the arm marker on the leg axis at ``r_arm_mm``;
  Gaussian tracking noise (0.05 mm per coordinate), and dropouts (gaps of 1-6 frames, on the leg's
  marker more often while it moves fast: motion blur).
* **After launch** (a rig approximation; the simulator stops at launch): the unloaded arm keeps
  turning at its launch rate and decelerates uniformly to rest, at ``theta_max`` (deceleration
  ``omega^2 / (2 (theta_max - theta_L))``, at least :attr:`RigSettings.post_decel_min_rad_s2`, so
  that a slow fizzle stops within a few milliseconds). A trial that never launches holds its last
  simulated angle. Before the command the leg rests at ``theta0``.
* Between the simulator's dense points (~1 ms apart) theta is interpolated by a cubic Hermite
  spline with theta_dot as its derivative (:class:`scipy.interpolate.CubicHermiteSpline`).
"""

from __future__ import annotations

import dataclasses
import gzip
import io
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import pandas as pd
import torch
import yaml

from sysid._cli import ArgumentParser, AtomicOutputs, parse_float, run_cli
from sysid._errors import InputError
from sysid.data.format import MANIFEST, MANIFEST_COLUMNS, MARKER_COLUMNS, TIME_COLUMN, ProfileSpec, DatasetError
from sysid.model.friction import AbstractFriction, register_friction_law, temporary_friction_law
from sysid.model.params import CatapultParams, default_config_path, load_params
from sysid.model.profiles import AbstractProfile, Knots, MixedProfile, PolyDecay
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

__all__ = [
    "LowSpeedFriction",
    "RigSettings",
    "RigProfile",
    "RigTrial",
    "RigRun",
    "RIG_LAW",
    "V1_PROFILES",
    "batch_profile",
    "parse_profiles",
    "run_rig",
    "compare_with_plain",
    "write_dataset",
    "trial_csv",
    "main",
    "build_parser",
]

RIG_LAW = "rig_low_speed"
PROG = "python -m sysid.rig"
FLOAT_FORMATS = {TIME_COLUMN: "%.7f", **{c: "%.4f" for c in MARKER_COLUMNS}}


# ============================================================================ friction
class LowSpeedFriction(AbstractFriction):
    """Rotor friction with a shear-thinning film that drags hard at low sliding speed (module notes).

    ``F(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2) + c_f (sqrt(v^2 + eps^2) - eps) exp(-(v/v_f)^2)`` [N]
    with ``c_f = kappa * actuator.damping`` [N s/m], ``v_f = lam * friction.stribeck_velocity``
    [m/s] and ``eps = friction.stribeck_velocity / 10`` (a smooth, even stand-in for ``|v|``).
    ``F(0) = F_s``: the breakaway force is the config's.

    Parameters
    ----------
    kappa : float
        Low-speed drag of the film, in units of ``actuator.damping`` (dimensionless, >= 0).
    lam : float
        Speed at which the film thins out, in units of ``friction.stribeck_velocity`` (> 0).
    """

    name = RIG_LAW

    def __init__(self, kappa: float = 5.0, lam: float = 3.0):
        if not (math.isfinite(kappa) and kappa >= 0 and math.isfinite(lam) and lam > 0):
            raise InputError(f"LowSpeedFriction: kappa must be >= 0 and lam > 0, got {kappa!r}, {lam!r}")
        self.kappa, self.lam = float(kappa), float(lam)

    def kinetic(self, v: Any, p) -> Any:
        fr = p.friction
        xp = torch if isinstance(v, torch.Tensor) else np
        vs = fr.stribeck_velocity
        eps = 0.1 * vs
        c_f = self.kappa * p.actuator.damping
        u = v / (self.lam * vs)
        film = c_f * (xp.sqrt(v * v + eps * eps) - eps) * xp.exp(-(u * u))       # shear-thinning film drag
        return fr.coulomb + (fr.static - fr.coulomb) * xp.exp(-((v / vs) ** 2)) + film

    def static(self, p) -> Any:
        return p.friction.static

    def max_slope(self, p) -> Any:
        # Stribeck part: sqrt(2/e) (F_s - F_c) / v_s.  Film: |d/dv| <= c_f max_u e^{-u^2} (1 + 2 u^2)
        # = 2 e^{-1/2} c_f < 1.22 c_f (using sqrt(v^2+eps^2) - eps <= |v| and |v| / sqrt(v^2+eps^2) <= 1).
        fr = p.friction
        return ((fr.static - fr.coulomb) * math.sqrt(2.0 / math.e) / fr.stribeck_velocity
                + 1.22 * self.kappa * p.actuator.damping)

    def film_peak(self, p) -> Any:
        """Largest film drag [N] (about ``0.43 c_f v_f``, at ``v ~ v_f / sqrt 2``)."""
        v = np.linspace(0.0, 4.0, 4001) * self.lam * float(p.friction.stribeck_velocity)
        vs = float(p.friction.stribeck_velocity)
        eps = 0.1 * vs
        c_f = self.kappa * float(p.actuator.damping)
        return float(np.max(c_f * (np.sqrt(v * v + eps * eps) - eps) * np.exp(-(v / (self.lam * vs)) ** 2)))

    def constants(self) -> dict[str, float]:
        return {"kappa": self.kappa, "lam": self.lam}


register_friction_law(LowSpeedFriction())


def batch_profile(specs: Sequence[ProfileSpec], dtype=torch.float64) -> AbstractProfile:
    """One profile object with a row per spec: ``PolyDecay``, ``Knots`` or a :class:`MixedProfile`.

    Knot rows of different lengths are padded with their last value (held anyway); all knot rows
    must share one ``knot_dt_s``.
    """
    if not specs:
        raise InputError("batch_profile: no profiles")
    is_poly = torch.tensor([s.kind == "poly" for s in specs])
    knot_dts = {s.knot_dt_s for s in specs if s.kind == "knots"}
    if len(knot_dts) > 1:
        raise InputError(f"profiles: all knot profiles of one run must share knot_dt_s (got {sorted(knot_dts)})")
    f0 = [s.f0_N if s.kind == "poly" else 0.0 for s in specs]
    td = [s.t_d_s if s.kind == "poly" else 1.0 for s in specs]
    n = [s.n if s.kind == "poly" else 1.0 for s in specs]
    poly = PolyDecay(f0, td, n, dtype=dtype)
    if bool(is_poly.all()):
        return poly
    K = max(len(s.knots_N) for s in specs if s.kind == "knots")
    rows = []
    for s in specs:
        v = list(s.knots_N) if s.kind == "knots" else [0.0]
        rows.append(v + [v[-1]] * (K - len(v)))
    knots = Knots(torch.tensor(rows, dtype=dtype), knot_dt=knot_dts.pop(), dtype=dtype)
    if not bool(is_poly.any()):
        return knots
    return MixedProfile(poly, knots, is_poly)


# ============================================================================ settings and profiles
@dataclass(frozen=True)
class RigProfile:
    """A profile of a rig run: its id and command."""

    profile_id: str
    spec: ProfileSpec


@dataclass(frozen=True)
class RigSettings:
    """Everything the rig adds to the parameter file (all of it goes to ``truth.json``).

    Attributes
    ----------
    kappa, lam : float
        :class:`LowSpeedFriction` constants (dimensionless).
    variation : dict
        Relative standard deviation of the log-normal trial-to-trial variation, by dotted
        parameter name.
    fps : float
        Camera frame rate [1/s].
    trigger_offset_s : (float, float)
        Range of the command start after the first frame [s] (uniform).
    rotation_rad : (float, float)
        Range of the image frame's rotation relative to the femur frame [rad] (drawn once per run).
    pivot_mm : (float, float, float, float)
        Ranges ``(x_lo, x_hi, y_lo, y_hi)`` of the knee's image position [mm] (once per run).
    pivot_jitter_mm : float
        Per-trial shift of the whole rig in the image [mm] (standard deviation).
    r_base_mm, r_arm_mm : float
        Distances of the base marker (femur axis) and the arm marker (leg axis) from the knee [mm].
    noise_mm : float
        Tracking noise [mm] per coordinate and frame (standard deviation).
    dropouts_per_s : (float, float, float)
        Mean number of tracking gaps per second of recording, pivot / base / arm.
    dropout_frames : (int, int)
        Range of a gap's length [frames].
    post_launch_s : float
        Recording after a full-stroke launch [s].
    stuck_record_s : float
        Recording after the command start when the leg does not launch, or fizzles (launches
        before the spring's end) [s].
    t_end_s : float
        Simulation horizon [s].
    post_decel_min_rad_s2 : float
        Smallest post-launch deceleration of the unloaded arm [rad/s^2].
    """

    kappa: float = 5.0
    lam: float = 3.0
    variation: dict = field(default_factory=lambda: {
        "friction.coulomb": 0.015, "friction.static": 0.01, "friction.stribeck_velocity": 0.03,
        "actuator.damping": 0.015, "actuator.mass": 0.01, "extensor.f_pl": 0.005, "extensor.k": 0.003,
    })
    fps: float = 6000.0
    trigger_offset_s: tuple[float, float] = (0.005, 0.025)
    rotation_rad: tuple[float, float] = (-0.6, 0.6)
    pivot_mm: tuple[float, float, float, float] = (90.0, 130.0, 60.0, 90.0)
    pivot_jitter_mm: float = 0.03
    r_base_mm: float = 35.0
    r_arm_mm: float = 45.0
    noise_mm: float = 0.05
    dropouts_per_s: tuple[float, float, float] = (2.0, 2.0, 8.0)
    dropout_frames: tuple[int, int] = (1, 6)
    post_launch_s: float = 0.03
    stuck_record_s: float = 0.30
    t_end_s: float = 0.40
    post_decel_min_rad_s2: float = 5000.0

    def law(self) -> LowSpeedFriction:
        return LowSpeedFriction(self.kappa, self.lam)

    @property
    def version(self) -> str:
        """``v1`` or ``v2`` for the film of that bundled dataset, else ``kappa=K lam=L``."""
        film = (float(self.kappa), float(self.lam))
        if film == (5.0, 3.0):
            return "v1"
        if film == V2_FILM:
            return "v2"
        return f"kappa={self.kappa:g} lam={self.lam:g}"


def _poly(pid, t_d, n, f0=3.0):
    return RigProfile(pid, ProfileSpec("poly", f0_N=f0, t_d_s=t_d, n=n))


def _knots(pid, values, dt=0.005):
    return RigProfile(pid, ProfileSpec("knots", knot_dt_s=dt, knots_N=tuple(float(v) for v in values)))


_K = 41  # knots of the v1 profiles: 0.2 s at 5 ms
#: The 20 profiles of ``datasets/virtual-rig-v1``: fast and slow releases, poly and knots. The
#: plain model launches them at 79.8 (k10, the slowest full stroke it can do) to 99.0 rad/s (k01, k02).
V1_PROFILES: tuple[RigProfile, ...] = (
    _poly("p01", 0.01, 1.0), _poly("p02", 0.02, 2.0), _poly("p03", 0.05, 0.5), _poly("p04", 0.05, 2.0),
    _poly("p05", 0.10, 2.0), _poly("p06", 0.10, 4.0), _poly("p07", 0.20, 8.0), _poly("p08", 0.15, 0.5),
    _poly("p09", 0.20, 1.0), _poly("p10", 0.30, 1.0),
    _knots("k01", [3.0] * 8 + [-3.0] * 33),                       # PHYSICS.md reference profile
    _knots("k02", [3.0] + [-3.0] * (_K - 1)),                     # fastest drop
    _knots("k03", [3.0] + [-1.0] * (_K - 1)),
    _knots("k04", [round(3.0 - 6.0 * i / (_K - 1), 6) for i in range(_K)]),   # linear 3 -> -3 N
    _knots("k05", [3.0] + [0.0] * (_K - 1)),
    _knots("k06", [3.0] + [1.0] * (_K - 1)),
    _knots("k07", [3.0] + [1.8] * (_K - 1)),                      # held at 1.8 N
    _knots("k08", [3.0] + [2.0] * 10 + [1.0] * 10 + [0.0] * (_K - 21)),     # 50 ms staircase 3, 2, 1, 0 N
    _knots("k09", [3.0] + [2.2] * (_K - 1)),                      # held at 2.2 N: plain 82.4 rad/s
    _knots("k10", [3.0, 2.5] + [3.0] * (_K - 2)),                 # plain model's slowest full stroke
)

#: Film constants of ``datasets/virtual-rig-v2`` (``--kappa 2.5 --lam 14``): a weaker film than v1's
#: (``kappa 5, lam 3``) that thins out at a ~5x higher sliding speed (``v_f = 0.7 m/s``), so that it
#: still drags during the first part of the stroke. Fast drops (commands at or below 0 N) pay little
#: (2-10 ms, 1-4 rad/s); releases that keep the command above ~1.5 N creep through it for 35-80 ms
#: and launch below 80 rad/s (the paper's failing regime).
V2_FILM: tuple[float, float] = (2.5, 14.0)
#: The 30 profiles of ``datasets/virtual-rig-v2``: the 20 of v1 and 10 slow releases (commands held
#: at 0.5-2.5 N after the 3 N hold, a slow staircase, slow polynomial decays).
V2_PROFILES: tuple[RigProfile, ...] = V1_PROFILES + (
    _knots("h05", [3.0] + [0.5] * (_K - 1)), _knots("h12", [3.0] + [1.2] * (_K - 1)),
    _knots("h15", [3.0] + [1.5] * (_K - 1)), _knots("h20", [3.0] + [2.0] * (_K - 1)),
    _knots("h24", [3.0] + [2.4] * (_K - 1)), _knots("h25", [3.0] + [2.5] * (_K - 1)),
    _knots("h26", [3.0] + [2.4] * 20 + [1.5] * (_K - 21)),       # 100 ms at 2.4 N, then 1.5 N
    _poly("s01", 0.40, 1.0), _poly("s02", 0.30, 2.0), _poly("s03", 0.50, 0.5),
)


def parse_profiles(spec: str) -> tuple[RigProfile, ...]:
    """Profiles from ``--profiles``: ``v1``, ``v2``, a YAML file, or an inline list (module notes).

    Raises
    ------
    InputError
        Unknown name, unreadable file, or a malformed entry (one line naming it).
    """
    text = spec.strip()
    if not text:
        raise InputError("--profiles: empty")
    if text == "v1":
        return V1_PROFILES
    if text == "v2":
        return V2_PROFILES
    p = Path(text)
    if p.suffix.lower() in (".yaml", ".yml") or p.is_file():
        return _profiles_from_yaml(p)
    out = []
    for k, item in enumerate(s.strip() for s in text.split(",")):
        where = f"--profiles: item {k + 1} ({item!r})"
        kind, sep, body = item.partition(":")
        if not sep:
            raise InputError(f"{where}: expected poly:T_D:N[:F0] or knots:F1;F2;...[@DT]")
        try:
            if kind == "poly":
                parts = body.split(":")
                if len(parts) not in (2, 3):
                    raise InputError(f"{where}: expected poly:T_D:N[:F0]")
                t_d, n = parse_float(parts[0], f"{where}: t_d"), parse_float(parts[1], f"{where}: n")
                f0 = parse_float(parts[2], f"{where}: f0") if len(parts) == 3 else 3.0
                ps = ProfileSpec("poly", f0_N=f0, t_d_s=t_d, n=n)
            elif kind == "knots":
                vals, _, dt_text = body.partition("@")
                dt = parse_float(dt_text, f"{where}: knot interval") if dt_text else 0.005
                values = tuple(parse_float(v, f"{where}: knot {j + 1}") for j, v in enumerate(vals.split(";")))
                ps = ProfileSpec("knots", knot_dt_s=dt, knots_N=values)
            else:
                raise InputError(f"{where}: unknown profile kind {kind!r} (expected poly or knots)")
        except DatasetError as exc:
            raise InputError(f"{where}: {exc}") from None
        out.append(RigProfile(f"{'p' if kind == 'poly' else 'k'}{k + 1:02d}", ps))
    return tuple(out)


def _profiles_from_yaml(path: Path) -> tuple[RigProfile, ...]:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError(f"--profiles: {str(path)!r} not found") from None
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"--profiles: cannot read {str(path)!r} ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, list) or not data:
        raise InputError(f"--profiles: {path}: expected a non-empty list of profiles")
    out, ids = [], set()
    for k, item in enumerate(data):
        where = f"--profiles: {path}: entry {k + 1}"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected a mapping")
        pid = str(item.get("id", "")).strip()
        if not pid or not re.fullmatch(r"[A-Za-z0-9_.-]+", pid):
            raise InputError(f"{where}: 'id' must be a non-empty name of letters, digits, '_', '-', '.'")
        if pid in ids:
            raise InputError(f"{where}: duplicated id {pid!r}")
        ids.add(pid)
        try:
            kind = item.get("kind")
            if kind == "poly":
                ps = ProfileSpec("poly", f0_N=float(item.get("f0_N", 3.0)), t_d_s=float(item["t_d_s"]), n=float(item["n"]))
            elif kind == "knots":
                ps = ProfileSpec("knots", knot_dt_s=float(item.get("knot_dt_s", 0.005)),
                                 knots_N=tuple(float(v) for v in item["knots_N"]))
            else:
                raise InputError(f"{where}: unknown kind {kind!r} (expected poly or knots)")
        except KeyError as exc:
            raise InputError(f"{where}: missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: {exc}") from None
        out.append(RigProfile(pid, ps))
    return tuple(out)


# ============================================================================ simulation and rendering
@dataclass(frozen=True, eq=False)
class RigTrial:
    """One synthetic trial: the truth and the exported table.

    Attributes
    ----------
    trial_id, profile_id : str
    spec : ProfileSpec
    overrides : dict
        This trial's parameter values (dotted names) that differ from the parameter file.
    trigger_offset_s : float
        Camera time of the command start [s].
    result : dict
        The simulator's summary of this trial (launched, t_launch_s, omega_launch_rad_s, ...).
    t_s : ndarray, shape (N,)
        Camera time of the frames [s].
    theta_rad : ndarray, shape (N,)
        The true leg angle at the frames [rad] (no noise).
    table : pandas.DataFrame
        The exported columns (``t_s`` and the markers [mm], NaN for dropouts), unrounded.
    """

    trial_id: str
    profile_id: str
    spec: ProfileSpec
    overrides: dict
    trigger_offset_s: float
    result: dict
    t_s: np.ndarray
    theta_rad: np.ndarray
    table: pd.DataFrame


@dataclass(frozen=True, eq=False)
class RigRun:
    """The outcome of :func:`run_rig`: the trials and the truth (``truth.json``'s content)."""

    trials: tuple[RigTrial, ...]
    truth: dict
    seed: int


def _dense_theta(row: dict[str, np.ndarray]):
    """Strictly increasing ``(t, theta, theta_dot)`` of a dense trajectory row (last point wins at a repeated time)."""
    t, th, om = row["t"], row["theta"], row["theta_dot"]
    keep = np.append(np.diff(t) > 0, True)
    return t[keep], th[keep], om[keep]


def _theta_at(t: np.ndarray, dense: tuple, theta0: float, theta_max: float, launched: bool,
              decel_min: float) -> np.ndarray:
    """True leg angle [rad] at simulation times ``t`` [s] (0 = command start), shape ``(N,)``."""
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
    a = max(oml * oml / (2.0 * (theta_max - thl)), decel_min)     # uniform deceleration to rest
    tau = np.minimum(t[after] - tl, oml / a)
    out[after] = thl + oml * tau - 0.5 * a * tau * tau
    return out


def _marker_table(theta: np.ndarray, t_cam: np.ndarray, rot: float, pivot: np.ndarray, settings: RigSettings,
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


def _run_rig(params: CatapultParams, profiles: Sequence[RigProfile], trials: int, seed: int,
            settings: RigSettings = RigSettings(), *, progress: bool = False) -> RigRun:
    """Simulate ``trials`` trials of each profile on the virtual rig (one batched simulation).

    Parameters
    ----------
    params
        The parameter file's set (the "plain" model); the rig replaces its friction law by
        :class:`LowSpeedFriction` and varies it per trial.
    profiles
        The commands (distinct ids).
    trials
        Trials per profile (>= 1).
    seed
        Seed of everything random (NumPy ``default_rng``).
    settings
        The rig's constants.
    progress
        tqdm progress bar over the rendering of the trials.

    Returns
    -------
    RigRun
    """
    if trials < 1:
        raise InputError(f"--trials must be >= 1, got {trials}")
    ids = [p.profile_id for p in profiles]
    if len(set(ids)) != len(ids):
        raise InputError("profiles: duplicated profile id")
    rng = np.random.default_rng(seed)
    P = len(profiles)
    B = P * trials
    rows = [(prof, k) for prof in profiles for k in range(trials)]
    base = params.to_dict()
    # ---- random draws, in a fixed order
    overrides: dict[str, np.ndarray] = {}
    for key in sorted(settings.variation):
        g, _, name = key.partition(".")
        v0 = base[g][name]
        overrides[key] = v0 * np.exp(settings.variation[key] * rng.standard_normal(B))
    offsets = rng.uniform(*settings.trigger_offset_s, size=B)
    rot = float(rng.uniform(*settings.rotation_rad))
    pv = np.array([rng.uniform(settings.pivot_mm[0], settings.pivot_mm[1]),
                   rng.uniform(settings.pivot_mm[2], settings.pivot_mm[3])])
    jitter = rng.normal(0.0, settings.pivot_jitter_mm, size=(B, 2))
    # ---- one batched simulation of every trial
    p_rig = params.replace(**{"friction.law": RIG_LAW},
                           **{k: torch.tensor(v, dtype=torch.float64) for k, v in overrides.items()})
    p_rig.validate("rig")
    profile = batch_profile([prof.spec for prof, _ in rows])
    res = simulate(RotorModel(), p_rig, profile, dense=True, t_end=settings.t_end_s)
    theta0, theta_max = float(params.leg.theta0), float(params.leg.theta_max)
    theta_k = float(params.extensor.theta_k)
    out = []
    items = range(B)
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="rendering trials", unit="trial", leave=False, file=sys.stderr, disable=None)
    for i in items:
        prof, k = rows[i]
        summ = res.summary(i)
        launched = bool(summ["launched"])
        dense = _dense_theta(res.trajectory.row(i))
        full = launched and summ["theta_launch_rad"] >= theta_k - 1e-6       # a fizzle is recorded as stuck
        rec = (summ["t_launch_s"] + settings.post_launch_s) if full else settings.stuck_record_s
        duration = offsets[i] + min(rec, settings.t_end_s)
        n = int(math.floor(duration * settings.fps)) + 1
        t_cam = np.arange(n) / settings.fps
        t_sim = t_cam - offsets[i]
        theta = _theta_at(t_sim, dense, theta0, theta_max, launched, settings.post_decel_min_rad_s2)
        omega = np.gradient(theta, 1.0 / settings.fps)
        table = _marker_table(theta, t_cam, rot, pv + jitter[i], settings, rng, omega)
        tid = f"{prof.profile_id}_t{k + 1}"
        ov = {key: float(v[i]) for key, v in overrides.items()}
        keep = {kk: summ[kk] for kk in ("launched", "t_release_s", "t_launch_s", "omega_launch_rad_s", "theta_launch_rad")}
        out.append(RigTrial(trial_id=tid, profile_id=prof.profile_id, spec=prof.spec, overrides=ov,
                            trigger_offset_s=float(offsets[i]), result=keep, t_s=t_cam, theta_rad=theta, table=table))
    truth = {
        "generator": f"sysid.rig (virtual rig {settings.version})",
        "warning": "the rig's true parameters: no fitter or network may read this file",
        "seed": int(seed),
        "trials_per_profile": int(trials),
        "base_parameters": base,
        "friction_law": {"name": RIG_LAW, **settings.law().constants(),
                         "formula": "F(v) = coulomb + (static - coulomb) exp(-(v/v_s)^2) + kappa damping "
                                    "(sqrt(v^2 + eps^2) - eps) exp(-(v/(lam v_s))^2), v_s = stribeck_velocity, "
                                    "eps = v_s / 10; breakaway = static"},
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(settings).items()},
        "camera": {"rotation_rad": rot, "pivot_mm": pv.tolist(),
                   "post_launch": "unloaded arm decelerates uniformly from its launch rate to rest at theta_max "
                                  "(deceleration at least post_decel_min_rad_s2)"},
        "trials": [{"trial_id": tr.trial_id, "profile_id": tr.profile_id, "trigger_offset_s": tr.trigger_offset_s,
                    "pivot_jitter_mm": jitter[i].tolist(), "parameters": tr.overrides, **tr.result}
                   for i, tr in enumerate(out)],
    }
    return RigRun(trials=tuple(out), truth=truth, seed=int(seed))


def _compare_with_plain(params: CatapultParams, profiles: Sequence[RigProfile],
                       settings: RigSettings = RigSettings()) -> pd.DataFrame:
    """Launches of the plain model (the parameter file) and of the rig's nominal model, per profile.

    Returns
    -------
    pandas.DataFrame
        ``profile_id, plain_launched, plain_t_launch_s, plain_omega_rad_s, rig_launched,
        rig_t_launch_s, rig_omega_rad_s`` (two batched simulations, no variation, no noise).
    """
    prof = batch_profile([p.spec for p in profiles])
    a = simulate(RotorModel(), params, prof, t_end=settings.t_end_s)
    b = simulate(RotorModel(), params.replace(**{"friction.law": RIG_LAW}), prof, t_end=settings.t_end_s)
    return pd.DataFrame({
        "profile_id": [p.profile_id for p in profiles],
        "plain_launched": a.launched.numpy(), "plain_t_launch_s": a.t_launch.numpy(),
        "plain_omega_rad_s": a.omega_launch.numpy(),
        "rig_launched": b.launched.numpy(), "rig_t_launch_s": b.t_launch.numpy(), "rig_omega_rad_s": b.omega_launch.numpy(),
    })


# ============================================================================ writing
def trial_csv(table: pd.DataFrame) -> str:
    """CSV text of a trial table with the format's fixed float formatting (empty cell for NaN)."""
    cols = []
    for c in table.columns:
        v = table[c].to_numpy()
        s = np.char.mod(FLOAT_FORMATS[c], v).astype(object)
        s[np.isnan(v)] = ""
        cols.append(s)
    lines = [",".join(table.columns)]
    lines.extend(",".join(r) for r in zip(*cols))
    return "\n".join(lines) + "\n"


def _gzip(text: str) -> bytes:
    return gzip.compress(text.encode("ascii"), compresslevel=9, mtime=0)


def _parquet_bytes(text: str) -> bytes:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise InputError("--format parquet needs pyarrow (pip install pyarrow)") from None
    df = pd.read_csv(io.StringIO(text))
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def manifest_csv(run: RigRun, files: Sequence[str]) -> str:
    """The manifest text of a rig run (``notes`` marks every row synthetic)."""
    buf = io.StringIO()
    import csv

    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*MANIFEST_COLUMNS, "notes"])
    note = f"synthetic: virtual rig (python -m sysid.rig, seed {run.seed}); not a recording"
    for tr, f in zip(run.trials, files):
        mf = tr.spec.manifest_fields()
        w.writerow([tr.trial_id, tr.profile_id, f, _fps_text(run), tr.spec.kind,
                    mf["f0_N"], mf["t_d_s"], mf["n"], mf["knot_dt_s"], mf["knots_N"], note])
    return buf.getvalue()


def _fps_text(run: RigRun) -> str:
    return f"{run.truth['settings']['fps']:g}"


def readme_text(run: RigRun, command: str) -> str:
    """The dataset's README: how it was made and how to regenerate it (no true parameter values)."""
    n_prof = len({t.profile_id for t in run.trials})
    return f"""# Virtual-rig dataset (synthetic)

Synthetic camera-tracking recordings of the grasshopper-leg catapult, made by the virtual rig
(`sysid/rig.py`), **not** recordings of the lab's catapult. {n_prof} force profiles x
{run.truth['trials_per_profile']} trials = {len(run.trials)} trials, in the dataset format of
`datasets/README.md` (`manifest.csv` + one `trials/<trial_id>.<ext>` table per trial, 6000 fps,
markers in mm in a rotated and offset image frame).

How it was made: every trial was simulated (one batched run of the rotordynamics model) with the
parameters of the config file, but with the rig's own rotor friction (a low-speed effect that the
plain model does not have), small trial-to-trial variations of the parameters, an unsynchronised
trigger (the command starts 5-25 ms after the first frame), marker noise (~0.05 mm) and tracking
dropouts (empty cells). After the launch the unloaded arm is continued kinematically (it
decelerates uniformly to rest at theta_max): a rig approximation. Trials that never launch
(stuck releases) are part of the data.

`truth.json` holds the rig's true parameters and per-trial values. It is there to score
identification methods against: **no fitter or network may read it.**

Regenerate (byte for byte, with the same library versions):

    {command}
"""


def write_dataset(out: Path, run: RigRun, *, fmt: str = "csv.gz", command: str = "", progress: bool = False) -> list[Path]:
    """Write a rig run as a dataset folder, atomically (all files or none).

    Parameters
    ----------
    out
        Dataset folder (created if missing).
    run
        :func:`run_rig`'s result.
    fmt
        Trial table format: ``csv.gz`` (default), ``csv`` or ``parquet``.
    command
        The command line recorded in ``README.md``.

    Returns
    -------
    list of pathlib.Path
        The written files. Trial tables of an earlier rig run in ``out/trials`` that the new
        manifest does not list are removed.
    """
    if fmt not in ("csv.gz", "csv", "parquet"):
        raise InputError(f"--format must be csv.gz, csv or parquet, got {fmt!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {str(out)!r} is not a directory")
    old = _old_rig_files(out)
    files = [f"trials/{tr.trial_id}.{fmt}" for tr in run.trials]
    items = list(zip(run.trials, files))
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="writing trials", unit="trial", leave=False, file=sys.stderr, disable=None)
    with AtomicOutputs() as ao:
        for tr, f in items:
            text = trial_csv(tr.table)
            if fmt == "csv.gz":
                data = _gzip(text)
            elif fmt == "parquet":
                data = _parquet_bytes(text)
            else:
                data = text.encode("ascii")
            ao.stage(out / f, lambda tmp, d=data: tmp.write_bytes(d), what="--out")
        man = manifest_csv(run, files)
        ao.stage(out / MANIFEST, lambda tmp: tmp.write_text(man), what="--out")
        truth = json.dumps(run.truth, indent=1, allow_nan=True) + "\n"
        ao.stage(out / "truth.json", lambda tmp: tmp.write_text(truth), what="--out")
        readme = readme_text(run, command)
        ao.stage(out / "README.md", lambda tmp: tmp.write_text(readme), what="--out")
    written = [out / f for f in files] + [out / MANIFEST, out / "truth.json", out / "README.md"]
    keep = {p.resolve() for p in written}
    for p in old:
        if p.resolve() not in keep and p.is_file():
            p.unlink()
    return written


def _old_rig_files(out: Path) -> list[Path]:
    """Trial tables listed by an earlier rig manifest in ``out`` (refuses to mix with other data)."""
    man = out / MANIFEST
    if not man.is_file():
        if out.is_dir() and (out / "trials").is_dir() and any((out / "trials").iterdir()):
            raise InputError(f"--out: {str(out)!r} holds trials/ but no manifest.csv (refusing to mix datasets)")
        return []
    try:
        df = pd.read_csv(man, dtype=str, keep_default_na=False)
    except Exception:  # noqa: BLE001
        raise InputError(f"--out: {str(man)!r} is not a readable manifest (refusing to overwrite)") from None
    notes = df["notes"] if "notes" in df.columns else pd.Series([], dtype=str)
    if len(df) and not notes.str.contains("virtual rig").all():
        raise InputError(f"--out: {str(out)!r} holds a dataset that the virtual rig did not make (refusing to overwrite)")
    return [out / f for f in df.get("file", pd.Series([], dtype=str)).tolist() if f and ".." not in f]


# ============================================================================ command line
def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.rig``."""
    ap = ArgumentParser(prog=PROG, description="Virtual rig: write synthetic camera-tracking trials as a dataset.")
    ap.add_argument("--config", default=None, metavar="PATH", help=f"parameter file (default: {default_config_path()})")
    ap.add_argument("--profiles", required=True, metavar="SPEC",
                    help="v1, v2, a YAML list of profiles, or poly:T_D:N[:F0],knots:F1;F2;...[@DT]")
    ap.add_argument("--trials", default="5", metavar="N", help="trials per profile (default 5)")
    ap.add_argument("--seed", required=True, metavar="S", help="random seed (an integer >= 0)")
    ap.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
    ap.add_argument("--format", default="csv.gz", metavar="{csv.gz,csv,parquet}", help="trial table format")
    ap.add_argument("--kappa", default=None, metavar="K",
                    help="film drag in units of actuator.damping (default 5; datasets/virtual-rig-v2: 2.5)")
    ap.add_argument("--lam", default=None, metavar="L",
                    help="film thinning speed in units of friction.stribeck_velocity (default 3; v2: 14)")
    return ap


def _parse_int(text: str, what: str, lo: int) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an integer, got {text!r}") from None
    if v < lo:
        raise InputError(f"{what} must be >= {lo}, got {text}")
    return v


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.rig`` (module notes)."""
    args = build_parser().parse_args(argv)
    trials = _parse_int(args.trials, "--trials", 1)
    seed = _parse_int(args.seed, "--seed", 0)
    if args.format not in ("csv.gz", "csv", "parquet"):
        raise InputError(f"--format must be csv.gz, csv or parquet, got {args.format!r}")
    if not args.out.strip():
        raise InputError("--out: empty path")
    profiles = parse_profiles(args.profiles)
    config = Path(args.config) if args.config is not None else default_config_path()
    params = load_params(config)
    out = Path(args.out)
    _old_rig_files(out)  # refuse early, before simulating
    if args.format == "parquet":
        _parquet_bytes("t_s\n0\n")
    settings = RigSettings()
    if args.kappa is not None or args.lam is not None:
        kappa = parse_float(args.kappa, "--kappa") if args.kappa is not None else settings.kappa
        lam = parse_float(args.lam, "--lam") if args.lam is not None else settings.lam
        LowSpeedFriction(kappa, lam)                     # one-line error for kappa < 0 or lam <= 0
        settings = dataclasses.replace(settings, kappa=kappa, lam=lam)
    run = run_rig(params, profiles, trials, seed, settings, progress=True)
    parts = [PROG, "--config", str(args.config if args.config is not None else "configs/catapult.yaml"),
             "--profiles", args.profiles, "--trials", str(trials), "--seed", str(seed), "--out", args.out]
    if args.format != "csv.gz":
        parts += ["--format", args.format]
    if args.kappa is not None:
        parts += ["--kappa", args.kappa]
    if args.lam is not None:
        parts += ["--lam", args.lam]
    written = write_dataset(out, run, fmt=args.format, command=" ".join(parts), progress=True)
    theta_k = float(params.extensor.theta_k)
    n_full = sum(1 for t in run.trials if t.result["launched"] and t.result["theta_launch_rad"] >= theta_k - 1e-6)
    size = sum(p.stat().st_size for p in written)
    sys.stdout.write(f"wrote {out}: {len(run.trials)} trials of {len(profiles)} profiles ({n_full} full-stroke "
                     f"launches, {len(run.trials) - n_full} stuck or fizzled), {size / 1e6:.2f} MB\n")
    return 0


def run_rig(params: CatapultParams, profiles: Sequence[RigProfile], trials: int, seed: int,
            settings: RigSettings = RigSettings(), *, progress: bool = False) -> RigRun:
    """Simulate a rig dataset (:func:`_run_rig`); the rig's friction law is registered only meanwhile."""
    with temporary_friction_law(settings.law()):
        return _run_rig(params, profiles, trials, seed, settings, progress=progress)


def compare_with_plain(params: CatapultParams, profiles: Sequence[RigProfile],
                       settings: RigSettings = RigSettings()) -> pd.DataFrame:
    """Plain model against the rig's nominal model (:func:`_compare_with_plain`), law registered meanwhile."""
    with temporary_friction_law(settings.law()):
        return _compare_with_plain(params, profiles, settings)


if __name__ == "__main__":
    run_cli(main)
