"""Direct single shooting of the launch: force knots that hit a target launch rate and time.

Problem (per target ``(omega*, t*)``)::

    minimise over u in [lo, hi]^K      ((omega(u) - omega*) / s_omega)^2 + ((t(u) - t*) / s_t)^2
                                       + w_s * sum_i ((u_{i+1} - u_i) / f_ref)^2
    subject to                         launch before t_end, and theta_launch(u) in [theta_lo, theta_hi]

``u`` are ``K`` force knots every ``knot_dt`` (default 41 knots at 5 ms: a 0.2 s horizon),
linearly interpolated and held after the horizon (:class:`sysid.model.profiles.Knots`); ``lo, hi``
are the actuator limits (``-f_max, f_max`` for the rotordynamics model, ``0, f_max`` for the
simple model); ``s_omega = 1 rad/s`` and ``s_t = 1 ms`` make the cost dimensionless and
``f_ref = (hi - lo) / 2``. ``omega(u)``, ``t(u)`` and ``theta_launch(u)`` come from the batched
differentiable simulator with their exact gradients (:func:`sysid.control.evaluation.evaluate_knots`).
A target is *converged* when ``|omega - omega*| <= 0.5 rad/s`` and ``|t - t*| <= 1 ms`` with an
admissible launch angle. The full-stroke requirement (the default) is ``theta_launch >= theta_k``:
the launch happens at the spring's end; allowing the "fizzle" branch (a leg braked mid-stroke,
which launches early at ``theta < theta_k``) drops it (docs/physics.md, "The reachable set").

Solver: the batched, box-constrained Levenberg-Marquardt iteration of
:mod:`sysid.control.levenberg_marquardt` over all starts of all targets at once, with the residuals
``r = ((omega - omega*) / s_omega, (t - t*) / s_t)`` and the smoothness term as its quadratic
penalty (``P = S^T S``, ``S`` the scaled knot differences); an inadmissible launch (none, or at an
angle outside the range) has an infinite cost. A start stops once within ``inner_tol`` times the
tolerances (when several starts share a target, they all stop once one does), or once within
the tolerances and no longer improving. The simulator's cost is per time step, nearly not per
row (on one thread: 1 row 0.08 s, 225 rows 0.17 s, 1125 rows 0.20 s without gradients; 0.27 s,
0.50 s, 0.78 s with them), so the wall time is the number of sequential batched simulations: the
iteration evaluates all its trial steps in one call and takes secant Jacobians where it can. A
warm start (``library_first=False``) that stopped, or is still outside the tolerance after
``_PATIENCE`` slow iterations, is replaced in the same pass by its nearest library seed (its own
closest point is kept as an attempt), so one bad start does not add a restart pass.

Convergence is judged on simulated outcomes only, and the returned outcomes come from a final
re-simulation of the returned knots.

Initial guesses come from the step-profile library of :mod:`sysid.control.seeds`, simulated once
(cached); each target starts from its nearest library outcome. Targets that fail are restarted
from further, diverse library seeds and from the solutions of converged neighbouring targets
shifted in time (continuation), all batched.

Public API: :class:`ShootingProblem` (``.solve() -> ShootingResult``), :func:`solve_shooting`,
:class:`ShootingResult`, :class:`ShootingError`. Figures: :mod:`sysid.plotting.shooting`.

The module is a little over 600 lines because the problem and its result are one concept here:
the result carries the problem's per-target bookkeeping (attempts, restarts, simulation counts),
and the generic iteration lives apart in :mod:`sysid.control.levenberg_marquardt`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
import torch

from sysid._defaults import DEFAULT_HORIZON  # 0.2 s: 41 knots at 5 ms
from sysid._errors import InputError
from sysid.control.evaluation import Evaluation, evaluate_knots, knot_bounds, n_knots_for
from sysid.control.levenberg_marquardt import LMEvaluation, LMOptions, levenberg_marquardt
from sysid.control.seeds import Library, build_library, continuation_seeds, library_cached, nearest_seeds
from sysid.model.hybrid import FULL_STROKE_EPS, AbstractHybridModel, full_stroke
from sysid.model.params import CatapultParams
from sysid.model.profiles import DEFAULT_KNOT_DT
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END

__all__ = [
    "ShootingProblem", "ShootingResult", "ShootingError", "solve_shooting",
    "DEFAULT_HORIZON", "OMEGA_TOL", "T_TOL", "OMEGA_SCALE", "T_SCALE", "SMOOTH_WEIGHT",
]

OMEGA_TOL = 0.5         # rad/s: converged if |omega - omega*| <= this ...
T_TOL = 1e-3            # s: ... and |t - t*| <= this
OMEGA_SCALE = 1.0       # rad/s: cost unit of the launch-rate error
T_SCALE = 1e-3          # s: cost unit of the launch-time error
SMOOTH_WEIGHT = 1e-3    # weight of the knot-difference (smoothness) term


class ShootingError(RuntimeError):
    """Raised by :meth:`ShootingProblem.solve` with ``throw=True`` when a target did not converge."""


# ----------------------------------------------------------------------------- results
@dataclass
class ShootingResult:
    """Outcome of a :class:`ShootingProblem` with ``N`` targets.

    Arrays have shape ``(N,)`` unless noted. ``achieved`` values come from a final batched
    re-simulation of ``knots`` (the same call ``python -m sysid.simulate --knots`` makes).

    Attributes
    ----------
    targets : numpy.ndarray, shape ``(N, 2)``
        ``(omega* [rad/s], t* [s])``.
    knots : numpy.ndarray, shape ``(N, K)``
        Best knot vector per target [N], within the bounds.
    knot_dt : float
        Knot interval [s].
    omega, t_launch, theta_launch
        Achieved launch rate [rad/s], time [s], angle [rad] (NaN where not launched).
    launched, admissible, converged : bool arrays
        Launched; launch angle within the required range; within tolerance and admissible.
    error_omega, error_t
        ``omega - omega*`` [rad/s], ``t - t*`` [s].
    distance
        ``sqrt((error_omega / s_omega)^2 + (error_t / s_t)^2)``: dimensionless distance of the
        closest point found (``s_omega = 1 rad/s``, ``s_t = 1 ms`` by default).
    cost
        Final cost (error terms plus the smoothness term).
    peak_tension, min_tension
        Line tension over the moving phase [N] (the delivered force stays positive if > 0).
    iterations
        Levenberg-Marquardt iterations of the winning attempt.
    attempts
        Starts tried for the target.
    n_simulations : int
        Trajectories simulated in total (all targets, all iterations).
    wall_time_s : float
        Wall-clock time of :meth:`ShootingProblem.solve` [s] (library included).
    library_time_s : float
        Part of it spent simulating the seed library (0 when cached).
    info : dict
        ``model``, ``bounds_N``, ``full_stroke_required``, ``theta_range_rad``, ``library_size`` (0: not
        used) and the sequential batched simulations the solve made, which set its wall time:
        ``n_jacobian_calls`` (with gradients), ``n_trial_calls`` (trial steps), ``n_passes``; the final
        re-simulation comes on top.
    """

    targets: np.ndarray
    knots: np.ndarray
    knot_dt: float
    omega: np.ndarray
    t_launch: np.ndarray
    theta_launch: np.ndarray
    launched: np.ndarray
    admissible: np.ndarray
    converged: np.ndarray
    error_omega: np.ndarray
    error_t: np.ndarray
    distance: np.ndarray
    cost: np.ndarray
    peak_tension: np.ndarray
    min_tension: np.ndarray
    iterations: np.ndarray
    attempts: np.ndarray
    n_simulations: int
    wall_time_s: float
    library_time_s: float
    theta_k: float
    tolerances: tuple[float, float]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_targets(self) -> int:
        return int(self.targets.shape[0])

    @property
    def success(self) -> bool:
        """Every target converged."""
        return bool(self.converged.all())

    @property
    def full_stroke(self) -> np.ndarray:
        """Launched at the spring's end (``theta_launch >= theta_k``)."""
        return full_stroke(self.launched, self.theta_launch, self.theta_k)

    @property
    def time_per_target_s(self) -> float:
        """Wall-clock time per target [s] (the batch's time divided by ``N``)."""
        return self.wall_time_s / max(self.n_targets, 1)

    def row(self, i: int = 0) -> dict[str, Any]:
        """JSON-ready dict of target ``i`` (the ``python -m sysid.shoot --json`` contract)."""
        def f(v):
            v = float(v)
            return v if math.isfinite(v) else None
        return {
            "target": {"omega_launch_rad_s": f(self.targets[i, 0]), "t_launch_s": f(self.targets[i, 1])},
            "achieved": {"omega_launch_rad_s": f(self.omega[i]), "t_launch_s": f(self.t_launch[i]),
                         "theta_launch_rad": f(self.theta_launch[i])},
            "error": {"omega_rad_s": f(self.error_omega[i]), "t_s": f(self.error_t[i])},
            "distance": f(self.distance[i]),
            "converged": bool(self.converged[i]),
            "launched": bool(self.launched[i]),
            "full_stroke": bool(self.full_stroke[i]),
            "knots_N": [float(v) for v in self.knots[i]],
            "knot_dt_s": self.knot_dt,
            "n_knots": int(self.knots.shape[1]),
            "solve_time_s": self.time_per_target_s,
            "peak_tension_N": f(self.peak_tension[i]),
            "min_tension_N": f(self.min_tension[i]),
            "cost": f(self.cost[i]),
            "iterations": int(self.iterations[i]),
            "attempts": int(self.attempts[i]),
            "tolerance": {"omega_rad_s": self.tolerances[0], "t_s": self.tolerances[1]},
        }


# ----------------------------------------------------------------------------- the problem
@dataclass(eq=False)
class ShootingProblem:
    """Direct single shooting of launch targets over force knots (see the module notes).

    Parameters
    ----------
    model
        Hybrid model (:class:`sysid.RotorModel`; :class:`sysid.SimpleModel` works with knots in
        ``[0, f_max]``).
    params
        Parameter set.
    targets : array_like, shape ``(N, 2)`` or ``(2,)``
        ``(omega* [rad/s], t* [s])`` per target; ``omega* > 0``, ``t* > 0``.
    knot_dt
        Knot interval [s] (default 5 ms).
    horizon
        Time of the last knot [s] (default 0.2 s: 41 knots); a multiple of ``knot_dt``.
    full_stroke
        Require the launch at the spring's end (``theta_launch >= theta_k``). ``False`` allows the
        fizzle branch (any launch angle).
    min_theta, max_theta
        Explicit launch-angle range [rad] (override ``full_stroke``'s lower bound; ``max_theta``
        below ``theta_k`` confines a search to the fizzle branch).
    omega_scale, t_scale
        Cost units [rad/s], [s] (scalars or ``(N,)`` arrays: per-target weights).
    smooth_weight
        Weight ``w_s`` of the knot-difference term.
    omega_tol, t_tol
        Convergence tolerances [rad/s], [s].
    inner_tol
        A target stops iterating once within ``inner_tol`` times the tolerances.
    max_iter
        Levenberg-Marquardt iterations per pass.
    stall_tol
        A start stops after 6 iterations (2 once within tolerance) that each lower its cost by less
        than this fraction.
    restarts
        Further starts per failed target (diverse library seeds; continuation seeds come on top).
    continuation
        Restart failed targets also from converged neighbours' knots, shifted in time.
    initial_knots : array_like, shape ``(N, K)`` or ``(K,)``, optional
        Extra user starting points, tried before the library's.
    library_first : bool
        With ``initial_knots``, also start every target from its nearest library seed in the first
        pass (default). ``False`` (a warm start, e.g. from the inverse model's knots) starts from
        ``initial_knots`` alone; only the targets they do not solve go on to the library seeds.
    dt, t_end
        Simulator step and horizon [s] (keep the defaults for ``python -m sysid.simulate``
        to reproduce the results).
    secant
        Update the Jacobian by secant (Broyden) steps after well-predicted accepted steps (default);
        ``False``: an exact Jacobian after every accepted step.
    """

    model: AbstractHybridModel
    params: CatapultParams
    targets: Any
    knot_dt: float = DEFAULT_KNOT_DT
    horizon: float = DEFAULT_HORIZON
    full_stroke: bool = True
    min_theta: Optional[float] = None
    max_theta: Optional[float] = None
    omega_scale: Any = OMEGA_SCALE
    t_scale: Any = T_SCALE
    smooth_weight: float = SMOOTH_WEIGHT
    omega_tol: float = OMEGA_TOL
    t_tol: float = T_TOL
    inner_tol: float = 0.05
    max_iter: int = 30
    stall_tol: float = 1e-2
    restarts: int = 4
    continuation: bool = True
    initial_knots: Any = None
    library_first: bool = True
    dt: float = DEFAULT_DT
    t_end: float = DEFAULT_T_END
    secant: bool = True

    #: damping multipliers of the trial steps tried together in each iteration (one batched simulation)
    _MU_FACTORS = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)
    #: an accepted step whose gain ratio is at least this updates the Jacobian by a secant (Broyden) step
    _SECANT_RHO = 0.5
    #: a warm start (``library_first=False``) outside the tolerance after this many slow iterations is
    #: replaced by its nearest library seed in the same pass
    _PATIENCE = 2
    #: rows of the damped Gauss-Newton systems solved at once (memory: rows x 6 x K x K doubles)
    _SOLVE_ROWS = 512

    def __post_init__(self):
        tg = np.asarray(self.targets, dtype=float)
        if tg.ndim == 1:
            tg = tg.reshape(1, -1)
        if tg.ndim != 2 or tg.shape[1] != 2 or tg.shape[0] < 1:
            raise InputError(f"shooting: targets must have shape (N, 2) = (omega [rad/s], t_launch [s]), got {tg.shape}")
        if not np.all(np.isfinite(tg)):
            raise InputError("shooting: targets must be finite")
        if np.any(tg[:, 0] <= 0):
            raise InputError("shooting: target omega must be > 0 rad/s")
        if np.any(tg[:, 1] <= 0):
            raise InputError("shooting: target t_launch must be > 0 s")
        self.targets = tg
        self.n_knots = n_knots_for(self.horizon, self.knot_dt)
        self.lo, self.hi = knot_bounds(self.model, self.params)
        if not self.lo < self.hi:
            raise InputError(f"shooting: empty knot range [{self.lo}, {self.hi}] N")
        N = tg.shape[0]
        self._s_om = np.broadcast_to(np.asarray(self.omega_scale, dtype=float), (N,)).copy()
        self._s_t = np.broadcast_to(np.asarray(self.t_scale, dtype=float), (N,)).copy()
        if np.any(self._s_om <= 0) or np.any(self._s_t <= 0):
            raise InputError("shooting: omega_scale and t_scale must be > 0")
        for name in ("omega_tol", "t_tol", "inner_tol"):
            if not getattr(self, name) > 0:
                raise InputError(f"shooting: {name} must be > 0")
        if int(self.max_iter) < 0 or int(self.restarts) < 0:
            raise InputError("shooting: max_iter and restarts must be >= 0")
        theta_k = float(self.params.extensor.theta_k)
        lo_default = theta_k - FULL_STROKE_EPS if self.full_stroke else -math.inf
        th_lo = lo_default if self.min_theta is None else self.min_theta
        th_hi = math.inf if self.max_theta is None else self.max_theta
        self._th_lo = np.broadcast_to(np.asarray(th_lo, dtype=float), (N,)).copy()
        self._th_hi = np.broadcast_to(np.asarray(th_hi, dtype=float), (N,)).copy()
        if np.any(np.isnan(self._th_lo)) or np.any(np.isnan(self._th_hi)) or np.any(self._th_lo > self._th_hi):
            raise InputError("shooting: the launch-angle range must satisfy min_theta <= max_theta")
        if self.initial_knots is not None:
            ik = np.asarray(self.initial_knots, dtype=float)
            ik = np.broadcast_to(ik.reshape(-1, self.n_knots) if ik.ndim == 1 else ik, (N, self.n_knots))
            if not np.all(np.isfinite(ik)):
                raise InputError("shooting: initial_knots must be finite")
            self.initial_knots = np.clip(ik, self.lo, self.hi)

    # ------------------------------------------------------------------ pieces
    @property
    def n_targets(self) -> int:
        return int(self.targets.shape[0])

    def admissible(self, launched: np.ndarray, theta: np.ndarray, idx: Optional[np.ndarray] = None) -> np.ndarray:
        """Launched with the launch angle in the range of targets ``idx`` (bool, shape of ``launched``).

        ``launched``, ``theta`` [rad]: shape ``(R,)`` for the targets ``idx`` ``(R,)`` (default:
        all targets, ``R = N``); or ``(R, M)``, one row per target.
        """
        th = np.nan_to_num(np.asarray(theta, dtype=float), nan=-np.inf)
        idx = np.arange(self.n_targets) if idx is None else np.asarray(idx)
        lo, hi = self._th_lo[idx], self._th_hi[idx]
        if th.ndim == 2:
            lo, hi = lo[:, None], hi[:, None]
        return np.asarray(launched) & (th >= lo) & (th <= hi)

    def evaluate(self, knots, jacobian: bool = False) -> Evaluation:
        """:func:`evaluate_knots` with this problem's model, knot interval and simulator settings."""
        return evaluate_knots(self.model, self.params, torch.as_tensor(np.asarray(knots, dtype=float)), self.knot_dt,
                              jacobian=jacobian, dt=self.dt, t_end=self.t_end)

    def library(self) -> Library:
        """The (cached) seed library of this problem's model and knot grid."""
        return build_library(self.model, self.params, self.knot_dt, self.n_knots, dt=self.dt, t_end=self.t_end)

    def seeds(self, lib: Library, idx: np.ndarray, count: int, skip: int = 0, sep: float = 1.0) -> np.ndarray:
        """Library rows for targets ``idx``: :func:`sysid.control.seeds.nearest_seeds` in this problem's units.

        Returns an ``(len(idx), count)`` int array of library indices (``-1`` where too few);
        the first ``skip`` picks of each target are left out (already tried).
        """
        idx = np.asarray(idx)
        M = lib.launched.size
        ok = self.admissible(np.broadcast_to(lib.launched, (len(idx), M)), np.broadcast_to(lib.theta, (len(idx), M)), idx)
        return nearest_seeds(lib, self.targets[idx], ok, self._s_om[idx], self._s_t[idx], count, skip=skip, sep=sep,
                             sep_t_unit=T_SCALE)

    # ------------------------------------------------------------------ the solver
    def iterate(self, x0: np.ndarray, tgt_idx: np.ndarray, progress: bool = False,
                desc: str = "shooting", fallback=None) -> dict[str, Any]:
        """Batched box-constrained Levenberg-Marquardt from the starts ``x0`` (one pass).

        Parameters
        ----------
        x0 : numpy.ndarray, shape ``(R, K)``
            Starting knots [N] (clipped to the bounds).
        tgt_idx : numpy.ndarray of int, shape ``(R,)``
            Target of each start (several starts may share a target).
        progress, desc
            tqdm progress bar and its label.
        fallback : callable, optional
            ``fallback(targets) -> (n, K)`` replacement starts (NaN rows: none) for hopeless starts
            (see the module notes); ``None``: no replacement.

        Returns
        -------
        dict
            ``x`` ``(R', K)`` final knots; ``omega``, ``t``, ``theta``, ``launched``, ``cost``, ``nit``,
            ``peak``, ``min``, ``tgt`` (target index) ``(R',)`` at them, where ``R' = R`` plus the starts
            abandoned for a fallback (appended); ``replaced_targets``; ``n_sim``: trajectories
            simulated; ``n_jacobian_calls``, ``n_trial_calls``: batched simulations with and without
            gradients.
        """
        tgt_idx = np.asarray(tgt_idx, dtype=int)
        R, K = x0.shape
        tg = torch.as_tensor(self.targets[tgt_idx])
        s_om = torch.as_tensor(self._s_om[tgt_idx])
        s_t = torch.as_tensor(self._s_t[tgt_idx])
        f_ref = 0.5 * (self.hi - self.lo)
        ws = math.sqrt(self.smooth_weight) / f_ref
        D = torch.zeros(K - 1, K, dtype=torch.float64)
        if K > 1:
            idx = torch.arange(K - 1)
            D[idx, idx], D[idx, idx + 1] = -1.0, 1.0
        S = ws * D                                                           # smoothness residual rs = S u
        StS = S.T @ S
        inner_om = self.inner_tol * self.omega_tol
        inner_t = self.inner_tol * self.t_tol

        def evaluate(x: torch.Tensor, rows: torch.Tensor, jacobian: bool) -> LMEvaluation:
            ev = self.evaluate(x, jacobian=jacobian)
            r_om = (ev.omega - tg[rows, 0]) / s_om[rows]
            r_t = (ev.t - tg[rows, 1]) / s_t[rows]
            rs = x @ S.T
            cost = 0.5 * (r_om**2 + r_t**2 + (rs**2).sum(1))
            adm = torch.as_tensor(self.admissible(ev.launched.numpy(), ev.theta.numpy(), tgt_idx[rows.numpy()]))
            cost = torch.where(adm & torch.isfinite(cost), cost, torch.full_like(cost, math.inf))
            J = None
            if jacobian:
                J = torch.stack([ev.J_omega / s_om[rows, None], ev.J_t / s_t[rows, None]], dim=1)  # (R, 2, K)
            outputs = {"omega": ev.omega, "t": ev.t, "theta": ev.theta, "launched": ev.launched,
                       "peak": ev.peak_tension, "min": ev.min_tension}
            return LMEvaluation(torch.stack([r_om, r_t], 1), J, cost, outputs)

        tgt_t = torch.as_tensor(tgt_idx)
        shared = bool(np.unique(tgt_idx).size < R)      # several starts of one target (restarts)

        def finished(out: dict, cost: torch.Tensor, stall: torch.Tensor) -> torch.Tensor:
            e_om, e_t = (out["omega"] - tg[:, 0]).abs(), (out["t"] - tg[:, 1]).abs()
            close = (e_om <= inner_om) & (e_t <= inner_t) & torch.isfinite(cost)
            if shared:
                # a start of a target reached the inner tolerance: its other starts stop too
                hit = torch.zeros(self.n_targets, dtype=torch.bool)
                hit[tgt_t[close]] = True
                close = close | hit[tgt_t]
            # within tolerance and no longer improving (e.g. a target on the boundary): stop early
            settled = (e_om <= self.omega_tol) & (e_t <= self.t_tol) & (stall >= 2)
            return close | settled

        def satisfied(out: dict, cost: torch.Tensor) -> torch.Tensor:
            return (((out["omega"] - tg[:, 0]).abs() <= self.omega_tol) & ((out["t"] - tg[:, 1]).abs() <= self.t_tol)
                    & torch.isfinite(cost))

        fb = None if fallback is None else (lambda rows: fallback(tgt_idx[rows]))
        opts = LMOptions(max_iter=int(self.max_iter), stall_tol=self.stall_tol, max_stall=6, secant=self.secant,
                         mu_factors=tuple(self._MU_FACTORS), secant_rho=self._SECANT_RHO, patience=self._PATIENCE,
                         solve_rows=self._SOLVE_ROWS)
        lm = levenberg_marquardt(x0, evaluate, StS, self.lo, self.hi, opts, finished=finished, satisfied=satisfied,
                                 fallback=fb, progress=progress, desc=desc)
        o = lm.outputs
        out = {"x": lm.x, "omega": o["omega"], "t": o["t"], "theta": o["theta"], "launched": o["launched"],
               "cost": lm.cost, "nit": lm.nit, "peak": o["peak"], "min": o["min"]}
        out = {k: v.numpy() for k, v in out.items()}
        out["tgt"] = tgt_idx[lm.rows]
        # the Jacobian simulations double their batch (one copy per output: evaluate_knots)
        return {**out, "n_sim": 2 * lm.n_jacobian_rows + lm.n_trial_rows, "replaced_targets": tgt_idx[lm.replaced],
                "n_jacobian_calls": lm.n_jacobian_calls, "n_trial_calls": lm.n_trial_calls}

    def _score(self, idx: np.ndarray, omega: np.ndarray, t: np.ndarray, adm: np.ndarray) -> np.ndarray:
        """Dimensionless distance to the targets ``idx`` (inf where inadmissible)."""
        d = np.hypot((omega - self.targets[idx, 0]) / self._s_om[idx], (t - self.targets[idx, 1]) / self._s_t[idx])
        return np.where(adm & np.isfinite(d), d, np.inf)

    def _converged(self, idx, omega, t, adm) -> np.ndarray:
        return (adm & (np.abs(omega - self.targets[idx, 0]) <= self.omega_tol)
                & (np.abs(t - self.targets[idx, 1]) <= self.t_tol))

    def solve(self, *, progress: bool = False, throw: bool = False) -> ShootingResult:
        """Solve every target (batched); see the module notes for the algorithm.

        Parameters
        ----------
        progress
            Show tqdm progress bars (one per pass).
        throw
            Raise :class:`ShootingError` if a target did not converge (default: report it in
            ``converged``; an unreachable target is not an error).

        Returns
        -------
        ShootingResult
        """
        t_start = time.perf_counter()
        N, K = self.n_targets, self.n_knots
        was_cached = library_cached(self.model, self.params, self.knot_dt, K, dt=self.dt, t_end=self.t_end)
        warm_only = self.initial_knots is not None and not self.library_first
        lib_box: dict[str, Library] = {}

        def library() -> Library:      # built on first use: a warm start that solves everything needs none
            if "lib" not in lib_box:
                lib_box["lib"] = self.library()
            return lib_box["lib"]
        best = {"x": np.zeros((N, K)), "score": np.full(N, np.inf), "omega": np.full(N, np.nan),
                "t": np.full(N, np.nan), "nit": np.zeros(N, dtype=int), "cost": np.full(N, np.inf)}
        attempts = np.zeros(N, dtype=int)
        n_sim = 0
        calls = {"jacobian": 0, "trial": 0, "passes": 0}

        tried_first = np.zeros(N, dtype=bool)   # the nearest library seed was tried (in-pass fallback)

        def fallback(tgt: np.ndarray) -> np.ndarray:
            lib = library()
            first = self.seeds(lib, tgt, 1)[:, 0]
            xs = np.full((tgt.size, K), np.nan)
            xs[first >= 0] = lib.knots[first[first >= 0]]
            return xs

        def run(x0: np.ndarray, idx: np.ndarray, desc: str, fb=None):
            nonlocal n_sim
            if idx.size == 0:
                return
            out = self.iterate(x0, idx, progress, desc, fallback=fb)
            n_sim += out["n_sim"]
            calls["jacobian"] += out["n_jacobian_calls"]
            calls["trial"] += out["n_trial_calls"]
            calls["passes"] += 1
            tried_first[out["replaced_targets"]] = True
            idx = out["tgt"]
            adm = self.admissible(out["launched"], out["theta"], idx)
            score = self._score(idx, out["omega"], out["t"], adm)
            # cost breaks ties (among converged starts, prefer the smoother profile)
            conv = self._converged(idx, out["omega"], out["t"], adm)
            key = np.where(conv, -1.0 / (1.0 + out["cost"]), score)
            np.add.at(attempts, idx, 1)
            for r in np.argsort(key):
                i = idx[r]
                bconv = self._converged(np.array([i]), best["omega"][i:i + 1], best["t"][i:i + 1],
                                        np.isfinite(best["score"][i:i + 1]))[0]
                bkey = -1.0 / (1.0 + best["cost"][i]) if bconv else best["score"][i]
                if key[r] < bkey:
                    best["x"][i], best["score"][i] = out["x"][r], score[r]
                    best["omega"][i], best["t"][i] = out["omega"][r], out["t"][r]
                    best["nit"][i], best["cost"][i] = out["nit"][r], out["cost"][r]

        def failed() -> np.ndarray:
            ok = self._converged(np.arange(N), best["omega"], best["t"], np.isfinite(best["score"]))
            return np.nonzero(~ok)[0]

        # pass 1: user guesses and the nearest library seed of every target
        x0, idx = [], []
        if self.initial_knots is not None:
            x0.append(self.initial_knots)
            idx.append(np.arange(N))
        if not warm_only:
            lib = library()
            first = self.seeds(lib, np.arange(N), 1)[:, 0]
            if np.all(first < 0) and self.initial_knots is None:
                raise InputError("shooting: no profile of the seed library launches with an admissible angle "
                                 "(check the parameters and the launch-angle requirement)")
            has = first >= 0
            x0.append(lib.knots[first[has]])
            idx.append(np.nonzero(has)[0])
        run(np.concatenate(x0), np.concatenate(idx), "shooting", fb=fallback if warm_only else None)

        # pass 2: restarts of the failures: diverse library seeds and converged neighbours (continuation)
        fail = failed()
        if fail.size and (self.restarts > 0 or self.continuation):
            x0, idx = [], []
            if self.restarts > 0:
                lib = library()
                for sub in (fail[~tried_first[fail]], fail[tried_first[fail]]):
                    if sub.size == 0:
                        continue
                    skip = 1 if (not warm_only or tried_first[sub[0]]) else 0
                    more = self.seeds(lib, sub, int(self.restarts), skip=skip)
                    for c in range(more.shape[1]):
                        ok = more[:, c] >= 0
                        x0.append(lib.knots[more[ok, c]])
                        idx.append(sub[ok])
            if self.continuation:
                xs, ids = self._neighbour_seeds(fail, best)
                x0 += xs
                idx += ids
            if idx:
                run(np.concatenate(x0), np.concatenate(idx), "restarts")
            # pass 3: one more round of continuation from what pass 2 solved
            fail2 = failed()
            if self.continuation and 0 < fail2.size < fail.size:
                xs, ids = self._neighbour_seeds(fail2, best)
                if ids:
                    run(np.concatenate(xs), np.concatenate(ids), "continuation")

        # final re-simulation of the chosen knots: the values the user gets (and re-simulates)
        ev = self.evaluate(best["x"])
        om, tl, th = ev.omega.numpy(), ev.t.numpy(), ev.theta.numpy()
        launched = ev.launched.numpy()
        adm = self.admissible(launched, th)
        idx_all = np.arange(N)
        conv = self._converged(idx_all, om, tl, adm)
        err_om, err_t = om - self.targets[:, 0], tl - self.targets[:, 1]
        dist = np.hypot(err_om / self._s_om, err_t / self._s_t)
        wall = time.perf_counter() - t_start
        result = ShootingResult(
            targets=self.targets.copy(), knots=best["x"], knot_dt=self.knot_dt, omega=om, t_launch=tl,
            theta_launch=th, launched=launched, admissible=adm, converged=conv, error_omega=err_om, error_t=err_t,
            distance=dist, cost=best["cost"], peak_tension=ev.peak_tension.numpy(),
            min_tension=ev.min_tension.numpy(), iterations=best["nit"], attempts=attempts,
            n_simulations=int(n_sim + N), wall_time_s=wall,
            library_time_s=0.0 if (was_cached or "lib" not in lib_box) else lib_box["lib"].wall_time_s,
            theta_k=float(self.params.extensor.theta_k), tolerances=(self.omega_tol, self.t_tol),
            info={"model": self.model.name, "bounds_N": [self.lo, self.hi], "full_stroke_required": self.full_stroke,
                  "theta_range_rad": [float(self._th_lo.min()), float(self._th_hi.max())], "library_size": int(lib_box["lib"].knots.shape[0]) if "lib" in lib_box else 0,
                  # sequential batched simulations (the wall time): with gradients, trial steps, passes; + 1 final
                  "n_jacobian_calls": calls["jacobian"], "n_trial_calls": calls["trial"], "n_passes": calls["passes"]},
        )
        if throw and not result.success:
            bad = np.nonzero(~conv)[0]
            raise ShootingError(f"shooting: {bad.size} of {N} targets did not converge (first: target "
                                f"{self.targets[bad[0]].tolist()}, distance {dist[bad[0]]:.3g})")
        return result

    def _neighbour_seeds(self, fail: np.ndarray, best: dict, count: int = 2) -> tuple[list, list]:
        """Knots of the ``count`` nearest converged targets, shifted in time by the target-time difference."""
        ok = self._converged(np.arange(self.n_targets), best["omega"], best["t"], np.isfinite(best["score"]))
        return continuation_seeds(self.targets, best["x"], ok, fail, self.knot_dt, self.lo, self.hi, count=count,
                                  omega_unit=OMEGA_SCALE, t_unit=T_SCALE)


def solve_shooting(model: AbstractHybridModel, params: CatapultParams, targets, *, progress: bool = False,
                   throw: bool = False, **kwargs) -> ShootingResult:
    """One-call form of ``ShootingProblem(model, params, targets, **kwargs).solve()``.

    Unknown keywords raise :class:`TypeError` (they are :class:`ShootingProblem`'s parameters).
    """
    return ShootingProblem(model, params, targets, **kwargs).solve(progress=progress, throw=throw)

