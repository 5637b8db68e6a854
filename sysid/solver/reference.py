"""Independent scipy reference simulation of one launch (docs/physics.md).

:func:`simulate_reference` integrates ONE trajectory of the ``simple`` or ``rotor`` hybrid
model with :func:`scipy.integrate.solve_ivp` (adaptive, tight tolerances) and terminal event
functions, segment by segment through the hybrid states of docs/physics.md ("Hybrid states"). It
shares only geometry and the friction-law objects (``p.friction.law``) with the batched torch
simulator (:mod:`sysid.model.mechanics`, :mod:`sysid.model.friction`); the flows, guards, resets and the
release search are written here again, in plain floats, so that the two can check each
other (``tests/test_reference.py``).

Equations (docs/physics.md, "Equations of motion"):

* simple: ``I theta_ddot = tau_e(theta) - r(theta) max(f_fc(t), 0)`` (eqs. 1-4);
* rotor, taut line: the 3x3 system of eq. 6 (consistent form), solved numerically::

      [ I   0   r ] [theta_ddot]   [ tau_e                   ]
      [ 0   m  -1 ] [x_ddot    ] = [ -(f_fc + F_fric + c x_dot) ]
      [ r  -1   0 ] [T         ]   [ -r' theta_dot^2          ]

  with ``x = d(theta) - d(theta0)``, ``x_dot = r theta_dot`` (only ``theta, theta_dot`` are
  integrated while taut);
* rotor, slack line: ``I theta_ddot = tau_e``;
  ``m x_ddot = -f_fc - sigma F(|x_dot|) - c x_dot`` sliding in direction ``sigma = +-1``,
  ``x_ddot = 0`` stuck;
* launch: the first ``theta_ddot <= 0`` once ``theta_dot >= 1e-3`` rad/s, the spring's end
  ``theta = theta_k``, or a re-tension impact (gap ``x - (d(theta) - d(theta0)) = 0``
  while slack), with ``omega = theta_dot`` just before it.

Every guard is written as a function that fires when it rises through zero (``direction =
+1``); on entry to a mode, a guard that already holds (``> 0``) fires at once.

Trajectories (``t_eval``, :func:`reference_trajectory`): every segment keeps solve_ivp's dense
output, so ``theta(t), theta_dot(t)`` can be read at any sample times up to launch. The
conventions are those of the trial fit's simulated trajectory (:mod:`sysid.identify.trial_fit`): at rest at
``theta0`` before the release (and for ``t < 0``), and after the last simulated instant (the
launch, or ``t_end``) extrapolated at the rate there, ``theta_f + theta_dot_f (t - t_f)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from sysid.model import mechanics
from sysid._errors import InputError, SimulationError
from sysid.model.params import CatapultParams
from sysid.model.profiles import Constant, Knots, PolyDecay

__all__ = ["RefCommand", "simulate_reference", "reference_trajectory", "ARM_OMEGA"]

ARM_OMEGA = 1e-3     # rad/s: the theta_ddot <= 0 launch test is armed from this rate on
_BP_TOL = 1e-12      # s: breakpoints closer than this to the current time are skipped
_PUBLIC = {
    "simple": {"pre": "pre", "taut": "spring", "post": "post"},
    "rotor": {"pre": "pre", "taut": "spring_taut", "slack_fwd": "spring_slack",
              "slack_back": "spring_slack", "slack_stuck": "spring_slack", "post": "post"},
}


@dataclass(frozen=True)
class RefCommand:
    """A raw command ``fn(t)`` [N] (``t`` [s] from the command start) and its kinks.

    Attributes
    ----------
    fn
        Plain-float callable ``t -> f_fc`` (unclipped). Assumed smooth and monotone between
        consecutive breakpoints (true of polynomial decays, knots and constants).
    breakpoints
        Times [s] where ``fn`` or its derivatives jump (knot times, ``t_d``).
    """

    fn: Callable[[float], float]
    breakpoints: tuple[float, ...] = ()

    @classmethod
    def from_profile(cls, profile: Any, row: int = 0) -> "RefCommand":
        """Row ``row`` of a :class:`~sysid.model.profiles.PolyDecay`, :class:`~sysid.model.profiles.Knots`
        or :class:`~sysid.model.profiles.Constant`, re-implemented in floats (eq. 7; knots linearly
        interpolated, held at both ends)."""
        if isinstance(profile, PolyDecay):
            f0, t_d, n = (float(v[row]) for v in (profile.f0, profile.t_d, profile.n))

            def poly(t: float) -> float:
                if t <= 0.0:
                    return f0
                return f0 * (1.0 - (t / t_d) ** n) if t < t_d else 0.0

            return cls(poly, (t_d,))
        if isinstance(profile, Knots):
            vals = profile.values[row].detach().cpu().numpy().astype(float)
            times = np.arange(vals.size) * profile.knot_dt
            return cls(lambda t: float(np.interp(t, times, vals)), tuple(float(s) for s in times[1:]))
        if isinstance(profile, Constant):
            f = float(profile.f[row])
            return cls(lambda t: f, ())
        raise InputError(f"RefCommand.from_profile: unsupported profile type {type(profile).__name__}")


def _guard(fn: Callable) -> Callable:
    """Mark ``fn(t, y)`` as a terminal event firing upward through zero."""
    fn.terminal, fn.direction = True, 1.0
    return fn


class _Model:
    """Flows, guards and resets of one model for one parameter set and command (floats)."""

    def __init__(self, name: str, p: CatapultParams, command: RefCommand, t_end: float):
        if name not in _PUBLIC:
            raise InputError(f"simulate_reference: unknown model '{name}' (expected simple or rotor)")
        self.name, self.p, self.cmd = name, p, command
        self.law = p.friction.law
        self.I, self.m, self.c = float(p.inertia), float(p.actuator.mass), float(p.actuator.damping)
        self.static = float(self.law.static(p))
        self.th0, self.thk = float(p.leg.theta0), float(p.extensor.theta_k)
        self.d0 = float(mechanics.flexor_geometry(self.th0, p).length)
        f_bal = float(mechanics.balance_force(p))
        if name == "simple":
            self.lo, self.hi, self.level = 0.0, math.inf, f_bal
        else:
            f_max = float(p.actuator.f_max)
            self.lo, self.hi, self.level = -f_max, f_max, f_bal - self.static
        self.breakpoints = self._with_clip_breakpoints(t_end)
        self._key, self._val = None, None

    # ---------------------------------------------------------------- command
    def u(self, t: float) -> float:
        """Clipped command ``f_fc(t)`` [N]."""
        return min(max(float(self.cmd.fn(t)), self.lo), self.hi)

    def _with_clip_breakpoints(self, t_end: float) -> list[float]:
        """The command's breakpoints plus the instants where it crosses a clipping bound."""
        raw = sorted({b for b in self.cmd.breakpoints if 0.0 < b < t_end})
        edges, out = [0.0] + raw + [t_end], list(raw)
        for bound in (self.lo, self.hi):
            if not math.isfinite(bound):
                continue
            h = lambda t: float(self.cmd.fn(t)) - bound  # noqa: E731
            for a, b in zip(edges[:-1], edges[1:]):
                if h(a) * h(b) < 0:
                    out.append(brentq(h, a, b, xtol=1e-15))
        return sorted(out)

    def release_time(self, t_from: float, t_end: float) -> float | None:
        """First ``t >= t_from`` with ``f_fc(t) < level`` (``pre`` leaves), ``None`` if never.

        The level is ``F_bal`` (simple) or ``F_bal - static`` (rotor: the rotor breaks free).
        """
        g = lambda t: self.u(t) - self.level  # noqa: E731
        if g(t_from) < 0:
            return t_from
        edges = [t_from] + [b for b in self.breakpoints if b > t_from] + [t_end]
        for a, b in zip(edges[:-1], edges[1:]):
            if g(b) < 0:      # monotone piece: one crossing in (a, b]
                return brentq(g, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        return None

    # ---------------------------------------------------------------- flows
    def taut(self, t: float, th: float, om: float) -> tuple[float, float]:
        """``(theta_ddot, T)`` of the spring-driven, line-taut mode (one-slot cache).

        Simple: ``theta_ddot = (tau_e - r f_f) / I``, ``T = f_f``. Rotor: eq. 6 solved with
        :func:`numpy.linalg.solve`; the taut rotor slides toward the lump (``x_dot = r theta_dot
        >= 0``, friction ``+F(x_dot)``).
        """
        key = (t, th, om)
        if key == self._key:
            return self._val
        p, u = self.p, self.u(t)
        tau = float(mechanics.extensor_torque(th, p, engaged=True))
        geo = mechanics.flexor_geometry(th, p)
        r, r1 = float(geo.d1), float(geo.d2)
        if self.name == "simple":
            val = ((tau - r * u) / self.I, u)
        else:
            xd = r * om
            q = u + float(self.law.kinetic(xd, p)) + self.c * xd
            a = np.array([[self.I, 0.0, r], [0.0, self.m, -1.0], [r, -1.0, 0.0]])
            b = np.array([tau, -q, -r1 * om * om])
            th_dd, _x_dd, tension = np.linalg.solve(a, b)
            val = (float(th_dd), float(tension))
        self._key, self._val = key, val
        return val

    def flow(self, mode: str) -> Callable:
        """Vector field of ``mode``: ``(theta, theta_dot)`` taut, ``(theta, theta_dot, x, x_dot)`` slack."""
        if mode == "taut":
            return lambda t, y: (y[1], self.taut(t, y[0], y[1])[0])
        sigma = {"slack_fwd": 1.0, "slack_back": -1.0, "slack_stuck": 0.0}[mode]
        p = self.p

        def slack(t, y):
            th, om, _x, v = y
            acc = float(mechanics.extensor_torque(th, p, engaged=True)) / self.I
            if sigma == 0.0:
                return (om, acc, 0.0, 0.0)
            f_rotor = -self.u(t) - sigma * float(self.law.kinetic(v, p)) - self.c * v
            return (om, acc, v, f_rotor / self.m)

        return slack

    def on_line(self, th: float, om: float) -> tuple[float, float]:
        """Rotor ``(x, x_dot)`` of a taut line: ``(d(theta) - d(theta0), r(theta) theta_dot)``."""
        geo = mechanics.flexor_geometry(th, self.p)
        return float(geo.length) - self.d0, float(geo.d1) * om

    def gap(self, th: float, x: float) -> float:
        """Slack of the line ``x - (d(theta) - d(theta0))`` [m]."""
        return x - (float(mechanics.flexor_geometry(th, self.p).length) - self.d0)

    # ---------------------------------------------------------------- guards and resets
    def guards(self, mode: str, armed: bool) -> list[tuple[str, Callable]]:
        """Named guards of ``mode`` (each fires rising through zero)."""
        g = [("spring_end", lambda t, y: y[0] - self.thk)]
        if mode == "taut":
            if armed:
                g.append(("decelerating", lambda t, y: -self.taut(t, y[0], y[1])[0]))
            else:
                g.append(("arm", lambda t, y: y[1] - ARM_OMEGA))
            if self.name == "simple":
                # fires when the leg, moving back, passes strictly below the stop: at a soft
                # release theta_ddot = (tau_e - r F_bal) / I is 0 to round-off, and theta == theta0
                # (or theta_dot ~ -1e-19) must not count as a return
                g.append(("back_at_stop", lambda t, y: self.th0 - y[0] if (y[1] < 0 and y[0] < self.th0) else -1.0))
            else:
                g.append(("slack", lambda t, y: -self.taut(t, y[0], y[1])[1]))
                if not armed:
                    g.append(("reversal", lambda t, y: -y[1]))
            return g
        g.append(("retension", lambda t, y: -self.gap(y[0], y[2])))
        if mode == "slack_fwd":
            g.append(("rotor_stop", lambda t, y: -y[3]))
        elif mode == "slack_back":
            g.append(("rotor_stop", lambda t, y: y[3]))
        else:
            g.append(("unstick_fwd", lambda t, y: -self.u(t) - self.static))
            g.append(("unstick_back", lambda t, y: self.u(t) - self.static))
        return g

    def _stopped(self, t: float) -> str:
        """Sub-mode of a rotor at rest: stuck while ``|f_fc| <= static``, else sliding along ``-f_fc``."""
        u = self.u(t)
        return "slack_stuck" if abs(u) <= self.static else ("slack_fwd" if u < 0 else "slack_back")

    def jump(self, name: str, t: float, y: np.ndarray, mode: str):
        """Reset for guard ``name``: ``(new_mode, new_y, armed, via_public_name)``."""
        y = y.copy()
        if name == "arm":
            return mode, y, True, None
        if name == "spring_end":
            via = "free" if (mode != "taut" or self.name == "simple") else "nospring_taut"
            return "post", y, False, via
        if name in ("decelerating", "retension"):   # retension: omega = theta_dot before the impact
            return "post", y, False, None
        if name == "back_at_stop":
            return "pre", np.array([self.th0, 0.0, 0.0, 0.0]), False, None
        if name == "reversal":
            raise SimulationError(f"simulate_reference: the taut rotor reverses at t={t:.6g} s "
                                  "(backward sliding of a taut line is not in docs/physics.md)")
        if name == "slack":
            y[2], y[3] = self.on_line(y[0], y[1])
            # the taut flow has the rotor sliding toward the lump (friction +F, also at the
            # release instant, x_dot = 0, when it has just broken free): it keeps sliding so.
            # (Sticking there would be inconsistent: a stuck rotor holds the line taut, and
            # the taut line's tension exceeds what static friction can hold.)
            return ("slack_fwd" if y[3] >= 0 else "slack_back"), y, False, None
        if name == "rotor_stop":
            y[3] = 0.0
            return self._stopped(t), y, False, None
        y[3] = 0.0                                      # unstick_fwd / unstick_back
        return ("slack_fwd" if name == "unstick_fwd" else "slack_back"), y, False, None


def simulate_reference(model_name: str, params: CatapultParams, command: RefCommand, *,
                       t_end: float = 0.5, rtol: float = 1e-10, atol: float = 1e-12,
                       method: str = "RK45", max_events: int = 64, t_eval: Any = None,
                       dense: bool = False) -> dict:
    """Simulate one launch of the ``simple`` or ``rotor`` model with scipy (the reference).

    Parameters
    ----------
    model_name
        ``"simple"`` (eqs. 1-4, command clipped to ``>= 0``) or ``"rotor"`` (eqs. 5-6,
        command clipped to ``[-f_max, f_max]``).
    params
        Float parameter set (:func:`sysid.model.params.load_params`).
    command
        Raw command and its breakpoints (:class:`RefCommand`).
    t_end
        Horizon [s]; no launch before it gives ``launched = False``.
    rtol, atol, method
        Passed to :func:`scipy.integrate.solve_ivp`; each piece between breakpoints (and
        events) is a separate call, so that command kinks never sit inside a step.
    max_events
        Limit on hybrid transitions (arming does not count).
    t_eval
        Optional sample times [s] from the command start, shape ``(M,)``, finite and
        non-decreasing (any range: before the release the leg is at rest, after the launch or
        ``t_end`` it is extrapolated at the final rate, module notes). Every segment then keeps
        solve_ivp's dense output.
    dense
        Keep every segment's dense output and return it as ``out["sample"]``, a function
        ``t_eval -> (theta, theta_dot)`` with the conventions of ``t_eval`` (to sample one
        simulation at many shifted time sets, as the trial fit's offsets do).

    Returns
    -------
    dict
        ``launched``, ``t_launch_s``, ``omega_launch_rad_s``, ``theta_launch_rad`` (``None``
        unless launched), ``t_release_s``, ``modes`` (``[[public_state, t_enter_s], ...]``), ``transitions``
        (``[[guard, internal_mode, t_s], ...]``, arming included), ``t_final_s`` and
        ``state_final`` (``[theta, theta_dot, x, x_dot]`` there: at launch, pre-impact),
        ``peak_tension_N`` (line tension max over the moving phase, sampled on the accepted
        steps and events), ``n_rhs`` (vector-field evaluations) and ``n_steps``. With
        ``t_eval``: also ``t_eval_s``, ``theta_rad`` and ``theta_dot_rad_s``, arrays ``(M,)``;
        with ``dense``: ``sample``.

    Raises
    ------
    InputError
        ``t_eval`` not a 1-D array of finite, non-decreasing times.
    SimulationError
        Solver failure, non-finite state, more than ``max_events`` transitions, or a taut
        rotor that reverses (not covered by docs/physics.md).
    """
    mdl = _Model(model_name, params, command, t_end)
    public = _PUBLIC[model_name]
    t_q = None if t_eval is None else _check_t_eval(t_eval)
    keep = t_q is not None or bool(dense)
    pieces: list[tuple[float, Any]] = []   # (t_start, OdeSolution or None = at rest), in time order
    t, y, mode, armed = 0.0, np.array([mdl.th0, 0.0, 0.0, 0.0]), "pre", False
    modes: list[list[Any]] = [["pre", 0.0]]
    transitions: list[list[Any]] = []  # [guard, internal mode entered, t] of every transition
    out = dict(launched=False, t_launch_s=None, omega_launch_rad_s=None, theta_launch_rad=None,
               t_release_s=None)
    peak, n_rhs, n_steps, n_events = -math.inf, 0, 0, 0

    def enter(name: str, when: float) -> None:
        if modes[-1][0] != name:
            modes.append([name, when])

    def tension(mode_: str, tt: float, yy: np.ndarray) -> float:
        return mdl.taut(tt, yy[0], yy[1])[1] if mode_ == "taut" else 0.0

    def fire(name: str, tt: float, yy: np.ndarray, mode_: str):
        nonlocal n_events
        new, yy, arm, via = mdl.jump(name, tt, yy, mode_)
        transitions.append([name, new, tt])
        if name != "arm":
            n_events += 1
            if n_events > max_events:
                raise SimulationError(f"simulate_reference: more than {max_events} hybrid transitions (chattering?)")
        if via is not None:
            enter(via, tt)
        enter(public[new], tt)
        if new == "post":
            out.update(launched=True, t_launch_s=tt, omega_launch_rad_s=float(yy[1]), theta_launch_rad=float(yy[0]))
        return new, yy, arm

    def entry_checks(tt, yy, mode_, arm):
        for _ in range(8):  # guards that already hold on entry fire at once
            if mode_ in ("pre", "post"):
                break
            n = 2 if mode_ == "taut" else 4
            held = [nm for nm, g in mdl.guards(mode_, arm) if g(tt, yy[:n]) > 0]
            if not held:
                break
            mode_, yy, arm = fire(held[0], tt, yy, mode_)
        return yy, mode_, arm

    while mode != "post" and t < t_end:
        if mode == "pre":
            t_rel = mdl.release_time(t, t_end)
            if t_rel is None or t_rel > t_end:
                break
            pieces.append((t, None))
            t, mode, armed = t_rel, "taut", False
            if out["t_release_s"] is None:
                out["t_release_s"] = t
            enter(public[mode], t)
            peak = max(peak, tension(mode, t, y))
            y, mode, armed = entry_checks(t, y, mode, armed)
            continue
        t_b = next((b for b in mdl.breakpoints if b > t + _BP_TOL), t_end)
        t_b = min(t_b, t_end)
        n = 2 if mode == "taut" else 4
        guards = mdl.guards(mode, armed)
        events = [_guard(g) for _, g in guards]
        # y[:n].copy(): solve_ivp keeps its y0 (a view otherwise) inside the first step's dense output
        sol = solve_ivp(mdl.flow(mode), (t, t_b), y[:n].copy(), method=method, rtol=rtol, atol=atol, events=events,
                        dense_output=(mode == "taut" or keep))
        if keep:
            pieces.append((t, sol.sol))
        n_rhs += sol.nfev
        n_steps += sol.t.size - 1
        if sol.status < 0:
            raise SimulationError(f"simulate_reference: solve_ivp failed at t={t:.6g} s: {sol.message}")
        if not np.all(np.isfinite(sol.y)):
            raise SimulationError(f"simulate_reference: non-finite state after t={t:.6g} s")
        if mode == "taut" and sol.sol is not None:  # tension at the steps and 3 points inside each
            frac = np.arange(4) / 4.0
            ts = np.append((sol.t[:-1, None] + frac * np.diff(sol.t)[:, None]).ravel(), sol.t[-1])
            for tt, yy in zip(ts, sol.sol(ts).T):
                peak = max(peak, tension(mode, tt, yy))
        t = float(sol.t[-1])
        y[:n] = sol.y[:, -1]
        if mode == "taut" and model_name == "rotor":  # rotor on the line: x = d - d0, x_dot = r theta_dot
            y[2], y[3] = mdl.on_line(y[0], y[1])
        if sol.status == 1:  # a terminal guard fired: the first (in guard order) that hit at t
            name = next(nm for (nm, _), te in zip(guards, sol.t_events) if te.size and te[-1] == t)
            mode, y, armed = fire(name, t, y, mode)
            y, mode, armed = entry_checks(t, y, mode, armed)
    out.update(t_final_s=t, state_final=[float(v) for v in y], modes=modes, transitions=transitions,
               peak_tension_N=(peak if math.isfinite(peak) else None), n_rhs=int(n_rhs), n_steps=int(n_steps))
    if keep:
        t_f, y_f, th0 = t, y.copy(), mdl.th0

        def sample(t_eval_: Any) -> tuple[np.ndarray, np.ndarray]:
            return _sample(pieces, t_f, y_f, th0, _check_t_eval(t_eval_))

        if dense:
            out["sample"] = sample
        if t_q is not None:
            th_q, om_q = _sample(pieces, t_f, y_f, th0, t_q)
            out.update(t_eval_s=t_q, theta_rad=th_q, theta_dot_rad_s=om_q)
    return out


def _check_t_eval(t_eval: Any) -> np.ndarray:
    """``t_eval`` as a float array ``(M,)``; :class:`InputError` unless 1-D, finite and non-decreasing."""
    try:
        t_q = np.asarray(t_eval, dtype=float)
    except (TypeError, ValueError):
        raise InputError("simulate_reference: t_eval must be an array of times [s]") from None
    if t_q.ndim != 1:
        raise InputError(f"simulate_reference: t_eval must be 1-D, got shape {t_q.shape}")
    if not np.all(np.isfinite(t_q)):
        raise InputError("simulate_reference: t_eval has non-finite times; pass finite times [s]")
    if t_q.size > 1 and np.any(np.diff(t_q) < 0):
        i = int(np.argmax(np.diff(t_q) < 0))
        raise InputError(f"simulate_reference: t_eval must be non-decreasing (t[{i + 1}]={t_q[i + 1]:.6g} s < "
                         f"t[{i}]={t_q[i]:.6g} s); sort it first")
    return t_q


def _sample(pieces: list, t_f: float, y_f: np.ndarray, th0: float, t_q: np.ndarray):
    """``(theta, theta_dot)`` at ``t_q`` from the segments' dense outputs (module notes' conventions).

    ``pieces``: ``(t_start, sol)`` in time order, each valid up to the next start (the last one up to
    ``t_f``); ``sol = None`` is the leg at rest at ``theta0``. After ``t_f``:
    ``theta = y_f[0] + y_f[1] (t - t_f)``, ``theta_dot = y_f[1]``.
    """
    th = np.full(t_q.shape, th0)
    om = np.zeros(t_q.shape)
    after = t_q > t_f
    th[after] = y_f[0] + y_f[1] * (t_q[after] - t_f)
    om[after] = y_f[1]
    starts = np.array([a for a, _ in pieces])
    inside = (t_q >= 0.0) & ~after
    if starts.size and inside.any():
        k = np.searchsorted(starts, t_q, side="right") - 1
        for j, (_, sol) in enumerate(pieces):
            sel = inside & (k == j)
            if sol is None or not sel.any():
                continue
            yy = sol(t_q[sel])
            th[sel], om[sel] = yy[0], yy[1]
    return th, om


def reference_trajectory(model_name: str, params: CatapultParams, command: RefCommand, t_eval: Any,
                         **kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
    """Reference ``(theta, theta_dot)`` [rad], [rad/s] at ``t_eval`` [s], each ``(M,)``.

    Shorthand for ``simulate_reference(model_name, params, command, t_eval=t_eval, **kwargs)``
    (same keywords, same conventions: at rest before the release, extrapolated at the launch
    rate after the launch).
    """
    out = simulate_reference(model_name, params, command, t_eval=t_eval, **kwargs)
    return out["theta_rad"], out["theta_dot_rad_s"]
