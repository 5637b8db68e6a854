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
differentiable simulator (:func:`sysid.solver.simulator.simulate`); their exact gradients (event
times included, by the implicit function theorem) are taken with autograd. A target is
*converged* when ``|omega - omega*| <= 0.5 rad/s`` and ``|t - t*| <= 1 ms`` with an admissible
launch angle. The full-stroke requirement (the default) is ``theta_launch >= theta_k``: the
launch happens at the spring's end; allowing the "fizzle" branch (a leg braked mid-stroke,
which launches early at ``theta < theta_k``) drops it (shared/PHYSICS.md, "The reachable set").

Solver: a batched, box-constrained Levenberg-Marquardt (Gauss-Newton) iteration over all
targets at once. The cost is separable over targets, so every target keeps its own damping
``mu``, accepts or rejects its own steps and drops out once converged. The step solves
``(J^T J + S^T S + mu I) delta = -g`` on the free knots (a knot at a bound whose gradient points
outward is held: the projected Newton method of Bertsekas 1982), then clips to the box. Nielsen's damping update (Madsen, Nielsen &
Tingleff, *Methods for non-linear least squares problems*, 2004, sec. 3.2). Rejected trials
(no launch, inadmissible angle, higher cost) only raise ``mu``.

The simulator's cost is per time step, nearly not per row (measured on one thread: 1 row 0.08 s,
225 rows 0.17 s, 1125 rows 0.20 s without gradients; 0.27 s, 0.50 s, 0.78 s with them), so the
wall time is the number of sequential batched simulations, the gradient ones above all. Hence:

* each iteration simulates, in ONE batch without gradients, the trial steps of every remaining
  start at several dampings (``mu`` times :attr:`ShootingProblem._MU_FACTORS`) and keeps the
  lowest accepted cost (a parallel line search over the damping);
* after an accepted step whose gain ratio is at least ``_SECANT_RHO`` the Jacobian is updated by
  Broyden's rank-one secant formula instead of a gradient simulation; a poorer step, or a failed
  step from a secant Jacobian, gets the exact Jacobian (``d omega/du`` and ``d t/du``, from one
  backward pass over a doubled batch) in one batched simulation of the rows that go on;
* when several starts share a target, they all stop once one reaches the inner tolerance;
* a warm start (``library_first=False``) that stopped, or is still outside the tolerance after
  ``_PATIENCE`` slow iterations, is replaced in the same pass by its nearest library seed (its
  own closest point is kept as an attempt), so one bad start does not add a restart pass.

Convergence is judged on simulated outcomes only, and the returned outcomes come from a final
re-simulation of the returned knots.

Initial guesses come from a library of step profiles (:func:`step_library`): ``+f_max`` until
a switch time, a drop to a "dip" level (from just below the release level to ``-f_max``), then
a ramp to a final level; the two ends of the reachable set are members of it (the release just
below the release level then ``+f_max``; the steepest drop to ``-f_max``). The library is
simulated once (one batched call, cached) and each target starts from its nearest library
outcome. Targets that fail are restarted from further, diverse library seeds and from the
solutions of converged neighbouring targets shifted in time (continuation), all batched.

Public API: :class:`ShootingProblem` (``.solve() -> ShootingResult``), :func:`solve_shooting`,
:class:`ShootingResult`, :func:`step_library`, :class:`ShootingError`.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np
import torch

from sysid._errors import InputError
from sysid.model.hybrid import FULL_STROKE_EPS, AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import DEFAULT_KNOT_DT, Knots
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END, simulate

__all__ = [
    "ShootingProblem", "ShootingResult", "ShootingError", "solve_shooting", "step_library", "Library",
    "knot_bounds", "n_knots_for", "torch_threads", "build_library", "time_shift", "Evaluation", "evaluate_knots",
    "representative_targets", "targets_figure", "result_conv_grid",
    "DEFAULT_HORIZON", "OMEGA_TOL", "T_TOL", "OMEGA_SCALE", "T_SCALE", "SMOOTH_WEIGHT",
]

DEFAULT_HORIZON = 0.2   # s: 41 knots at 5 ms
OMEGA_TOL = 0.5         # rad/s: converged if |omega - omega*| <= this ...
T_TOL = 1e-3            # s: ... and |t - t*| <= this
OMEGA_SCALE = 1.0       # rad/s: cost unit of the launch-rate error
T_SCALE = 1e-3          # s: cost unit of the launch-time error
SMOOTH_WEIGHT = 1e-3    # weight of the knot-difference (smoothness) term


class ShootingError(RuntimeError):
    """Raised by :meth:`ShootingProblem.solve` with ``throw=True`` when a target did not converge."""


# ----------------------------------------------------------------------------- helpers
@contextlib.contextmanager
def torch_threads(n: Optional[int]):
    """Run the block with ``torch.set_num_threads(n)`` (restored after; ``None``: unchanged).

    The batched simulator's tensors are small (``B x 4``); on a loaded 2-core machine intra-op
    threads spin on each other (measured: a 2430-row simulation took 0.7 s on one thread and
    20-34 s on two while another process ran), so the command-line tools default to one.
    """
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def n_knots_for(horizon: float, knot_dt: float) -> int:
    """Number of knots ``K = horizon / knot_dt + 1`` (``horizon`` must be a multiple of ``knot_dt``)."""
    if not (math.isfinite(knot_dt) and knot_dt > 0):
        raise InputError(f"shooting: knot_dt must be a positive number [s], got {knot_dt!r}")
    if not (math.isfinite(horizon) and horizon >= 0):
        raise InputError(f"shooting: horizon must be a non-negative number [s], got {horizon!r}")
    q = horizon / knot_dt
    k = int(round(q))
    if abs(q - k) > 1e-6 * max(1.0, q):
        raise InputError(f"shooting: the horizon {horizon:g} s must be a multiple of the knot interval {knot_dt:g} s")
    return k + 1


def knot_bounds(model: AbstractHybridModel, params: CatapultParams) -> tuple[float, float]:
    """Box ``(lo, hi)`` [N] of the knots: the model's clipping range intersected with ``[-f_max, f_max]``."""
    lo, hi = (float(torch.as_tensor(v).detach().reshape(-1)[0]) for v in model.command_limits(params))
    f_max = float(params.actuator.f_max)
    return max(lo, -f_max), min(hi, f_max)


def time_shift(knots: np.ndarray, shift: np.ndarray, knot_dt: float, fill: Optional[float] = None) -> np.ndarray:
    """Knot profiles delayed by ``shift`` [s]: ``u'(t) = u(t - shift)``, ends held.

    Parameters
    ----------
    knots : numpy.ndarray, shape ``(B, K)``
        Knot values [N].
    shift : numpy.ndarray, shape ``(B,)``
        Delays [s] (negative: earlier).
    knot_dt : float
        Knot interval [s].
    fill : float, optional
        Value before the delayed start [N] (default: the first knot's); the upper bound keeps the
        leg held, so that a delayed profile is the same profile released later.

    Returns
    -------
    numpy.ndarray, shape ``(B, K)``
    """
    knots = np.atleast_2d(np.asarray(knots, dtype=float))
    B, K = knots.shape
    tk = np.arange(K) * knot_dt
    shift = np.broadcast_to(np.asarray(shift, dtype=float), (B,))
    out = []
    for row, s in zip(knots, shift):
        if fill is not None and s > 0:
            # prepend the fill value one knot interval before the start: u = fill for t <= s - knot_dt
            tt = np.concatenate([[-knot_dt], tk])
            vv = np.concatenate([[fill], row])
            out.append(np.interp(tk - s, tt, vv, left=fill))
        else:
            out.append(np.interp(tk - s, tk, row))
    return np.stack(out)


@dataclass
class Evaluation:
    """Launch outcome of a batch of knot vectors (tensors of shape ``(B,)`` unless noted).

    ``omega`` [rad/s], ``t`` [s], ``theta`` [rad] (NaN where not launched), ``launched`` (bool),
    ``peak_tension``/``min_tension`` [N]; ``J_omega``, ``J_t`` ``(B, K)``: exact gradients
    ``d omega / du`` [rad/s/N] and ``d t / du`` [s/N] (``None`` unless requested; zero rows
    where not launched).
    """

    omega: torch.Tensor
    t: torch.Tensor
    theta: torch.Tensor
    launched: torch.Tensor
    peak_tension: torch.Tensor
    min_tension: torch.Tensor
    J_omega: Optional[torch.Tensor] = None
    J_t: Optional[torch.Tensor] = None


def evaluate_knots(model: AbstractHybridModel, params: CatapultParams, knots: torch.Tensor, knot_dt: float, *,
                   jacobian: bool = False, dt: float = DEFAULT_DT, t_end: float = DEFAULT_T_END) -> Evaluation:
    """Simulate ``B`` knot vectors in one batch; optionally the exact Jacobians of launch rate and time.

    Parameters
    ----------
    model, params
        Hybrid model and parameter set.
    knots : torch.Tensor, shape ``(B, K)``
        Knot values [N] (float64).
    knot_dt
        Knot interval [s].
    jacobian
        Also return ``J_omega`` and ``J_t``: the batch is simulated twice over (``2B`` rows) with
        the graph and one backward pass of ``sum(omega[:B]) + sum(t[B:])`` gives both (rows are
        independent, so the gradient of a row sum is every row's gradient).
    dt, t_end
        Simulator step and horizon [s].

    Returns
    -------
    Evaluation
    """
    knots = knots.detach().to(torch.float64)
    if not jacobian:
        with torch.no_grad():
            r = simulate(model, params, Knots(knots, knot_dt), dt=dt, t_end=t_end, throw=False)
        return Evaluation(r.omega_launch, r.t_launch, r.theta_launch, r.launched, r.peak_tension, r.min_tension)
    # Each knot vector is simulated twice in one batch (two leaves): one backward pass of
    # sum(omega of copy 1) + sum(t of copy 2) gives both Jacobians (rows are independent). This is
    # cheaper than two backward passes over one copy (the simulator's cost is per step, not per row).
    B = knots.shape[0]
    v_om = knots.clone().requires_grad_(True)
    v_t = knots.clone().requires_grad_(True)
    r = simulate(model, params, Knots(torch.cat([v_om, v_t]), knot_dt), dt=dt, t_end=t_end, throw=False)
    ok = r.launched[:B] & r.launched[B:]
    zero = torch.zeros((), dtype=knots.dtype)
    total = torch.where(ok, r.omega_launch[:B], zero).sum() + torch.where(ok, r.t_launch[B:], zero).sum()
    grads = [None, None]
    if total.requires_grad:
        grads = list(torch.autograd.grad(total, [v_om, v_t], allow_unused=True))
    jac = [torch.zeros_like(knots) if g is None else torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
           for g in grads]
    d = lambda x: x[:B].detach()  # noqa: E731
    return Evaluation(d(r.omega_launch), d(r.t_launch), d(r.theta_launch), ok, d(r.peak_tension),
                      d(r.min_tension), jac[0], jac[1])


# ----------------------------------------------------------------------------- seed library
@dataclass
class Library:
    """Step-profile library and its simulated outcomes.

    Attributes
    ----------
    knots : numpy.ndarray, shape ``(M, K)``
        Knot values [N].
    omega, t, theta : numpy.ndarray, shape ``(M,)``
        Launch rate [rad/s], time [s], angle [rad] (NaN where not launched).
    launched : numpy.ndarray of bool, shape ``(M,)``
    spec : numpy.ndarray, shape ``(M, 4)``
        ``(t_switch [s], dip [N], final [N], ramp [s])`` of each profile.
    wall_time_s : float
        Time spent simulating it [s].
    """

    knots: np.ndarray
    omega: np.ndarray
    t: np.ndarray
    theta: np.ndarray
    launched: np.ndarray
    spec: np.ndarray
    wall_time_s: float


def step_library(lo: float, hi: float, release_level: float, knot_dt: float, n_knots: int, *,
                 n_switch: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]:
    """Knot vectors of the step-profile family used for initial guesses.

    Each profile is sampled at the knot times from the continuous function: ``hi`` until the
    switch time ``t_s``; a linear drop over one knot interval to the dip level ``a``; then a
    linear ramp over ``tau`` to the final level ``L``, held. Switch times run over
    ``[0, horizon]`` in half-knot steps (``n_switch`` values), so that release times cover the
    horizon continuously; ``a`` runs from just below the release level to ``lo``, ``L`` from
    ``hi`` to ``lo``, ``tau`` over 1, 4 and 8 knot intervals.

    Parameters
    ----------
    lo, hi
        Knot bounds [N].
    release_level
        Command level below which the held leg releases [N] (clipped into ``[lo, hi]``).
    knot_dt
        Knot interval [s].
    n_knots
        ``K``.
    n_switch
        Number of switch times (default ``2 (K - 1) + 1``).

    Returns
    -------
    knots : numpy.ndarray, shape ``(M, K)``
    spec : numpy.ndarray, shape ``(M, 4)``
        ``(t_switch [s], dip [N], final [N], ramp [s])``.
    """
    horizon = (n_knots - 1) * knot_dt
    if n_switch is None:
        n_switch = 2 * (n_knots - 1) + 1
    rel = min(max(release_level, lo), hi)
    span = hi - lo
    dips = sorted({rel - 0.02 * span, rel - 0.15 * span, 0.5 * (rel + lo), lo}, reverse=True)
    dips = [min(max(a, lo), hi) for a in dips]
    finals = list(np.linspace(hi, lo, 5))
    ramps = [knot_dt, 4 * knot_dt, 8 * knot_dt]
    tk = np.arange(n_knots) * knot_dt
    rows, spec = [], []
    # from -knot_dt: the first knot already at the dip (release at t = 0)
    for ts in np.concatenate([[-knot_dt], np.linspace(0.0, horizon, max(n_switch, 1))]):
        t1 = ts + knot_dt
        for a in dips:
            for L in finals:
                for tau in ramps:
                    g = np.where(tk <= ts, hi,
                                 np.where(tk <= t1, hi + (a - hi) * (tk - ts) / knot_dt,
                                          a + (L - a) * np.clip((tk - t1) / tau, 0.0, 1.0)))
                    rows.append(g)
                    spec.append((ts, a, L, tau))
    return np.clip(np.array(rows), lo, hi), np.array(spec)


_LIBRARY_CACHE: dict[Any, Library] = {}


def _library_key(model, params, knot_dt, n_knots, dt, t_end):
    # a model with learned parts (learned.residual.network.HybridRotorModel) shares the physics model's name:
    # its ``fingerprint()`` (a digest of its weights) keeps the two libraries apart
    fp = model.fingerprint() if callable(getattr(model, "fingerprint", None)) else None
    return (model.name, fp, repr(params.to_dict()), getattr(model, "limit_force", None), knot_dt, n_knots, dt, t_end)


def build_library(model: AbstractHybridModel, params: CatapultParams, knot_dt: float, n_knots: int, *,
                  dt: float = DEFAULT_DT, t_end: float = DEFAULT_T_END, cache: bool = True) -> Library:
    """Simulate :func:`step_library` in one batched call (cached per model, parameters and grid)."""
    key = _library_key(model, params, knot_dt, n_knots, dt, t_end)
    if cache and key in _LIBRARY_CACHE:
        return _LIBRARY_CACHE[key]
    lo, hi = knot_bounds(model, params)
    x_rest = model.initial_state(params.as_tensors(), 1, torch.float64, None)
    level = float(torch.as_tensor(model.release_level(x_rest, params.as_tensors())).reshape(-1)[0])
    knots, spec = step_library(lo, hi, level, knot_dt, n_knots)
    t0 = time.perf_counter()
    ev = evaluate_knots(model, params, torch.as_tensor(knots), knot_dt, dt=dt, t_end=t_end)
    lib = Library(knots=knots, omega=ev.omega.numpy(), t=ev.t.numpy(), theta=ev.theta.numpy(),
                  launched=ev.launched.numpy(), spec=spec, wall_time_s=time.perf_counter() - t0)
    if cache:
        _LIBRARY_CACHE[key] = lib
    return lib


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
        return self.launched & (np.nan_to_num(self.theta_launch, nan=-np.inf) >= self.theta_k - FULL_STROKE_EPS)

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
        """Library rows for targets ``idx``: the nearest admissible outcomes, greedily diverse.

        Returns an ``(len(idx), count)`` int array of library indices (``-1`` where too few);
        the first ``skip`` picks of each target are left out (already tried).
        """
        idx = np.asarray(idx)
        M = lib.launched.size
        ok = self.admissible(np.broadcast_to(lib.launched, (len(idx), M)), np.broadcast_to(lib.theta, (len(idx), M)), idx)
        cand = np.nonzero(ok.any(axis=0))[0]
        out = np.full((len(idx), count), -1, dtype=int)
        if cand.size == 0 or count == 0:
            return out
        tg = self.targets[idx]
        d_om = (lib.omega[cand][None, :] - tg[:, :1]) / self._s_om[idx, None]
        d_t = (lib.t[cand][None, :] - tg[:, 1:]) / self._s_t[idx, None]
        d = np.where(ok[:, cand], d_om**2 + d_t**2, np.inf)
        top = min(cand.size, 64 + 8 * (count + skip))
        order = np.argsort(d, axis=1)[:, :top]
        for r in range(len(idx)):
            chosen: list[int] = []
            for c in order[r]:
                j = cand[c]
                if not np.isfinite(d[r, c]):
                    break
                if all((lib.omega[j] - lib.omega[k]) ** 2 + ((lib.t[j] - lib.t[k]) / T_SCALE) ** 2 > sep**2
                       for k in chosen):
                    chosen.append(j)
                if len(chosen) >= skip + count:
                    break
            picks = chosen[skip:skip + count]
            out[r, :len(picks)] = picks
        return out

    # ------------------------------------------------------------------ the solver
    def iterate(self, x0: np.ndarray, tgt_idx: np.ndarray, progress: bool = False,
                desc: str = "shooting", fallback=None) -> dict[str, Any]:
        """Batched box-constrained Levenberg-Marquardt from the starts ``x0``.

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
        lo, hi = self.lo, self.hi
        inner_om = self.inner_tol * self.omega_tol
        inner_t = self.inner_tol * self.t_tol

        def residuals(ev: Evaluation, rows: torch.Tensor):
            r_om = (ev.omega - tg[rows, 0]) / s_om[rows]
            r_t = (ev.t - tg[rows, 1]) / s_t[rows]
            return r_om, r_t

        def full_eval(x: torch.Tensor, rows: torch.Tensor, jacobian: bool = True):
            ev = self.evaluate(x, jacobian=jacobian)
            r_om, r_t = residuals(ev, rows)
            rs = x @ S.T
            cost = 0.5 * (r_om**2 + r_t**2 + (rs**2).sum(1))
            adm = torch.as_tensor(self.admissible(ev.launched.numpy(), ev.theta.numpy(), tgt_idx[rows.numpy()]))
            cost = torch.where(adm & torch.isfinite(cost), cost, torch.full_like(cost, math.inf))
            J = None
            if jacobian:
                J = torch.stack([ev.J_omega / s_om[rows, None], ev.J_t / s_t[rows, None]], dim=1)  # (R, 2, K)
            return ev, torch.stack([r_om, r_t], 1), J, cost

        x = torch.as_tensor(x0, dtype=torch.float64).clamp(lo, hi)
        all_rows = torch.arange(R)
        ev, res, J, cost = full_eval(x, all_rows)
        n_sim, n_jac_calls = 2 * R, 1
        om, tl, th = ev.omega.clone(), ev.t.clone(), ev.theta.clone()
        launched = ev.launched.clone()
        pk, mn = ev.peak_tension.clone(), ev.min_tension.clone()
        H = J.transpose(1, 2) @ J + StS
        mu = 1e-3 * torch.diagonal(H, dim1=1, dim2=2).amax(1).clamp(min=1e-6)
        nu = torch.full((R,), 2.0, dtype=torch.float64)
        nit = torch.zeros(R, dtype=torch.long)
        stall = torch.zeros(R, dtype=torch.long)

        tgt_t = torch.as_tensor(tgt_idx)
        shared = bool(np.unique(tgt_idx).size < R)      # several starts of one target (restarts)

        def is_done():
            e_om, e_t = (om - tg[:, 0]).abs(), (tl - tg[:, 1]).abs()
            close = (e_om <= inner_om) & (e_t <= inner_t) & torch.isfinite(cost)
            if shared:
                # a start of a target reached the inner tolerance: its other starts stop too
                hit = torch.zeros(self.n_targets, dtype=torch.bool)
                hit[tgt_t[close]] = True
                close = close | hit[tgt_t]
            # within tolerance and no longer improving (e.g. a target on the boundary): stop early
            settled = (e_om <= self.omega_tol) & (e_t <= self.t_tol) & (stall >= 2)
            return close | settled | (mu > 1e10) | (stall >= 6) | ~torch.isfinite(cost)

        def in_tol():
            return ((om - tg[:, 0]).abs() <= self.omega_tol) & ((tl - tg[:, 1]).abs() <= self.t_tol) & torch.isfinite(cost)

        done = is_done()
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(self.max_iter), desc=desc, unit="it", file=sys.stderr, leave=False)
        exact = torch.ones(R, dtype=torch.bool)          # J[r] is the exact Jacobian at x[r] (else a secant update)
        # fallback: a start still outside the tolerance after `_PATIENCE` slow iterations (or one that stopped
        # there) is replaced, in this pass, by ``fallback(targets)`` (its abandoned state is returned too)
        replaced = torch.zeros(R, dtype=torch.bool)
        last_gain = torch.full((R,), math.inf, dtype=torch.float64)
        abandoned: list[dict] = []
        n_trial_calls = 0
        fac = torch.as_tensor(self._MU_FACTORS, dtype=torch.float64)
        T = int(fac.numel())
        def refresh(need: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
            """Exact Jacobians of the rows ``need``; hopeless starts swapped for their fallback (one call)."""
            nonlocal n_sim, n_jac_calls
            swap = torch.zeros(0, dtype=torch.long)
            if fallback is not None:
                slow = (nit >= self._PATIENCE) & (last_gain < 0.5)
                cand = (~replaced & ~in_tol() & (done | slow)).nonzero().squeeze(1)
                if cand.numel():
                    x_fb = fallback(tgt_idx[cand.numpy()])          # (n, K), NaN rows: no fallback
                    has = torch.as_tensor(np.all(np.isfinite(x_fb), axis=1))
                    swap = cand[has]
                    if swap.numel():
                        abandoned.append({"x": x[swap].clone(), "omega": om[swap].clone(), "t": tl[swap].clone(),
                                          "theta": th[swap].clone(), "launched": launched[swap].clone(),
                                          "cost": cost[swap].clone(), "nit": nit[swap].clone(), "peak": pk[swap].clone(),
                                          "min": mn[swap].clone(), "tgt": torch.as_tensor(tgt_idx[swap.numpy()])})
                        x[swap] = torch.as_tensor(x_fb[has.numpy()], dtype=torch.float64).clamp(lo, hi)
                        replaced[swap] = True
                        need = need[~torch.isin(need, swap)]
            if need.numel() or swap.numel():
                rows_j = torch.cat([need, swap])
                ev_j, res_j, J_new, cost_j = full_eval(x[rows_j], rows_j)
                J[rows_j] = J_new
                exact[rows_j] = True
                n_sim += 2 * int(rows_j.numel())
                n_jac_calls += 1
                if swap.numel():
                    q = slice(need.numel(), None)
                    res[swap], cost[swap] = res_j[q], cost_j[q]
                    om[swap], tl[swap], th[swap], launched[swap] = ev_j.omega[q], ev_j.t[q], ev_j.theta[q], ev_j.launched[q]
                    pk[swap], mn[swap] = ev_j.peak_tension[q], ev_j.min_tension[q]
                    Hs = J_new[q].transpose(1, 2) @ J_new[q] + StS
                    mu[swap] = 1e-3 * torch.diagonal(Hs, dim1=1, dim2=2).amax(1).clamp(min=1e-6)
                    nu[swap], nit[swap], stall[swap] = 2.0, 0, 0
                    last_gain[swap] = math.inf
                    done = is_done()
            return done

        if fallback is not None:
            done = refresh(torch.zeros(0, dtype=torch.long), done)
        for _ in range(int(self.max_iter)):
            act = (~done).nonzero().squeeze(1)
            if act.numel() == 0:
                break
            A_ = act.numel()
            xa, Ja, ra = x[act], J[act], res[act]
            g = (Ja.transpose(1, 2) @ ra.unsqueeze(2)).squeeze(2) + xa @ StS    # J^T r + S^T S u
            Ha = Ja.transpose(1, 2) @ Ja + StS
            at_lo = (xa <= lo + 1e-12) & (g > 0)
            at_hi = (xa >= hi - 1e-12) & (g < 0)
            free = ~(at_lo | at_hi)
            ff = free.unsqueeze(2) & free.unsqueeze(1)
            eye = torch.eye(K, dtype=torch.float64)
            mu_c = mu[act, None] * fac[None, :]                                  # (A, T) damping of each trial
            Hf = torch.where(ff, Ha, torch.zeros_like(Ha)).unsqueeze(1)          # (A, 1, K, K)
            diag = torch.where(free.unsqueeze(1), mu_c.unsqueeze(2), torch.ones(A_, T, K, dtype=torch.float64))
            b = torch.where(free, -g, torch.zeros_like(g))
            # the (A, T, K, K) systems in chunks of rows: a 10,000-target grid would need ~0.8 GB at once
            delta = torch.empty(A_, T, K, dtype=torch.float64)
            for c0 in range(0, A_, self._SOLVE_ROWS):
                c = slice(c0, min(A_, c0 + self._SOLVE_ROWS))
                Am = Hf[c] + eye * diag[c].unsqueeze(3)
                delta[c] = torch.linalg.solve(Am, b[c, None, :, None].expand(Am.shape[0], T, K, 1)).squeeze(3)
            xn = (xa.unsqueeze(1) + delta).clamp(lo, hi)
            step = xn - xa.unsqueeze(1)
            pred = -((g.unsqueeze(1) * step).sum(2)
                     + 0.5 * (step.unsqueeze(2) @ Ha.unsqueeze(1) @ step.unsqueeze(3)).squeeze(3).squeeze(2))
            # all trial points of all active rows in ONE simulation without gradients (the simulator's cost is
            # per time step, nearly not per row); the Jacobian only where iterating goes on
            rows_t = act.repeat_interleave(T)
            ev_n, res_n, _, cost_n = full_eval(xn.reshape(A_ * T, K), rows_t, jacobian=False)
            n_sim += A_ * T
            n_trial_calls += 1
            cost_n = cost_n.reshape(A_, T)
            c_old = cost[act]
            ok_t = torch.isfinite(cost_n) & (cost_n < c_old[:, None])
            pick = torch.where(ok_t, cost_n, torch.full_like(cost_n, math.inf)).argmin(1)   # the best accepted trial
            accept = ok_t.any(1)
            ar = torch.arange(A_)
            flat = ar * T + pick
            cost_p = cost_n[ar, pick]
            rho = (c_old - cost_p) / pred[ar, pick].clamp(min=1e-300)
            # Nielsen's damping update from the chosen trial; a rejection raises mu beyond the largest trial's
            mu_acc = mu_c[ar, pick] * torch.clamp(1.0 - (2.0 * rho - 1.0) ** 3, min=1.0 / 3.0)
            mu_rej = mu_c[:, -1] * nu[act]
            # a rejection with a secant Jacobian first refreshes the Jacobian (mu kept)
            stale = ~accept & ~exact[act]
            mu[act] = torch.where(accept, mu_acc, torch.where(stale, mu[act], mu_rej))
            nu[act] = torch.where(accept | stale, torch.full_like(nu[act], 2.0), 2.0 * nu[act])
            rel_gain = (c_old - cost_p) / c_old.clamp(min=1e-300)
            last_gain[act] = torch.where(accept, rel_gain, torch.where(stale, last_gain[act], torch.zeros_like(rel_gain)))
            stall[act] = torch.where(accept & (rel_gain > self.stall_tol), torch.zeros_like(stall[act]),
                                     torch.where(stale, stall[act], stall[act] + 1))
            nit[act] += 1
            sel = act[accept]
            if sel.numel():
                a = flat[accept]
                s_acc = step.reshape(A_ * T, K)[a]
                y_acc = res_n[a] - ra[accept]
                x[sel] = xn.reshape(A_ * T, K)[a]
                res[sel], cost[sel] = res_n[a], cost_n.reshape(-1)[a]
                om[sel], tl[sel], th[sel], launched[sel] = ev_n.omega[a], ev_n.t[a], ev_n.theta[a], ev_n.launched[a]
                pk[sel], mn[sel] = ev_n.peak_tension[a], ev_n.min_tension[a]
                # Broyden's (rank-one, least-change) secant update of the accepted rows' Jacobians
                Js = J[sel]
                corr = (y_acc - (Js @ s_acc.unsqueeze(2)).squeeze(2)) / (s_acc * s_acc).sum(1, keepdim=True).clamp(min=1e-300)
                J[sel] = Js + corr.unsqueeze(2) * s_acc.unsqueeze(1)
                exact[sel] = False
            done = is_done()
            # exact Jacobians where iterating goes on and the linear model was poor (or a secant step failed)
            good = torch.zeros(R, dtype=torch.bool)
            good[act] = accept & (rho >= self._SECANT_RHO) & self.secant
            need = act[(~done[act]) & ((accept & ~good[act]) | stale)]
            done = refresh(need, done)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(active=int((~done).sum()))
        if bar is not None:
            bar.close()
        out = {"x": x, "omega": om, "t": tl, "theta": th, "launched": launched, "cost": cost, "nit": nit,
               "peak": pk, "min": mn, "tgt": torch.as_tensor(tgt_idx)}
        for ab in abandoned:
            out = {k: torch.cat([v, ab[k]]) for k, v in out.items()}
        out = {k: v.numpy() for k, v in out.items()}
        return {**out, "n_sim": n_sim, "replaced_targets": tgt_idx[replaced.numpy()],
                "n_jacobian_calls": n_jac_calls, "n_trial_calls": n_trial_calls}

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
        was_cached = _library_key(self.model, self.params, self.knot_dt, K, self.dt, self.t_end) in _LIBRARY_CACHE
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
        N = self.n_targets
        ok = self._converged(np.arange(N), best["omega"], best["t"], np.isfinite(best["score"]))
        src = np.nonzero(ok)[0]
        if src.size == 0 or fail.size == 0:
            return [], []
        tg = self.targets
        d = ((tg[fail, None, 0] - tg[None, src, 0]) / OMEGA_SCALE) ** 2 + \
            ((tg[fail, None, 1] - tg[None, src, 1]) / T_SCALE) ** 2
        order = np.argsort(d, axis=1)[:, :count]
        xs, ids = [], []
        for c in range(order.shape[1]):
            s = src[order[:, c]]
            shift = tg[fail, 1] - tg[s, 1]
            xs.append(np.clip(time_shift(best["x"][s], shift, self.knot_dt, fill=self.hi), self.lo, self.hi))
            ids.append(fail)
        return xs, ids


def solve_shooting(model: AbstractHybridModel, params: CatapultParams, targets, *, progress: bool = False,
                   throw: bool = False, **kwargs) -> ShootingResult:
    """One-call form of ``ShootingProblem(model, params, targets, **kwargs).solve()``.

    Unknown keywords raise :class:`TypeError` (they are :class:`ShootingProblem`'s parameters).
    """
    return ShootingProblem(model, params, targets, **kwargs).solve(progress=progress, throw=throw)


# ----------------------------------------------------------------------------- figures
def representative_targets(result: ShootingResult, count: int = 3) -> list[int]:
    """Indices of ``count`` converged targets spanning the launch rates (lowest, middle, highest
    ``omega*``), each taken near the middle of the target launch times."""
    conv = np.nonzero(result.converged)[0]
    if conv.size == 0:
        return []
    tg = result.targets[conv]
    t_mid = np.median(np.unique(tg[:, 1]))
    oms = np.unique(tg[:, 0])
    picks: list[int] = []
    for q in np.linspace(0.0, 1.0, count):
        w = oms[int(round(q * (oms.size - 1)))]
        same = conv[tg[:, 0] == w]
        i = same[np.argmin(np.abs(result.targets[same, 1] - t_mid))]
        if i not in picks:
            picks.append(int(i))
    return picks


def targets_figure(result: ShootingResult, model: AbstractHybridModel, params: CatapultParams, *,
                   representative: Optional[Sequence[int]] = None, dt: float = DEFAULT_DT,
                   t_end: float = DEFAULT_T_END, title: Optional[str] = None):
    """``targets.png`` (the paper's Fig. 5): achieved against target launch rate (a) and time (b),
    and (c) commanded and delivered force, ``theta`` and ``theta_dot`` of representative targets.

    Parameters
    ----------
    result
        A target map (:class:`ShootingResult`).
    model, params
        What was solved (the representative knots are re-simulated densely).
    representative
        Target indices for panel (c) (default :func:`representative_targets`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from sysid.plotting.launch import command_curve

    fig = Figure(figsize=(13.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 3)
    ax_w, ax_t, ax_e = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[0, 2])
    ax_f, ax_th, ax_om = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1]), fig.add_subplot(gs[1, 2])
    c = result.converged
    tg = result.targets
    # (a) omega achieved vs target, coloured by target time
    for ax, k, scale, unit, name in ((ax_w, 0, 1.0, "rad/s", r"\omega_{launch}"), (ax_t, 1, 1e3, "ms", "t_{launch}")):
        ach = (result.omega if k == 0 else result.t_launch) * scale
        other = tg[:, 1 - k] * (1e3 if k == 0 else 1.0)
        sc = ax.scatter(tg[c, k] * scale, ach[c], c=other[c], s=14, cmap="viridis", label="converged")
        ax.scatter(tg[~c, k] * scale, ach[~c], c="none", edgecolors="C3", s=16, lw=0.8, marker="o",
                   label="not reached (closest point)")
        lim = [np.nanmin(tg[:, k]) * scale, np.nanmax(tg[:, k]) * scale]
        ax.plot(lim, lim, "k--", lw=0.8)
        cb = fig.colorbar(sc, ax=ax)
        cb.set_label("target launch time [ms]" if k == 0 else r"target $\omega$ [rad/s]")
        ax.set_xlabel(f"target ${name}$ [{unit}]")
        ax.set_ylabel(f"achieved ${name}$ [{unit}]")
        ax.legend(fontsize=7.5, loc="upper left")
        ax.grid(alpha=0.3)
    ax_w.set_title("(a) launch rate", fontsize=9)
    ax_t.set_title("(b) launch time", fontsize=9)
    # distance map over the target grid
    W, T = np.unique(tg[:, 0]), np.unique(tg[:, 1])
    if W.size * T.size == tg.shape[0] and W.size > 1 and T.size > 1:
        grid = np.full((W.size, T.size), np.nan)
        iw, it = np.searchsorted(W, tg[:, 0]), np.searchsorted(T, tg[:, 1])
        grid[iw, it] = result.distance
        from sysid.control.sweep import _edges

        mesh = ax_e.pcolormesh(_edges(T * 1e3), _edges(W), np.log10(np.maximum(grid, 1e-4)), cmap="magma_r",
                               shading="flat")
        cb = fig.colorbar(mesh, ax=ax_e)
        cb.set_label(r"log$_{10}$ distance to target (1 rad/s $\equiv$ 1 ms)")
        ax_e.contour(T * 1e3, W, result_conv_grid(result, W, T), levels=[0.5], colors="C0", linewidths=1.0)
        ax_e.set_xlabel("target launch time [ms]")
        ax_e.set_ylabel(r"target $\omega$ [rad/s]")
        ax_e.set_title("distance of the closest point found (blue: converged region)", fontsize=9)
    else:
        ax_e.hist(np.log10(np.maximum(result.distance, 1e-4)), bins=30, color="C0")
        ax_e.set_xlabel(r"log$_{10}$ distance to target")
        ax_e.set_ylabel("targets")
    # (c) representative profiles
    reps = list(representative) if representative is not None else representative_targets(result)
    if reps:
        knots = torch.as_tensor(result.knots[reps])
        prof = Knots(knots, result.knot_dt)
        with torch.no_grad():
            sim = simulate(model, params, prof, dt=dt, t_end=t_end, dense=True, throw=False)
        t_hi = float(np.nanmax(result.t_launch[reps])) * 1.1
        td = np.linspace(0.0, t_hi, 1500)
        for q, i in enumerate(reps):
            col = f"C{q}"
            tr = sim.trajectory.row(q)
            lab = (f"target ({tg[i, 0]:.1f} rad/s, {tg[i, 1] * 1e3:.0f} ms)")
            _, cmd = command_curve(model, params, prof, td, q)
            ax_f.plot(td * 1e3, cmd, color=col, lw=1.3, label=f"commanded, {lab}")
            moving = (tr["state"] != "pre") & (tr["state"] != "post")
            ax_f.plot(tr["t"][moving] * 1e3, tr["delivered"][moving], color=col, lw=1.0, ls="--")
            keep = tr["t"] <= t_hi
            ax_th.plot(tr["t"][keep] * 1e3, tr["theta"][keep], color=col, lw=1.3, label=lab)
            ax_om.plot(tr["t"][keep] * 1e3, tr["theta_dot"][keep], color=col, lw=1.3, label=lab)
            ax_om.plot([result.t_launch[i] * 1e3], [result.omega[i]], "o", color=col, ms=4)
        ax_f.plot([], [], "k--", lw=1.0, label="delivered (line tension), dashed")
        ax_f.axhline(0.0, color="0.4", lw=0.6)
        ax_f.set_ylabel("flexor force [N]")
        ax_f.legend(fontsize=6.5, loc="lower left")
        ax_th.axhline(float(params.extensor.theta_k), color="0.4", ls=":", lw=0.8)
        ax_th.set_ylabel(r"$\theta$ [rad]")
        ax_om.set_ylabel(r"$\dot\theta$ [rad/s]")
        ax_om.legend(fontsize=6.5, loc="upper left")
        for ax in (ax_f, ax_th, ax_om):
            ax.set_xlabel("t [ms] (command start at 0)")
            ax.grid(alpha=0.3)
        ax_f.set_title("(c) forces of three representative targets", fontsize=9)
        ax_th.set_title(r"(c) leg angle (dotted: $\theta_k$)", fontsize=9)
        ax_om.set_title("(c) leg rate (dots: launch)", fontsize=9)
    n_c = int(c.sum())
    fig.suptitle(title or (f"{model.name} model, direct single shooting: {n_c}/{c.size} targets within "
                           f"{result.tolerances[0]:g} rad/s and {result.tolerances[1] * 1e3:g} ms, "
                           f"{result.wall_time_s:.1f} s"), fontsize=10)
    return fig


def result_conv_grid(result: ShootingResult, W: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Converged flags of a full target grid as a ``(len(W), len(T))`` float array."""
    g = np.zeros((W.size, T.size))
    g[np.searchsorted(W, result.targets[:, 0]), np.searchsorted(T, result.targets[:, 1])] = result.converged
    return g
