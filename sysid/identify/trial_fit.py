"""Trial fit: rotor mass, damping and friction from camera-tracking trials (the estimator).

Method (output-error trajectory matching, :class:`TrialFitter`)
--------------------------------------------------------------
* The trials are prepared by :func:`sysid.data.trials.prepare_trials` (theta from the markers,
  Savitzky-Golay theta_dot, onset and launch; the frames from ``pre_onset_s`` before the detected
  onset up to the detected launch, decimated to ~``sample_hz``); they form the residuals::

      r_theta = (theta_k(t) - theta_rest_k + theta0 - theta_sim(t - o_k)) / angle_scale
      r_omega = (theta_dot_k(t) - theta_dot_sim(t - o_k)) / rate_scale   (up to launch - rate_guard_s)

  with ``o_k`` the trial's trigger offset (camera time of the command start). ``theta_sim`` is the
  cubic Hermite interpolant (values and rates) of the simulator's dense output
  (:func:`sysid.solver.dense.hermite`), so its time derivative is available in closed form; after
  the simulated launch it is extrapolated at the launch rate.
* ALL trials are simulated in ONE batched simulation per cost evaluation
  (:class:`sysid.identify.simulation.TrialSimulation`; ``B`` = number of trials, every row its own command).
* The fitted physical parameters are ``z_i = log(p_i / p_start_i)`` (scaled log, bounded); the
  offsets are in milliseconds relative to their initial values (bounded to +-``offset_range_s``).
* Jacobian: the physical-parameter columns by forward differences in log space, all perturbed
  parameter sets in the same batched simulation (``B (1 + n_p)`` rows, one call); the offset
  columns in closed form (``d r_theta / d o_k = theta_dot_sim / angle_scale``, ``d r_omega / d o_k =
  theta_ddot_sim / rate_scale``), nonzero only on the trial's own rows.
* Optimiser: :func:`scipy.optimize.least_squares` (trust-region reflective) with a robust loss
  (``soft_l1`` by default, Huber also available), from several starts (the first is the config,
  the others jittered in log space); the lowest cost wins. ``friction.static >= friction.coulomb``
  is held by a stiff one-sided penalty residual.
* Offsets are initialised by the start-up rule of :func:`sysid.data.trials.onset_offsets` (the
  detected onset minus the time at which the simulation at the start parameters turns by the same
  threshold), then aligned alone (parameters fixed) before the joint fit.
  A trial whose manifest synchronises the trigger (``t_trigger_s``, uncertainty ``t_trigger_sd_s``,
  default one frame) starts at that time instead and may move only within two uncertainties of
  it: the offset is then measured, not fitted, which removes its trade-off with static friction
  when a command crosses the release level slowly.
* Uncertainty: :func:`sysid.identify.uncertainty.gauss_newton` at the solution.

Model-error regime (:mod:`sysid.identify.regimes`): per profile, the largest angle and rate
errors over its trials up to launch (fitted parameters and offsets; profiles left out of the fit
get their offsets fitted with the parameters fixed). The report (:mod:`sysid.identify.report`)
names the launch speed below which the fitted model no longer explains the data. Figures:
:mod:`sysid.plotting.fit`. The command line is :mod:`sysid.fit`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Optional

import numpy as np

from sysid._defaults import DEFAULT_FIT
from sysid._errors import InputError, NotFittedError
from sysid.data.dataset import Dataset
from sysid.data.preprocess import PreprocessConfig
from sysid.data.sources import folder_weight, folder_weights
from sysid.data.trials import PreparedTrial, PreparedTrials, TrialWindow, onset_offsets, prepare_trials
from sysid.identify.regimes import profile_errors, regime
from sysid.identify.report import fit_report
from sysid.identify.simulation import TrialSimulation
from sysid.identify.uncertainty import gauss_newton
from sysid.model.params import CatapultParams
from sysid.solver.dense import DenseRows

__all__ = ["TrialFitter", "NotFittedError", "FitError", "DEFAULT_FIT", "FITTABLE"]

# DEFAULT_FIT (mass, damping, Coulomb and static friction) is defined in sysid._defaults, imported above
#: Parameters the trial fit can estimate (all positive: fitted in log space).
FITTABLE = ("actuator.mass", "actuator.damping", "friction.coulomb", "friction.static", "friction.stribeck_velocity",
            "extensor.k", "extensor.f_pl", "leg.arm_inertia")
_LOSSES = ("soft_l1", "huber", "cauchy", "linear", "arctan")
_MS = 1e-3      # offsets are optimised in milliseconds


class FitError(InputError):
    """The data or the settings cannot be fitted (one line naming the parameter: what and how to fix it)."""


class TrialFitter:
    """Output-error fit of actuator and friction parameters to camera trials (module notes).

    Parameters
    ----------
    params : CatapultParams
        Start values and every fixed parameter (the config).
    fit : sequence of str
        Dotted names of the fitted parameters (default :data:`DEFAULT_FIT`; any of :data:`FITTABLE`).
    friction : str or None
        Friction law of the model (``coulomb`` or ``stribeck``); None keeps the config's.
    exclude_below : float or None
        Leave out of the fit profiles whose median recorded launch rate is below this [rad/s]
        (they are still scored; the median, so that one misread or odd trial does not move a
        profile across the cut).
    bounds : dict or None
        ``{name: (lo, hi)}`` in SI units; the default is ``[start / 5, start * 5]``. The start
        must lie strictly inside.
    n_starts : int
        Optimiser starts (the first from the config, the others jittered by ``start_jitter`` in log space).
    start_jitter : float
        Standard deviation of the log-space jitter of the extra starts.
    loss : str
        Robust loss of :func:`scipy.optimize.least_squares` (``soft_l1``, ``huber``, ``cauchy``,
        ``arctan``, ``linear``).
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
    weights : mapping or None
        ``{folder name: w}``: a trial of a dataset loaded from several folders (id ``<folder
        name>/<id>``, :func:`sysid.data.sources.load_datasets`) of a named folder weighs ``w`` (> 0;
        others 1): its residuals are scaled by ``sqrt(w)``, so that its squared errors count ``w``
        times (e.g. recordings of the very profiles a table plays, among a base dataset).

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
    offsets_, offsets_std_ : dict
        ``{trial_id: command start in camera time [s]}`` of every scored trial, and the standard
        errors of the fitted trials' offsets [s].
    offsets_start_ : dict
        The fitted trials' start-up offsets [s] (:func:`sysid.data.trials.onset_offsets` at the
        start parameters), where the optimiser started.
    trials_ : PreparedTrials
        The prepared dataset, with the fitted offsets.
    scored_ : tuple of PreparedTrial
        The scored trials (fitted ones first, then those left out by ``exclude_below``), with the
        fitted offsets; row ``k`` of ``dense_`` is ``scored_[k]``.
    dense_ : DenseRows
        Dense simulation of the scored trials at the fitted parameters.
    profiles_, regime_ : list of dict, dict
        Per-profile errors and the failing regime (:mod:`sysid.identify.regimes`).
    cost_, converged_, nfev_ : float, bool, int
    report_ : dict
        Everything written to ``report.json`` (:mod:`sysid.identify.report`).
    """

    def __init__(self, params: CatapultParams, fit: Sequence[str] = DEFAULT_FIT, *, friction: Optional[str] = None,
                 exclude_below: Optional[float] = None, bounds: Optional[dict] = None, n_starts: int = 2,
                 start_jitter: float = 0.15, loss: str = "soft_l1", angle_scale: float = 0.01,
                 rate_scale: float = 2.0, sample_hz: float = 1000.0, pre_onset_s: float = 0.005,
                 rate_guard_s: float = 0.002, offset_range_s: float = 0.02, max_nfev: int = 60,
                 regime_angle_tol: float = 0.1, regime_omega_tol: float = 10.0,
                 preprocess: PreprocessConfig = PreprocessConfig(), progress: bool = False, seed: int = 0,
                 fd_step: float = 1e-4, weights: Optional[Mapping[str, float]] = None):
        if not isinstance(params, CatapultParams):
            raise TypeError(f"TrialFitter: params must be a CatapultParams, got {type(params).__name__}")
        fit = tuple(fit)
        if not fit:
            raise FitError("fit: no parameter to fit")
        valid_names = set(CatapultParams.names())
        for name in fit:
            if name not in FITTABLE:
                why = "is not fittable" if name in valid_names else "does not exist"
                raise FitError(f"fit: parameter '{name}' {why} (fittable: {', '.join(FITTABLE)})")
        if len(set(fit)) != len(fit):
            raise FitError("fit: a parameter is named twice")
        if friction is not None and friction not in ("coulomb", "stribeck"):
            raise FitError(f"friction must be coulomb or stribeck, got {friction!r}")
        if loss not in _LOSSES:
            raise FitError(f"loss must be soft_l1, huber, cauchy, arctan or linear, got {loss!r}")
        for what, v in (("angle_scale", angle_scale), ("rate_scale", rate_scale), ("sample_hz", sample_hz),
                        ("offset_range_s", offset_range_s), ("fd_step", fd_step)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitError(f"{what} must be a number > 0, got {v!r}")
        if exclude_below is not None and not math.isfinite(exclude_below):
            raise FitError(f"exclude_below must be a finite number, got {exclude_below!r}")
        for what, v in (("n_starts", n_starts), ("max_nfev", max_nfev)):
            try:
                ok = int(v) >= 1
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise FitError(f"{what} must be >= 1, got {v!r}")
        try:
            self.weights = folder_weights(weights)
        except ValueError as exc:
            raise FitError(f"weights: {exc}") from None
        if friction is not None:
            params = params.replace(**{"friction.law": friction})
        start = params.to_dict()
        self._start = np.array([float(start[n.split(".")[0]][n.split(".")[1]]) for n in fit])
        if not np.all(self._start > 0):
            bad = fit[int(np.argmin(self._start > 0))]
            raise FitError(f"{bad}: the start value must be > 0 to be fitted in log space")
        bounds = dict(bounds or {})
        for name in bounds:
            if name not in fit:
                raise FitError(f"bounds: '{name}' is not a fitted parameter (fitted: {', '.join(fit)})")
        bnds = {}
        for name, p0 in zip(fit, self._start):
            lo, hi = bounds.get(name, (p0 / 5.0, p0 * 5.0))
            lo, hi = float(lo), float(hi)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise FitError(f"bounds: {name}: need 0 < lo < hi, got {lo:g}:{hi:g}")
            if not (lo < p0 < hi):
                raise FitError(f"bounds: {name}: the start value {p0:g} lies outside [{lo:g}, {hi:g}]; "
                               f"widen the bounds or change the config")
            bnds[name] = (lo, hi)
        self.window = TrialWindow(sample_hz=float(sample_hz), pre_onset_s=float(pre_onset_s),
                                  rate_guard_s=float(rate_guard_s))
        self.params, self.fit_names, self.friction, self.exclude_below = params, fit, friction, exclude_below
        self.bounds, self.n_starts, self.start_jitter, self.loss = bnds, int(n_starts), float(start_jitter), loss
        self.angle_scale, self.rate_scale, self.sample_hz = float(angle_scale), float(rate_scale), float(sample_hz)
        self.pre_onset_s, self.rate_guard_s, self.offset_range_s = float(pre_onset_s), float(rate_guard_s), float(offset_range_s)
        self.max_nfev, self.regime_angle_tol, self.regime_omega_tol = int(max_nfev), float(regime_angle_tol), float(regime_omega_tol)
        self.preprocess, self.progress, self.seed, self.fd_step = preprocess, bool(progress), int(seed), float(fd_step)
        self.theta0 = float(params.leg.theta0)

    @property
    def start_values(self) -> np.ndarray:
        """Start values ``(n_p,)`` of the fitted parameters [SI] (order of ``fit_names``)."""
        return self._start.copy()

    # ------------------------------------------------------------------ learned attributes
    def __getattr__(self, name: str):
        if name.endswith("_") and not name.startswith("_"):
            raise NotFittedError(f"TrialFitter.{name} is available after fit(dataset)")
        raise AttributeError(name)

    # ------------------------------------------------------------------ data and simulation
    def _prepare(self, dataset: Dataset) -> tuple[list[PreparedTrial], PreparedTrials]:
        """The usable launched trials (:func:`sysid.data.trials.prepare_trials`) and the whole preparation."""
        if len(dataset.trials) == 0:
            first = f"; first: {dataset.rejected[0]}" if dataset.rejected else ""
            raise FitError(f"{dataset.root}: no usable trials (all {len(dataset.rejected)} rejected by the loader"
                           f"{first})")
        prepared = prepare_trials(dataset, self.params, self.window, preprocess=self.preprocess, startup=False)
        if not prepared.trials:
            raise FitError(f"{dataset.root}: no launched trial to fit ({len(prepared.skipped)} trials skipped: "
                           f"{prepared.skipped[0].why if prepared.skipped else 'none'})")
        return list(prepared.trials), prepared

    def _simulate(self, specs, values: np.ndarray) -> DenseRows:
        """One batched simulation: ``len(values)`` parameter sets x the trials' commands."""
        return self._sim(specs, values)

    def _residuals(self, rows: DenseRows, base: int, data: Sequence[PreparedTrial], offsets: np.ndarray,
                   jac: bool = False):
        """Residual blocks (and their offset derivatives) of rows ``base .. base + len(data)``."""
        r, d = [], []
        for k, td in enumerate(data):
            th, om, _ = rows.eval(base + k, td.t - offsets[k])
            _, om_w, acc_w = rows.eval(base + k, td.t_w - offsets[k])
            s = self.trial_weight(td.trial_id) ** 0.5
            r.append(s * np.concatenate([(td.theta - th) / self.angle_scale, (td.omega_w - om_w) / self.rate_scale]))
            if jac:
                d.append(s * np.concatenate([om / self.angle_scale, acc_w / self.rate_scale]))
        return r, d

    def trial_weight(self, trial_id: str) -> float:
        """The weight of ``trial_id`` (``weights`` of its folder, the part before the first ``/``; else 1)."""
        return folder_weight(trial_id, self.weights)

    def _fit_offsets_only(self, data, rows: DenseRows, base: int, off0: np.ndarray) -> np.ndarray:
        """Offsets of ``data`` with the parameters fixed (independent 1-D problems)."""
        from scipy.optimize import least_squares

        out = off0.copy()
        for k, td in enumerate(data):
            def fun(o, k=k):
                return self._residuals(rows, base + k, [td], np.array([o[0]]))[0][0]

            def jacf(o, k=k):
                return self._residuals(rows, base + k, [td], np.array([o[0]]), jac=True)[1][0][:, None]
            lo, hi = off0[k] - self._halfwidth(td), off0[k] + self._halfwidth(td)
            res = least_squares(fun, [off0[k]], jac=jacf, bounds=([lo], [hi]), loss=self.loss, f_scale=1.0, max_nfev=50)
            out[k] = res.x[0]
        return out

    def _halfwidth(self, td: PreparedTrial) -> float:
        """How far [s] the fit may move a trial's offset from its start: two uncertainties of a
        synchronised trigger, else ``offset_range_s``."""
        return 2.0 * td.t_trigger_sd_s if td.synced else self.offset_range_s

    def _initial_offsets(self, data, rows: DenseRows, base: int) -> np.ndarray:
        """Start-up offsets (:func:`onset_offsets`), a synchronised trial's own trigger time instead."""
        off = onset_offsets(data, rows, base, self._t_end, self.preprocess)
        return np.array([td.t_trigger_s if td.synced else o for td, o in zip(data, off)])

    def _zbounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.log(np.array([self.bounds[n][0] for n in self.fit_names]) / self._start)
        hi = np.log(np.array([self.bounds[n][1] for n in self.fit_names]) / self._start)
        return lo, hi

    def _penalty_fn(self):
        """``static >= coulomb`` (the config's rule) as a stiff one-sided residual, 0 when it holds."""
        fr = [self.fit_names.index(n) if n in self.fit_names else -1 for n in ("friction.coulomb", "friction.static")]
        c0, s0 = float(self.params.friction.coulomb), float(self.params.friction.static)

        def penalty(vals):
            c = vals[fr[0]] if fr[0] >= 0 else c0
            s = vals[fr[1]] if fr[1] >= 0 else s0
            return np.array([1e3 * max(0.0, (c - s) / max(s, 1e-9))])
        return penalty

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
        all_data, prepared = self._prepare(dataset)
        self._rejected = [{"trial_id": r.trial_id, "file": r.file, "why": r.reason} for r in dataset.rejected]
        prof_omega: dict[str, list[float]] = {}
        for td in all_data:
            prof_omega.setdefault(td.kin.profile_id, []).append(td.kin.omega_launch_rad_s)
        prof_median = {p: float(np.median(v)) for p, v in prof_omega.items()}       # median: robust to one odd trial
        if self.exclude_below is not None:
            data = [td for td in all_data if prof_median[td.kin.profile_id] >= self.exclude_below]
            excluded = [td for td in all_data if prof_median[td.kin.profile_id] < self.exclude_below]
            if not data:
                raise FitError(f"exclude_below {self.exclude_below:g}: every profile is excluded (recorded launch "
                               f"rates {min(prof_median.values()):.1f}-{max(prof_median.values()):.1f} rad/s)")
        else:
            data, excluded = all_data, []
        self._t_end = prepared.t_end
        self._sim = TrialSimulation(self.params, self.fit_names, self._t_end)
        specs = [td.spec for td in data]
        n_t, n_p = len(data), len(self.fit_names)
        lo_p, hi_p = self._zbounds()
        rows0 = self._simulate(specs, self._start)
        off_init = self._initial_offsets(data, rows0, 0)
        self._off_start = {td.trial_id: float(o) for td, o in zip(data, off_init)}
        # first align the offsets alone at the start parameters (a synchronised one stays at its trigger)
        aligned = self._fit_offsets_only(data, rows0, 0, off_init)
        off_init = np.where([td.synced for td in data], off_init, aligned)
        half = np.array([self._halfwidth(td) for td in data]) / _MS
        lo = np.concatenate([lo_p, -half])
        hi = np.concatenate([hi_p, half])
        sizes = [td.t.size + td.t_w.size for td in data]
        starts_idx = np.concatenate([[0], np.cumsum(sizes)])
        cache: dict[bytes, DenseRows] = {}
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(desc="fit evaluations", unit="sim", leave=False, file=sys.stderr, disable=None)
        penalty = self._penalty_fn()

        def unpack(z):
            return self._start * np.exp(z[:n_p]), off_init + z[n_p:] * _MS

        def fun(z):
            key = z.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self._simulate(specs, unpack(z)[0])
                if bar is not None:
                    bar.update(1)
            vals, off = unpack(z)
            r, _ = self._residuals(cache[key], 0, data, off)
            return np.concatenate(r + [penalty(vals)])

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
                J[starts_idx[k]:starts_idx[k + 1], n_p + k] = dr[k] * _MS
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
        self._finish(best, vals, off, data, excluded, prepared, time.perf_counter() - t_start)
        return self

    # ------------------------------------------------------------------ results
    def _finish(self, res, vals, off, data, excluded, prepared: PreparedTrials, elapsed: float) -> None:
        n_p = len(self.fit_names)
        unc = gauss_newton(res, n_p)
        fitted = {n: float(v) for n, v in zip(self.fit_names, vals)}
        notes = []
        c = fitted.get("friction.coulomb", float(self.params.friction.coulomb))
        s = fitted.get("friction.static", float(self.params.friction.static))
        if s < c:  # the config's rule static >= coulomb (the fit holds it by a penalty; clamp the rest)
            key = "friction.static" if "friction.static" in fitted else "friction.coulomb"
            fitted[key] = c if key == "friction.static" else s
            notes.append(f"static < coulomb at the optimum ({s:.4g} < {c:.4g} N): {key} clamped to {fitted[key]:.4g} N")
            vals = np.array([fitted[n] for n in self.fit_names])
        self.params_ = self.params.with_overrides(fitted, source="fit")
        self.estimates_ = {n: float(v) for n, v in zip(self.fit_names, vals)}
        self.std_ = {n: float(v) for n, v in zip(self.fit_names, unc.std(vals))}
        self.ci95_ = dict(zip(self.fit_names, unc.ci95(vals)))
        self.corr_ = unc.corr
        so = unc.std_rest(n_p) * _MS
        # offsets of the trials left out of the fit: fitted with the parameters fixed
        all_data = list(data) + list(excluded)
        rows = self._simulate([td.spec for td in all_data], vals)
        off_all = np.concatenate([off, np.zeros(len(excluded))])
        if excluded:
            off_ex0 = self._initial_offsets(excluded, rows, len(data))
            off_all[len(data):] = self._fit_offsets_only(excluded, rows, len(data), off_ex0)
        self.offsets_ = {td.kin.trial_id: float(o) for td, o in zip(all_data, off_all)}
        self.offsets_std_ = {td.kin.trial_id: float(s) for td, s in zip(data, so)}
        self.offsets_start_ = dict(self._off_start)
        self.cost_, self.nfev_ = float(res.cost), int(res.nfev)
        at_bound = [n for n, z, a, b in zip(self.fit_names, res.x[:n_p], *self._zbounds()) if z <= a + 1e-6 or z >= b - 1e-6]
        self.converged_ = bool(res.status > 0) and not at_bound
        self.trials_ = prepared.with_offsets(self.offsets_)
        self.scored_ = self.trials_.select([td.trial_id for td in all_data])
        self.dense_ = rows
        self.profiles_ = profile_errors(all_data, rows, off_all, excluded={td.trial_id for td in excluded},
                                        angle_tol=self.regime_angle_tol, omega_tol=self.regime_omega_tol)
        self.regime_ = regime(self.profiles_, self.regime_angle_tol, self.regime_omega_tol)
        self.report_ = fit_report(self, message=str(res.message) + (f"; at a bound: {', '.join(at_bound)}" if at_bound else ""),
                                  elapsed_s=elapsed, n_fitted=len(data), skipped=prepared.skipped_dicts(), rejected=self._rejected, notes=notes)

    # ------------------------------------------------------------------ checking
    def score(self) -> float:
        """Negative final cost (higher is better), sklearn style."""
        return -self.cost_

    def simulate_trial(self, trial_id: str, t_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fitted model's ``(theta, theta_dot)`` [rad], [rad/s] at camera times ``t_cam`` ``(M,)`` of a scored trial."""
        ids = [td.trial_id for td in self.scored_]
        if trial_id not in ids:
            raise FitError(f"trial {trial_id!r} was not scored")
        k = ids.index(trial_id)
        th, om, _ = self.dense_.eval(k, np.asarray(t_cam, float) - self.scored_[k].offset)
        return th, om
