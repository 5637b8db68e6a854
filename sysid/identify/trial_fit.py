"""Trial fit: rotor mass, damping and friction from camera-tracking trials (issue 5, part 1).

Command line::

    python -m sysid.fit --dataset DIR --config configs/catapult.yaml
        [--fit actuator.mass,actuator.damping,friction.coulomb,friction.static]
        [--friction {coulomb,stribeck}] [--exclude-below OMEGA] [--bounds NAME=LO:HI,...]
        [--starts N] --out RUN_DIR [--force]

Method (output-error trajectory matching, :class:`TrialFitter`)
--------------------------------------------------------------
* Every usable, launched trial is preprocessed (:mod:`sysid.data.preprocess`: theta from the markers,
  Savitzky-Golay theta_dot, onset and launch). Its frames from ``pre_onset_s`` before the detected
  onset up to the detected launch are decimated to ~``sample_hz`` and form the residuals::

      r_theta = (theta_k(t) - theta_rest_k + theta0 - theta_sim(t - o_k)) / angle_scale
      r_omega = (theta_dot_k(t) - theta_dot_sim(t - o_k)) / rate_scale   (up to launch - rate_guard_s)

  with ``o_k`` the trial's trigger offset (camera time of the command start). ``theta_sim`` is the
  cubic Hermite interpolant (values and rates) of the simulator's dense output, so its time
  derivative is available in closed form; after the simulated launch it is extrapolated at the
  launch rate.
* ALL trials are simulated in ONE batched :func:`sysid.solver.simulator.simulate` call per cost
  evaluation (``B`` = number of trials, every row its own command).
* The fitted physical parameters are ``z_i = log(p_i / p_start_i)`` (scaled log, bounded); the
  offsets are in milliseconds relative to their initial values (bounded to +-``offset_range_s``).
* Jacobian: the physical-parameter columns by forward differences in log space, all perturbed
  parameter sets in the same batched simulation (``B (1 + n_p)`` rows, one call); the offset
  columns in closed form (``d r_theta / d o_k = theta_dot_sim / angle_scale``, ``d r_omega / d o_k =
  theta_ddot_sim / rate_scale``), nonzero only on the trial's own rows.
* Optimiser: :func:`scipy.optimize.least_squares` (trust-region reflective) with a robust loss
  (``soft_l1`` by default, Huber also available), from several starts (the first is the config,
  the others jittered in log space); the lowest cost wins.
* Offsets are initialised from the detected motion onset minus the time at which the simulation
  (at the start parameters) turns by the same threshold.
* Uncertainty: Gauss-Newton covariance ``s^2 (J^T J)^-1`` of the robustly weighted Jacobian at the
  solution (``s^2 = 2 cost / (m - n)``), propagated to the physical values (log-normal 95 %
  intervals ``p exp(+-1.96 std_z)``; ``std = p std_z``), and the correlation matrix. The residuals
  of a trial are correlated in time (model error), so these intervals are optimistic.

Model-error regime (the paper's Fig. 6 metric): per profile, the largest angle and rate errors
over its trials up to launch (fitted parameters and offsets; profiles left out of the fit get their
offsets fitted with the parameters fixed). A profile fails when its angle error exceeds
``regime_angle_tol`` or its rate error ``regime_omega_tol``; the report names the launch speed (and
the rotor speed) below which the fitted model no longer explains the data.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
import yaml

from sysid._cli import ArgumentParser, AtomicOutputs, parse_float, run_cli, json_ready
from sysid._errors import InputError
from sysid.data.dataset import Dataset, DatasetWarning, load_dataset
from sysid.model.params import CatapultParams, default_config_path, load_params
from sysid.data.preprocess import Kinematics, PreprocessConfig, process_trial
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

__all__ = ["TrialFitter", "NotFittedError", "FitError", "DEFAULT_FIT", "main", "build_parser"]

PROG = "python -m sysid.fit"
DEFAULT_FIT = ("actuator.mass", "actuator.damping", "friction.coulomb", "friction.static")
_FITTABLE = ("actuator.mass", "actuator.damping", "friction.coulomb", "friction.static", "friction.stribeck_velocity",
             "extensor.k", "extensor.f_pl", "leg.arm_inertia")


class NotFittedError(InputError, AttributeError):
    """A learned attribute was asked for before :meth:`TrialFitter.fit`."""


class FitError(InputError):
    """The data or the settings cannot be fitted (one line: what and how to fix it)."""


# ============================================================================ data
@dataclass(frozen=True, eq=False)
class _TrialData:
    """Residual samples of one trial (camera time), plus the full-rate window for the error metric."""

    kin: Kinematics
    spec: Any
    t: np.ndarray          # (M,) camera times of the angle residuals [s]
    theta: np.ndarray      # (M,) recorded angle, rest-corrected to theta0 [rad]
    t_w: np.ndarray        # (Mw,) camera times of the rate residuals [s]
    omega: np.ndarray      # (Mw,) recorded rate [rad/s]
    t_full: np.ndarray     # full-rate window (onset - pre, launch]
    theta_full: np.ndarray
    omega_full: np.ndarray
    t_full_w: np.ndarray
    omega_full_w: np.ndarray


def _hermite_eval(td: np.ndarray, y: np.ndarray, v: np.ndarray, tq: np.ndarray, y0: float):
    """Cubic Hermite value, first and second derivative of ``(td, y, v)`` at ``tq``.

    Before ``td[0]`` the value is ``y0`` at rest; after ``td[-1]`` it is extrapolated at constant
    rate. Shapes: ``td, y, v`` ``(N,)`` strictly increasing ``td``; ``tq`` ``(M,)``.
    """
    val = np.full(tq.shape, float(y0))
    der = np.zeros(tq.shape)
    acc = np.zeros(tq.shape)
    if td.size == 0:
        return val, der, acc
    after = tq >= td[-1]
    val[after] = y[-1] + v[-1] * (tq[after] - td[-1])
    der[after] = v[-1]
    inside = (tq >= td[0]) & ~after
    if td.size >= 2 and inside.any():
        tt = tq[inside]
        i = np.clip(np.searchsorted(td, tt, side="right") - 1, 0, td.size - 2)
        h = td[i + 1] - td[i]
        s = (tt - td[i]) / h
        y0_, y1_, v0, v1 = y[i], y[i + 1], v[i] * h, v[i + 1] * h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        val[inside] = h00 * y0_ + h10 * v0 + h01 * y1_ + h11 * v1
        der[inside] = (d00 * y0_ + d10 * v0 + d01 * y1_ + d11 * v1) / h
        acc[inside] = (a00 * y0_ + a10 * v0 + a01 * y1_ + a11 * v1) / (h * h)
    return val, der, acc


class _Rows:
    """Dense simulated (t, theta, theta_dot, x_dot) per row, strictly increasing in t."""

    def __init__(self, res, theta0: float):
        tr = res.trajectory
        t = tr.t.detach().cpu().numpy()
        x = tr.x.detach().cpu().numpy()
        valid = tr.valid.cpu().numpy()
        self.theta0 = theta0
        self.rows = []
        for i in range(t.shape[0]):
            v = valid[i]
            ti, th, om, xd = t[i][v], x[i][v, 0], x[i][v, 1], x[i][v, 3]
            keep = np.append(np.diff(ti) > 0, True)
            self.rows.append((ti[keep], th[keep], om[keep], xd[keep]))
        self.launched = res.launched.cpu().numpy()
        self.t_launch = res.t_launch.detach().cpu().numpy()

    def eval(self, i: int, ts: np.ndarray):
        td, th, om, _ = self.rows[i]
        return _hermite_eval(td, th, om, ts, self.theta0)

    def eval_rate(self, i: int, ts: np.ndarray):
        """theta_dot at ``ts`` (Hermite derivative of theta; consistent with :meth:`eval`)."""
        return self.eval(i, ts)[1]

    def peak_rotor_speed(self, i: int) -> float:
        xd = self.rows[i][3]
        return float(np.max(np.abs(xd))) if xd.size else 0.0


# ============================================================================ estimator
class TrialFitter:
    """Output-error fit of actuator and friction parameters to camera trials (module notes).

    Parameters
    ----------
    params : CatapultParams
        Start values and every fixed parameter (the config).
    fit : sequence of str
        Dotted names of the fitted parameters (default :data:`DEFAULT_FIT`).
    friction : str or None
        Friction law of the model (``coulomb`` or ``stribeck``); None keeps the config's.
    exclude_below : float or None
        Leave out of the fit profiles whose mean recorded launch rate is below this [rad/s]
        (they are still scored).
    bounds : dict or None
        ``{name: (lo, hi)}`` in SI units; the default is ``[start / 5, start * 5]``. The start
        must lie strictly inside.
    n_starts : int
        Optimiser starts (the first from the config, the others jittered by ``start_jitter`` in log space).
    start_jitter : float
        Standard deviation of the log-space jitter of the extra starts.
    loss : str
        Robust loss of :func:`scipy.optimize.least_squares` (``soft_l1``, ``huber``, ``cauchy``, ``linear``).
    angle_scale, rate_scale : float
        Residual scales [rad], [rad/s] (the loss turns robust beyond about one scale).
    sample_hz : float
        Residual sampling rate [1/s] (frames are decimated to it).
    pre_onset_s : float
        Frames before the detected onset that enter the fit [s].
    rate_guard_s : float
        Rate residuals stop this long before the detected launch [s] (the Savitzky-Golay
        window smooths the launch kink).
    offset_range_s : float
        Offsets may move this far from their initial value [s].
    max_nfev : int
        Evaluation budget per start.
    regime_angle_tol, regime_omega_tol : float
        Per-profile error [rad], [rad/s] above which the model "no longer explains the data".
    preprocess : PreprocessConfig
        Preprocessing settings.
    progress : bool
        tqdm progress over the optimiser's evaluations.
    seed : int
        Seed of the start jitter.
    fd_step : float
        Forward-difference step in log space.

    Attributes (after :meth:`fit`)
    ------------------------------
    params_ : CatapultParams
        The fitted, complete parameter set.
    estimates_ : dict
        ``{name: value}``.
    std_, ci95_ : dict
        Standard errors [SI] and 95 % intervals ``(lo, hi)``.
    corr_ : ndarray, shape (n_p, n_p)
        Parameter correlation matrix (order of ``fit``).
    offsets_ : dict
        ``{trial_id: command start in camera time [s]}``.
    cost_, converged_, nfev_ : float, bool, int
    report_ : dict
        Everything written to ``report.json``.
    """

    def __init__(self, params: CatapultParams, fit: Sequence[str] = DEFAULT_FIT, *, friction: Optional[str] = None,
                 exclude_below: Optional[float] = None, bounds: Optional[dict] = None, n_starts: int = 2,
                 start_jitter: float = 0.15, loss: str = "soft_l1", angle_scale: float = 0.01,
                 rate_scale: float = 2.0, sample_hz: float = 1000.0, pre_onset_s: float = 0.005,
                 rate_guard_s: float = 0.002, offset_range_s: float = 0.02, max_nfev: int = 60,
                 regime_angle_tol: float = 0.1, regime_omega_tol: float = 10.0,
                 preprocess: PreprocessConfig = PreprocessConfig(), progress: bool = False, seed: int = 0,
                 fd_step: float = 1e-4):
        if not isinstance(params, CatapultParams):
            raise TypeError(f"TrialFitter: params must be a CatapultParams, got {type(params).__name__}")
        fit = tuple(fit)
        if not fit:
            raise FitError("--fit: no parameter to fit")
        valid_names = set(CatapultParams.names()) if hasattr(CatapultParams, "names") else set()
        for name in fit:
            if name not in _FITTABLE:
                known = name in valid_names
                why = "is not fittable" if known else "does not exist"
                raise FitError(f"--fit: parameter '{name}' {why} (fittable: {', '.join(_FITTABLE)})")
        if len(set(fit)) != len(fit):
            raise FitError("--fit: a parameter is named twice")
        if friction is not None and friction not in ("coulomb", "stribeck"):
            raise FitError(f"--friction must be coulomb or stribeck, got {friction!r}")
        if loss not in ("soft_l1", "huber", "cauchy", "linear", "arctan"):
            raise FitError(f"loss must be soft_l1, huber, cauchy, arctan or linear, got {loss!r}")
        for what, v in (("angle_scale", angle_scale), ("rate_scale", rate_scale), ("sample_hz", sample_hz),
                        ("offset_range_s", offset_range_s), ("fd_step", fd_step)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitError(f"{what} must be a number > 0, got {v!r}")
        if exclude_below is not None and not math.isfinite(exclude_below):
            raise FitError(f"--exclude-below must be a finite number, got {exclude_below!r}")
        if int(n_starts) < 1 or int(max_nfev) < 1:
            raise FitError("n_starts and max_nfev must be >= 1")
        if friction is not None:
            params = params.replace(**{"friction.law": friction})
        start = params.to_dict()
        self._start = np.array([float(start[n.split(".")[0]][n.split(".")[1]]) for n in fit])
        if not np.all(self._start > 0):
            bad = fit[int(np.argmin(self._start > 0))]
            raise FitError(f"{bad}: the start value must be > 0 to be fitted in log space")
        bnds = {}
        bounds = dict(bounds or {})
        for name in bounds:
            if name not in fit:
                raise FitError(f"--bounds: '{name}' is not a fitted parameter (fitted: {', '.join(fit)})")
        for name, p0 in zip(fit, self._start):
            lo, hi = bounds.get(name, (p0 / 5.0, p0 * 5.0))
            lo, hi = float(lo), float(hi)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise FitError(f"--bounds: {name}: need 0 < lo < hi, got {lo:g}:{hi:g}")
            if not (lo < p0 < hi):
                raise FitError(f"--bounds: {name}: the start value {p0:g} lies outside [{lo:g}, {hi:g}]; "
                               f"widen the bounds or change the config")
            bnds[name] = (lo, hi)
        self.params, self.fit_names, self.friction, self.exclude_below = params, fit, friction, exclude_below
        self.bounds, self.n_starts, self.start_jitter, self.loss = bnds, int(n_starts), float(start_jitter), loss
        self.angle_scale, self.rate_scale, self.sample_hz = float(angle_scale), float(rate_scale), float(sample_hz)
        self.pre_onset_s, self.rate_guard_s, self.offset_range_s = float(pre_onset_s), float(rate_guard_s), float(offset_range_s)
        self.max_nfev, self.regime_angle_tol, self.regime_omega_tol = int(max_nfev), float(regime_angle_tol), float(regime_omega_tol)
        self.preprocess, self.progress, self.seed, self.fd_step = preprocess, bool(progress), int(seed), float(fd_step)
        self._model = RotorModel()
        self._theta0 = float(params.leg.theta0)

    # ------------------------------------------------------------------ learned attributes
    def __getattr__(self, name: str):
        if name.endswith("_") and not name.startswith("_"):
            raise NotFittedError(f"TrialFitter.{name} is available after fit(dataset)")
        raise AttributeError(name)

    # ------------------------------------------------------------------ data
    def _prepare(self, dataset: Dataset) -> tuple[list[_TrialData], list[dict]]:
        if len(dataset.trials) == 0:
            raise FitError(f"{dataset.root}: no usable trials (all {len(dataset.rejected)} rejected by the loader; "
                           f"see its warnings)")
        out, skipped = [], []
        fps_step = None
        for tr in dataset.trials:
            if tr.profile is None:
                skipped.append({"trial_id": tr.trial_id, "why": "no command in the manifest"})
                continue
            try:
                k = process_trial(tr, self.preprocess)
            except InputError as exc:
                skipped.append({"trial_id": tr.trial_id, "why": str(exc)})
                continue
            if not k.launched:
                skipped.append({"trial_id": tr.trial_id, "why": f"status {k.status}"})
                continue
            fps_step = max(1, int(round(k.fps / self.sample_hz)))
            t, th, om = k.t_s, k.theta_rad - k.theta_rest_rad + self._theta0, k.theta_dot_rad_s
            win = (t >= k.t_onset_s - self.pre_onset_s) & (t <= k.t_launch_s)
            win_w = win & (t <= k.t_launch_s - self.rate_guard_s)
            idx = np.flatnonzero(win)[::fps_step]
            idx_w = np.flatnonzero(win_w)[::fps_step]
            if idx.size < 5:
                skipped.append({"trial_id": tr.trial_id, "why": "too few frames between onset and launch"})
                continue
            out.append(_TrialData(kin=k, spec=tr.profile, t=t[idx], theta=th[idx], t_w=t[idx_w], omega=om[idx_w],
                                  t_full=t[win], theta_full=th[win], omega_full=om[win], t_full_w=t[win_w],
                                  omega_full_w=om[win_w]))
        if not out:
            raise FitError(f"{dataset.root}: no launched trial to fit ({len(skipped)} trials skipped: "
                           f"{skipped[0]['why'] if skipped else 'none'})")
        return out, skipped

    # ------------------------------------------------------------------ simulation
    def _params_at(self, values: np.ndarray, reps: int = 1, B: int = 1) -> CatapultParams:
        """Parameter set with the fitted names set to ``values`` ``(n_sets, n_p)``, each set repeated ``B`` times."""
        values = np.atleast_2d(values)
        kw = {}
        for j, name in enumerate(self.fit_names):
            kw[name] = torch.tensor(np.repeat(values[:, j], B), dtype=torch.float64)
        return self.params.replace(**kw)

    def _simulate(self, specs, values: np.ndarray) -> _Rows:
        """One batched simulation: ``len(values)`` parameter sets x the trials' commands."""
        from sysid.model.profiles import batch_profile

        values = np.atleast_2d(values)
        prof = batch_profile(list(specs) * values.shape[0])
        p = self._params_at(values, B=len(specs))
        t_end = self._t_end
        res = simulate(self._model, p, prof, dense=True, t_end=t_end, throw=False)
        return _Rows(res, self._theta0)

    # ------------------------------------------------------------------ residuals
    def _residuals(self, rows: _Rows, base: int, data: list[_TrialData], offsets: np.ndarray, jac: bool = False):
        """Stacked residuals (and the offset derivatives per trial) of rows ``base .. base + len(data)``."""
        r, d = [], []
        for k, td in enumerate(data):
            th, om, _ = rows.eval(base + k, td.t - offsets[k])
            _, om_w, acc_w = rows.eval(base + k, td.t_w - offsets[k])
            r.append(np.concatenate([(td.theta - th) / self.angle_scale, (td.omega - om_w) / self.rate_scale]))
            if jac:
                d.append(np.concatenate([om / self.angle_scale, acc_w / self.rate_scale]))
        return r, d

    def _init_offsets(self, data: list[_TrialData], rows: _Rows) -> np.ndarray:
        """Detected onset minus the simulated time to turn by the same threshold above theta0."""
        out = np.zeros(len(data))
        for k, td in enumerate(data):
            thr = max(self.preprocess.onset_sigmas * td.kin.noise_rad, self.preprocess.onset_min_rad)
            tq = np.linspace(0.0, self._t_end, 4001)
            th, _, _ = rows.eval(k, tq)
            above = np.flatnonzero(th - self._theta0 > thr)
            t_sim = tq[above[0]] if above.size else 0.0
            out[k] = td.kin.t_onset_s - t_sim
        return out

    def _fit_offsets_only(self, data, rows: _Rows, base: int, off0: np.ndarray) -> np.ndarray:
        """Offsets of ``data`` with the parameters fixed (independent 1-D problems)."""
        from scipy.optimize import least_squares

        out = off0.copy()
        for k, td in enumerate(data):
            def fun(o, k=k):
                return self._residuals(rows, base + k, [td], np.array([o[0]]))[0][0]

            def jacf(o, k=k):
                return self._residuals(rows, base + k, [td], np.array([o[0]]), jac=True)[1][0][:, None]
            lo, hi = off0[k] - self.offset_range_s, off0[k] + self.offset_range_s
            res = least_squares(fun, [off0[k]], jac=jacf, bounds=([lo], [hi]), loss=self.loss, f_scale=1.0, max_nfev=50)
            out[k] = res.x[0]
        return out

    # ------------------------------------------------------------------ fit
    def fit(self, dataset: Dataset) -> "TrialFitter":
        """Fit the parameters and offsets to ``dataset``; returns ``self``.

        Raises
        ------
        FitError
            No usable or launched trial, every profile excluded by ``exclude_below``.
        """
        from scipy.optimize import least_squares

        t_start = time.perf_counter()
        all_data, skipped = self._prepare(dataset)
        prof_omega: dict[str, list[float]] = {}
        for td in all_data:
            prof_omega.setdefault(td.kin.profile_id, []).append(td.kin.omega_launch_rad_s)
        prof_mean = {p: float(np.mean(v)) for p, v in prof_omega.items()}
        if self.exclude_below is not None:
            data = [td for td in all_data if prof_mean[td.kin.profile_id] >= self.exclude_below]
            excluded = [td for td in all_data if prof_mean[td.kin.profile_id] < self.exclude_below]
            if not data:
                raise FitError(f"--exclude-below {self.exclude_below:g}: every profile is excluded (recorded launch "
                               f"rates {min(prof_mean.values()):.1f}-{max(prof_mean.values()):.1f} rad/s)")
        else:
            data, excluded = all_data, []
        self._t_end = float(max(td.kin.t_launch_s - td.kin.t_onset_s for td in all_data)) + 0.15
        specs = [td.spec for td in data]
        n_t, n_p = len(data), len(self.fit_names)
        lo_p = np.log(np.array([self.bounds[n][0] for n in self.fit_names]) / self._start)
        hi_p = np.log(np.array([self.bounds[n][1] for n in self.fit_names]) / self._start)
        rows0 = self._simulate(specs, self._start)
        off_init = self._init_offsets(data, rows0)
        # first align the offsets alone at the start parameters
        off_init = self._fit_offsets_only(data, rows0, 0, off_init)
        ms = 1e-3
        lo = np.concatenate([lo_p, np.full(n_t, -self.offset_range_s / ms)])
        hi = np.concatenate([hi_p, np.full(n_t, self.offset_range_s / ms)])
        sizes = [td.t.size + td.t_w.size for td in data]
        starts_idx = np.concatenate([[0], np.cumsum(sizes)])
        cache: dict[bytes, tuple] = {}
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(desc="fit evaluations", unit="sim", leave=False, file=sys.stderr, disable=None)

        def unpack(z):
            return self._start * np.exp(z[:n_p]), off_init + z[n_p:] * ms

        fr = [self.fit_names.index(n) if n in self.fit_names else -1 for n in ("friction.coulomb", "friction.static")]
        c0 = float(self.params.friction.coulomb)
        s0 = float(self.params.friction.static)

        def penalty(vals):
            """static >= coulomb (the config's rule): a stiff one-sided residual, 0 when it holds."""
            c = vals[fr[0]] if fr[0] >= 0 else c0
            s = vals[fr[1]] if fr[1] >= 0 else s0
            return np.array([1e3 * max(0.0, (c - s) / max(s, 1e-9))])

        def fun(z):
            r = fun_data(z)
            return np.concatenate([r, penalty(unpack(z)[0])])

        def fun_data(z):
            key = z.tobytes()
            if key not in cache:
                vals, off = unpack(z)
                rows = self._simulate(specs, vals)
                cache.clear()
                cache[key] = (rows, None)
                if bar is not None:
                    bar.update(1)
            rows = cache[key][0]
            _, off = unpack(z)
            r, _ = self._residuals(rows, 0, data, off)
            return np.concatenate(r)

        def jac(z):
            vals, off = unpack(z)
            h = self.fd_step
            sets = [vals] + [vals * np.exp(h * np.eye(n_p)[j]) for j in range(n_p)]
            rows = self._simulate(specs, np.array(sets))
            if bar is not None:
                bar.update(1)
            r0, dr = self._residuals(rows, 0, data, off, jac=True)
            r0 = np.concatenate(r0)
            J = np.zeros((r0.size, n_p + n_t))
            for j in range(n_p):
                rj, _ = self._residuals(rows, (j + 1) * n_t, data, off)
                J[:, j] = (np.concatenate(rj) - r0) / h
            for k in range(n_t):
                J[starts_idx[k]:starts_idx[k + 1], n_p + k] = dr[k] * ms
            p0 = penalty(vals)
            Jp = np.zeros((1, n_p + n_t))
            for j in range(n_p):
                Jp[0, j] = (penalty(vals * np.exp(h * np.eye(n_p)[j])) - p0)[0] / h
            return np.vstack([J, Jp])

        rng = np.random.default_rng(self.seed)
        best = None
        for s in range(self.n_starts):
            z0 = np.zeros(n_p + n_t)
            if s > 0:
                z0[:n_p] = np.clip(rng.normal(0.0, self.start_jitter, n_p), lo_p * 0.9, hi_p * 0.9)
            res = least_squares(fun, z0, jac=jac, bounds=(lo, hi), loss=self.loss, f_scale=1.0, x_scale=1.0,
                                max_nfev=self.max_nfev, method="trf")
            if best is None or res.cost < best.cost:
                best = res
        if bar is not None:
            bar.close()
        vals, off = unpack(best.x)
        self._finish(best, vals, off, data, excluded, skipped, specs, time.perf_counter() - t_start)
        return self

    # ------------------------------------------------------------------ results
    def _finish(self, res, vals, off, data, excluded, skipped, specs, elapsed):
        n_p, n_t = len(self.fit_names), len(data)
        J = res.jac
        m = J.shape[0]
        dof = max(m - J.shape[1], 1)
        s2 = 2.0 * res.cost / dof
        try:
            cov = s2 * np.linalg.pinv(J.T @ J)
        except np.linalg.LinAlgError:
            cov = np.full((J.shape[1], J.shape[1]), np.nan)
        cz = cov[:n_p, :n_p]
        sz = np.sqrt(np.clip(np.diag(cz), 0.0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cz / np.outer(sz, sz)
        fitted = {n: float(v) for n, v in zip(self.fit_names, vals)}
        notes = []
        c = fitted.get("friction.coulomb", float(self.params.friction.coulomb))
        s = fitted.get("friction.static", float(self.params.friction.static))
        if s < c:  # the config's rule static >= coulomb (the fit holds it by a penalty; clamp the rest)
            key = "friction.static" if "friction.static" in fitted else "friction.coulomb"
            fitted[key] = c if key == "friction.static" else s
            notes.append(f"static < coulomb at the optimum ({s:.4g} < {c:.4g} N): {key} clamped to {fitted[key]:.4g} N")
            vals = np.array([fitted[n] for n in self.fit_names])
        self._notes = notes
        self.params_ = self.params.with_overrides(fitted, source="fit")
        self.estimates_ = {n: float(v) for n, v in zip(self.fit_names, vals)}
        self.std_ = {n: float(v * s) for n, v, s in zip(self.fit_names, vals, sz)}
        self.ci95_ = {n: (float(v * math.exp(-1.96 * s)), float(v * math.exp(1.96 * s)))
                      for n, v, s in zip(self.fit_names, vals, sz)}
        self.corr_ = corr
        so = np.sqrt(np.clip(np.diag(cov)[n_p:], 0.0, None)) * 1e-3
        # offsets of the trials left out of the fit: fitted with the parameters fixed
        all_data = list(data) + list(excluded)
        rows = self._simulate([td.spec for td in all_data], vals)
        off_all = np.concatenate([off, np.zeros(len(excluded))])
        if excluded:
            off_ex0 = self._init_offsets_rows(excluded, rows, len(data))
            off_all[len(data):] = self._fit_offsets_only(excluded, rows, len(data), off_ex0)
        self.offsets_ = {td.kin.trial_id: float(o) for td, o in zip(all_data, off_all)}
        self.offsets_std_ = {td.kin.trial_id: float(s) for td, s in zip(data, so)}
        self.cost_, self.nfev_ = float(res.cost), int(res.nfev)
        at_bound = [n for n, z, a, b in zip(self.fit_names, res.x[:n_p], *self._zbounds()) if z <= a + 1e-6 or z >= b - 1e-6]
        self.converged_ = bool(res.status > 0) and not at_bound
        self.profiles_ = self._profile_errors(all_data, rows, off_all, excluded)
        self._rows_, self._all_data_, self._off_all_ = rows, all_data, off_all
        self.regime_ = self._regime(self.profiles_)
        self.report_ = {
            "converged": self.converged_,
            "message": str(res.message) + (f"; at a bound: {', '.join(at_bound)}" if at_bound else ""),
            "cost": self.cost_,
            "nfev": self.nfev_,
            "fit_time_s": float(elapsed),
            "loss": self.loss,
            "friction_law": str(self.params.friction.law),
            "n_trials_fitted": n_t,
            "n_trials_scored": len(all_data),
            "exclude_below_rad_s": self.exclude_below,
            "estimates": {n: {"value": self.estimates_[n], "std": self.std_[n], "ci95": list(self.ci95_[n]),
                              "start": float(p0), "bounds": list(self.bounds[n])}
                          for n, p0 in zip(self.fit_names, self._start)},
            "correlation": {"names": list(self.fit_names), "matrix": np.nan_to_num(corr).round(6).tolist()},
            "offsets_s": self.offsets_,
            "offsets_std_s": self.offsets_std_,
            "profiles": self.profiles_,
            "regime": self.regime_,
            "skipped_trials": skipped,
            "notes": self._notes,
            "uncertainty": "Gauss-Newton covariance s^2 (J^T J)^-1 of the robustly weighted residuals; residuals "
                           "are correlated in time, so the intervals are optimistic",
        }

    def _zbounds(self):
        lo = np.log(np.array([self.bounds[n][0] for n in self.fit_names]) / self._start)
        hi = np.log(np.array([self.bounds[n][1] for n in self.fit_names]) / self._start)
        return lo, hi

    def _init_offsets_rows(self, data, rows, base):
        out = np.zeros(len(data))
        tq = np.linspace(0.0, self._t_end, 4001)
        for k, td in enumerate(data):
            thr = max(self.preprocess.onset_sigmas * td.kin.noise_rad, self.preprocess.onset_min_rad)
            th, _, _ = rows.eval(base + k, tq)
            above = np.flatnonzero(th - self._theta0 > thr)
            out[k] = td.kin.t_onset_s - (tq[above[0]] if above.size else 0.0)
        return out

    def _profile_errors(self, all_data, rows, off, excluded) -> list[dict]:
        ex_ids = {td.kin.trial_id for td in excluded}
        by: dict[str, dict] = {}
        for k, td in enumerate(all_data):
            th, _, _ = rows.eval(k, td.t_full - off[k])
            om = rows.eval_rate(k, td.t_full_w - off[k])
            e_th = float(np.max(np.abs(td.theta_full - th)))
            e_om = float(np.max(np.abs(td.omega_full_w - om))) if om.size else 0.0
            d = by.setdefault(td.kin.profile_id, {"profile_id": td.kin.profile_id, "omegas": [], "e_th": 0.0,
                                                  "e_om": 0.0, "rotor": [], "sim_omega": [], "n": 0,
                                                  "fitted": td.kin.trial_id not in ex_ids})
            d["omegas"].append(td.kin.omega_launch_rad_s)
            d["e_th"], d["e_om"] = max(d["e_th"], e_th), max(d["e_om"], e_om)
            d["rotor"].append(rows.peak_rotor_speed(k))
            d["n"] += 1
        out = []
        for d in by.values():
            out.append({"profile_id": d["profile_id"], "launch_omega_rad_s": float(np.mean(d["omegas"])),
                        "max_angle_error_rad": d["e_th"], "max_omega_error_rad_s": d["e_om"],
                        "peak_rotor_speed_m_s": float(np.mean(d["rotor"])), "n_trials": d["n"],
                        "fitted": d["fitted"],
                        "fails": bool(d["e_th"] > self.regime_angle_tol or d["e_om"] > self.regime_omega_tol)})
        return sorted(out, key=lambda p: p["launch_omega_rad_s"])

    def _regime(self, profiles: list[dict]) -> dict:
        fails = [p for p in profiles if p["fails"]]
        passes = [p for p in profiles if not p["fails"]]
        out = {"angle_tol_rad": self.regime_angle_tol, "omega_tol_rad_s": self.regime_omega_tol,
               "failing_profiles": [p["profile_id"] for p in fails]}
        if not fails:
            out.update(model_fails_below_launch_omega_rad_s=None, model_fails_below_rotor_speed_m_s=None,
                       summary=f"the fitted model explains every profile (angle error <= {self.regime_angle_tol:g} rad, "
                               f"rate error <= {self.regime_omega_tol:g} rad/s)")
            return out
        w_fail = max(p["launch_omega_rad_s"] for p in fails)
        v_fail = max(p["peak_rotor_speed_m_s"] for p in fails)
        above_ok = [p for p in passes if p["launch_omega_rad_s"] > w_fail]
        low = all(p["launch_omega_rad_s"] <= w_fail for p in fails) and bool(above_ok)
        out.update(model_fails_below_launch_omega_rad_s=float(w_fail), model_fails_below_rotor_speed_m_s=float(v_fail),
                   low_speed_regime=bool(low and len(above_ok) >= 1),
                   summary=(f"below about {w_fail:.1f} rad/s launch speed ({v_fail:.2f} m/s peak rotor speed) the "
                            f"fitted model no longer explains the data: {len(fails)} of {len(profiles)} profiles exceed "
                            f"{self.regime_angle_tol:g} rad or {self.regime_omega_tol:g} rad/s"
                            + ("" if above_ok else "; no profile above it is explained either")))
        return out

    # ------------------------------------------------------------------ checking
    def score(self) -> float:
        """Negative final cost (higher is better), sklearn style."""
        return -self.cost_

    def simulate_trial(self, trial_id: str, t_cam: np.ndarray):
        """Fitted model's ``(theta, theta_dot)`` [rad], [rad/s] at camera times ``t_cam`` of a scored trial."""
        ids = [td.kin.trial_id for td in self._all_data_]
        if trial_id not in ids:
            raise FitError(f"trial {trial_id!r} was not scored")
        k = ids.index(trial_id)
        th, om, _ = self._rows_.eval(k, np.asarray(t_cam, float) - self._off_all_[k])
        return th, om

    # ------------------------------------------------------------------ figures
    def plot_tracking(self, path) -> None:
        """Fig. 6 a/b: max angle and rate error per profile against launch speed."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        P = self.profiles_
        w = [p["launch_omega_rad_s"] for p in P]
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for a, key, tol, lab in ((ax[0], "max_angle_error_rad", self.regime_angle_tol, "max angle error [rad]"),
                                 (ax[1], "max_omega_error_rad_s", self.regime_omega_tol, "max rate error [rad/s]")):
            c = ["tab:red" if p["fails"] else "tab:blue" for p in P]
            a.scatter(w, [p[key] for p in P], c=c)
            for p in P:
                a.annotate(p["profile_id"], (p["launch_omega_rad_s"], p[key]), fontsize=7)
            a.axhline(tol, ls="--", c="gray")
            a.set_xlabel("recorded launch speed [rad/s]")
            a.set_ylabel(lab)
        w_f = self.regime_.get("model_fails_below_launch_omega_rad_s")
        fig.suptitle("model error per profile" + (f" (fails below ~{w_f:.1f} rad/s)" if w_f else ""))
        fig.tight_layout()
        fig.savefig(path, format="png", dpi=110)
        plt.close(fig)

    def plot_trials(self, path) -> None:
        """Fig. 6 c: fitted model against the envelope of the trials for three profiles (slow, mid, fast)."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        P = self.profiles_
        pick = [P[0], P[len(P) // 2], P[-1]] if len(P) >= 3 else P
        fig, ax = plt.subplots(2, len(pick), figsize=(4 * len(pick), 6), squeeze=False)
        for c, p in enumerate(pick):
            grid = None
            ths, oms, sims, simo = [], [], [], []
            for k, td in enumerate(self._all_data_):
                if td.kin.profile_id != p["profile_id"]:
                    continue
                tt = td.kin.t_s - self._off_all_[k]
                if grid is None:
                    grid = np.linspace(-0.005, float(td.kin.t_launch_s - self._off_all_[k]) + 0.005, 400)
                th = td.kin.theta_rad - td.kin.theta_rest_rad + self._theta0
                ths.append(np.interp(grid, tt, th))
                oms.append(np.interp(grid, tt, td.kin.theta_dot_rad_s))
                a, b, _ = self._rows_.eval(k, grid)
                sims.append(a)
                simo.append(b)
            for r, (d, s, lab) in enumerate(((ths, sims, "theta [rad]"), (oms, simo, "theta_dot [rad/s]"))):
                d = np.array(d)
                ax[r, c].fill_between(grid * 1e3, d.min(0), d.max(0), color="tab:blue", alpha=0.35, label="trials")
                ax[r, c].plot(grid * 1e3, np.mean(s, 0), "k-", lw=1.2, label="fitted model")
                ax[r, c].set_ylabel(lab)
                ax[r, c].set_xlabel("time from command start [ms]")
            ax[0, c].set_title(f"{p['profile_id']}: {p['launch_omega_rad_s']:.1f} rad/s")
            ax[0, c].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path, format="png", dpi=110)
        plt.close(fig)


# ============================================================================ command line
def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.fit``."""
    ap = ArgumentParser(prog=PROG, description="Fit rotor mass, damping and friction to camera-tracking trials.")
    ap.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (manifest.csv)")
    ap.add_argument("--config", default=None, metavar="PATH", help=f"start parameters (default {default_config_path()})")
    ap.add_argument("--fit", default=",".join(DEFAULT_FIT), metavar="NAMES", help="comma-separated dotted names")
    ap.add_argument("--friction", default=None, metavar="{coulomb,stribeck}", help="friction law of the model")
    ap.add_argument("--exclude-below", default=None, metavar="OMEGA",
                    help="leave out profiles whose recorded launch rate is below OMEGA [rad/s]")
    ap.add_argument("--bounds", default=None, metavar="NAME=LO:HI,...", help="bounds (default start/5 .. start*5)")
    ap.add_argument("--starts", default="2", metavar="N", help="optimiser starts (default 2)")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder to create")
    ap.add_argument("--force", action="store_true", help="overwrite an existing run folder's files")
    return ap


def _parse_bounds(text: Optional[str]) -> dict:
    out = {}
    if not text:
        return out
    for item in text.split(","):
        name, eq, rng = item.partition("=")
        lo, colon, hi = rng.partition(":")
        if not eq or not colon:
            raise InputError(f"--bounds: expected NAME=LO:HI, got {item!r}")
        out[name.strip()] = (parse_float(lo, f"--bounds {name.strip()} lo"), parse_float(hi, f"--bounds {name.strip()} hi"))
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.fit`` (module notes)."""
    args = build_parser().parse_args(argv)
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    exclude = parse_float(args.exclude_below, "--exclude-below") if args.exclude_below is not None else None
    try:
        starts = int(args.starts)
    except ValueError:
        raise InputError(f"--starts must be an integer >= 1, got {args.starts!r}") from None
    config = Path(args.config) if args.config is not None else default_config_path()
    params = load_params(config)
    fitter = TrialFitter(params, names, friction=args.friction, exclude_below=exclude, bounds=_parse_bounds(args.bounds),
                         n_starts=starts, progress=True)
    out = Path(args.out)
    dataset_dir = Path(args.dataset).resolve()
    if out.resolve() == dataset_dir or dataset_dir in out.resolve().parents:
        raise InputError(f"--out: {out} is inside the dataset folder; the fit never writes into the dataset")
    if out.exists() and not args.force:
        if not out.is_dir() or any(out.iterdir()):
            raise InputError(f"--out: {out} exists; choose a new folder or pass --force")
    if not dataset_dir.is_dir():
        raise InputError(f"--dataset: {args.dataset} is not a folder")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        ds = load_dataset(dataset_dir, progress=True)
    fitter.fit(ds)
    for w in caught[:5]:
        sys.stderr.write(f"warning: {w.message}\n")
    if len(caught) > 5:
        sys.stderr.write(f"warning: ... and {len(caught) - 5} more rejected trials\n")
    rep = dict(fitter.report_)
    rep["dataset"] = str(args.dataset)
    rep["config"] = str(config)
    text = json.dumps(json_ready(rep), indent=2, allow_nan=False) + "\n"
    params_yaml = "# fitted by python -m sysid.fit\n" + yaml.safe_dump(fitter.params_.to_dict(), sort_keys=False)
    with AtomicOutputs() as ao:
        ao.stage(out / "params.yaml", lambda p: p.write_text(params_yaml), "params.yaml")
        ao.stage(out / "report.json", lambda p: p.write_text(text), "report.json")
        ao.stage(out / "tracking.png", fitter.plot_tracking, "tracking.png")
        ao.stage(out / "trials.png", fitter.plot_trials, "trials.png")
    est = ", ".join(f"{n}={v['value']:.4g}±{v['std']:.2g}" for n, v in rep["estimates"].items())
    sys.stdout.write(f"wrote {out}: {'converged' if rep['converged'] else 'NOT converged'}, cost {rep['cost']:.4g}, "
                     f"{est}; {rep['regime']['summary']}\n")
    if not rep["converged"]:
        sys.stderr.write(f"error: the fit did not converge ({rep['message']}); report written to {out}\n")
        return 3
    return 0


if __name__ == "__main__":
    run_cli(main)
