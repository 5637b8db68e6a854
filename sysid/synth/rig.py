"""The virtual rig: synthetic camera-tracking recordings of the catapult, in the dataset format.

Until the lab's recordings arrive, the rig stands in for the real catapult and its 6000 fps
camera. :func:`run_rig` simulates every trial with the rotordynamics model
(:class:`sysid.model.rotor.RotorModel`) and renders what the tracking software would export
(``datasets/README.md``), with the imperfections of a real recording and a low-speed friction
effect that the plain model of ``configs/catapult.yaml`` does not have. The parts:

* :mod:`sysid.synth.settings`: :class:`~sysid.synth.settings.RigSettings`, the rig's constants;
* :mod:`sysid.synth.profile_sets`: the bundled profile sets and the profile-spec parser;
* :mod:`sysid.synth.camera`: the true angle at the frames and the tracked markers;
* :mod:`sysid.synth.writer`: the dataset folder (``manifest.csv``, ``trials/``, ``README.md``,
  ``truth.json``), written atomically and byte for byte reproducibly;
* ``python -m sysid.rig`` (:mod:`sysid.rig`): the command line.

What the rig does (all trials of a run in ONE batched :func:`sysid.solver.simulator.simulate` call)
----------------------------------------------------------------------------------------------
* **Friction** (:class:`sysid.model.friction.LowSpeedFriction`, law ``rig_low_speed``, the
  parameter set's ``friction.law`` object during the rig's simulation): besides the config's Coulomb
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
* **After launch** (a rig approximation; the simulator stops at launch): the unloaded arm follows
  :attr:`RigSettings.post_launch` (:mod:`sysid.synth.post_launch`). By default
  (:class:`~sysid.synth.post_launch.GentleStop`) it keeps turning at its launch rate and
  decelerates uniformly to rest, at ``theta_max`` (deceleration ``omega^2 / (2 (theta_max -
  theta_L))``, at least :attr:`RigSettings.post_decel_min_rad_s2`, so that a slow fizzle stops
  within a few milliseconds); the others stop it hard, bounce it on an end stop or let it swing
  free. A trial that never launches holds its last simulated angle. Before the command the leg
  rests at ``theta0``.
* Between the simulator's dense points (~1 ms apart) theta is interpolated by a cubic Hermite
  spline with theta_dot as its derivative (:class:`scipy.interpolate.CubicHermiteSpline`).
* A launch before the spring's end (``theta < theta_k - FULL_STROKE_EPS``, a fizzle) is recorded
  for as long as a stuck trial.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from sysid._errors import InputError
from sysid.data.format import ProfileSpec
from sysid.model.friction import LowSpeedFriction
from sysid.model.hybrid import FULL_STROKE_EPS
from sysid.model.params import CatapultParams
from sysid.model.profiles import batch_profile
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate
from sysid.synth.camera import dense_theta, marker_table, theta_at
from sysid.synth.post_launch import GentleStop, PostLaunch
from sysid.synth.profile_sets import RigProfile
from sysid.synth.settings import RigSettings

__all__ = ["RIG_LAW", "RigTrial", "RigRun", "run_rig", "compare_with_plain"]

RIG_LAW = LowSpeedFriction.name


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
    """The outcome of :func:`run_rig`: the trials, the truth (``truth.json``'s content), the post-launch behaviour."""

    trials: tuple[RigTrial, ...]
    truth: dict
    seed: int
    post_launch: PostLaunch = GentleStop()


def run_rig(params: CatapultParams, profiles: Sequence[RigProfile], trials: int, seed: int,
            settings: RigSettings = RigSettings(), *, progress: bool = False) -> RigRun:
    """Simulate ``trials`` trials of each profile on the virtual rig (one batched simulation).

    Parameters
    ----------
    params
        The parameter file's set (the "plain" model); the rig replaces its friction law by
        :class:`~sysid.model.friction.LowSpeedFriction` (``settings.law()``) and varies it per trial.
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
        raise InputError(f"trials must be >= 1, got {trials}")
    ids = [p.profile_id for p in profiles]
    if len(set(ids)) != len(ids):
        raise InputError("profiles: duplicated profile id")
    rng = np.random.default_rng(seed)
    P = len(profiles)
    B = P * trials
    rows = [(prof, k) for prof in profiles for k in range(trials)]
    base = params.to_dict()
    base.pop("launcher", None)  # the ball's flight after launch is not part of what the rig films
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
    p_rig = params.replace(**{"friction.law": settings.law()},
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
        dense = dense_theta(res.trajectory.row(i))
        if launched:   # the arm leaves at the launch rate (the pre-jump point; a re-tension reset is slower)
            dense[2][-1] = summ["omega_launch_rad_s"]
        full = launched and summ["theta_launch_rad"] >= theta_k - FULL_STROKE_EPS   # a fizzle is recorded as stuck
        rec = (summ["t_launch_s"] + settings.post_launch_s) if full else settings.stuck_record_s
        duration = offsets[i] + min(rec, settings.t_end_s)
        n = int(math.floor(duration * settings.fps)) + 1
        t_cam = np.arange(n) / settings.fps
        t_sim = t_cam - offsets[i]
        theta = theta_at(t_sim, dense, theta0, theta_max, launched, settings.post_decel_min_rad_s2,
                         settings.post_launch)
        omega = np.gradient(theta, 1.0 / settings.fps)
        table = marker_table(theta, t_cam, rot, pv + jitter[i], settings, rng, omega)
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
        "settings": {f.name: (list(v) if isinstance(v, tuple) else v)
                     for f in dataclasses.fields(settings) if f.name != "post_launch"
                     for v in [copy.deepcopy(getattr(settings, f.name))]},
        "camera": {"rotation_rad": rot, "pivot_mm": pv.tolist(), "post_launch": settings.post_launch.describe(),
                   **({} if isinstance(settings.post_launch, GentleStop) else
                      {"post_launch_model": {"name": settings.post_launch.name,
                                             **dataclasses.asdict(settings.post_launch)}})},
        "trials": [{"trial_id": tr.trial_id, "profile_id": tr.profile_id, "trigger_offset_s": tr.trigger_offset_s,
                    "pivot_jitter_mm": jitter[i].tolist(), "parameters": tr.overrides, **tr.result}
                   for i, tr in enumerate(out)],
    }
    return RigRun(trials=tuple(out), truth=truth, seed=int(seed), post_launch=settings.post_launch)


def compare_with_plain(params: CatapultParams, profiles: Sequence[RigProfile],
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
    b = simulate(RotorModel(), params.with_friction_law(settings.law()), prof, t_end=settings.t_end_s)
    return pd.DataFrame({
        "profile_id": [p.profile_id for p in profiles],
        "plain_launched": a.launched.numpy(), "plain_t_launch_s": a.t_launch.numpy(),
        "plain_omega_rad_s": a.omega_launch.numpy(),
        "rig_launched": b.launched.numpy(), "rig_t_launch_s": b.t_launch.numpy(), "rig_omega_rad_s": b.omega_launch.numpy(),
    })

