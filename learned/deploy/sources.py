"""Knot sources of the export: where a table's force knots come from.

A knot source is a function ``knots_fn(targets (N, 2)) -> (knots_N (N, K) [N], reachable (N,)
bool, info dict)``: the knots it proposes for each target ``(omega* [rad/s], t_launch* [s])``,
whether it deems the target reachable, and ``info["reasons"]`` (N entries, ``str`` or None: why
a target is not) and ``info["summary"]`` (JSON-ready, deterministic: recorded in the table).

* :func:`shooting_source`: the shooting solver alone
  (:class:`sysid.control.shooting.ShootingProblem`; source kind ``"shooting"``);
* :func:`inverse_source`: an inverse policy (:func:`learned.inversion.network.load_inverse`;
  ``"inverse"``), optionally refined by the shooting solver warm-started from its knots
  (``"inverse+shooting"``);
* :func:`robust_source`: a wrapper that checks every solution of another source with more friction
  than the fit found (:func:`fragile`) and re-solves the ones that then no longer make a full stroke
  from their robust neighbours' knots.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

from sysid._errors import InputError

__all__ = ["KnotsFn", "shooting_source", "inverse_source", "robust_source", "fragile", "REACHABLE_P",
           "ROBUST_FRICTION_SCALE"]

REACHABLE_P = 0.5                          # inverse model: reachable if p_reachable >= this
#: robust_source: the friction (Coulomb and static levels) a table's profiles must still launch a full stroke with,
#: in units of the fitted friction
ROBUST_FRICTION_SCALE = 1.2

#: knots_fn(targets (N, 2)) -> (knots_N (N, K), reachable (N,) bool, info dict)
KnotsFn = Callable[[np.ndarray], tuple]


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


def fragile(model, params, knots: np.ndarray, knot_dt: float, friction_scale: float = ROBUST_FRICTION_SCALE) -> np.ndarray:
    """Which knot profiles ``(N, K)`` [N] fail to make a full stroke on ``model`` when its friction's
    Coulomb and static levels are ``friction_scale`` times those of ``params`` (shape ``(N,)`` bool).

    A profile whose command dips only just below the release level, then rises again while the leg
    is still slow, is released by a thin margin of force over friction: on a rig whose friction is
    somewhat higher than the fit's (or that drags more at low speed, as the bundled virtual rigs'
    film does), the rotor creeps, the command catches the leg, and it stops mid-stroke (a fizzle).
    Measured on the main job's table for ``datasets/virtual-rig-v1`` (2026-12-18): at 1.1x no profile
    of its 62 fails; at 1.2x exactly one does, (79.43 rad/s, 176 ms), whose dip went to +0.39 N, and
    it is the one that fizzles on the rig; a solution that drops to -1.0 N there launches at 1.2x and
    on the rig.
    """
    import torch

    from sysid.control.evaluation import evaluate_knots
    from sysid.model.hybrid import full_stroke

    knots = np.asarray(knots, dtype=float)
    if knots.ndim != 2 or knots.shape[0] == 0:
        return np.zeros(knots.shape[0] if knots.ndim == 2 else 0, dtype=bool)
    if not (np.isfinite(friction_scale) and friction_scale > 0):
        raise InputError(f"robust: friction_scale must be a positive number, got {friction_scale!r}")
    fr = params.friction
    hard = params.replace(**{"friction.coulomb": fr.coulomb * friction_scale, "friction.static": fr.static * friction_scale})
    ok_rows = np.isfinite(knots).all(axis=1)
    out = np.zeros(knots.shape[0], dtype=bool)
    if ok_rows.any():
        ev = evaluate_knots(model, hard, torch.as_tensor(knots[ok_rows], dtype=torch.float64), knot_dt)
        out[ok_rows] = ~full_stroke(ev.launched.numpy(), ev.theta.numpy(), float(params.extensor.theta_k))
    return out


def robust_source(base: KnotsFn, model, params, *, knot_dt: float, n_knots: int,
                  friction_scale: float = ROBUST_FRICTION_SCALE, neighbours: int = 2, progress: bool = False) -> KnotsFn:
    """A knot source that re-solves ``base``'s :func:`fragile` solutions from robust neighbours' knots.

    Each reachable target whose knots fail to make a full stroke at ``friction_scale`` times the
    fitted friction is solved again by the shooting solver on ``model``, warm-started from the knots
    of its ``neighbours`` nearest robust targets of the same call, delayed to its launch time
    (:func:`sysid.control.seeds.continuation_seeds`; the delayed profile is the same profile
    released later). The first solution that converges and is not fragile replaces it; a target
    none of them solves keeps its knots. ``info["summary"]["robust"]`` names both kinds of targets
    (``replaced``, ``still_fragile``: ``[omega [rad/s], t [s]]`` each).
    The friction here only tests the profiles: every solution is still solved and checked on the
    fitted parameters.
    """
    from sysid.control.evaluation import knot_bounds
    from sysid.control.seeds import continuation_seeds

    def knots_fn(targets: np.ndarray):
        targets = np.asarray(targets, dtype=float)
        knots, ok, info = base(targets)
        knots, ok = np.array(knots, dtype=float), np.array(ok, dtype=bool)
        weak = ok & fragile(model, params, knots, knot_dt, friction_scale)
        replaced: list[int] = []
        idx = np.flatnonzero(weak)
        if idx.size:
            lo, hi = knot_bounds(model, params)       # the box the shooting solver keeps its knots in
            seeds, _ = continuation_seeds(targets, knots, ok & ~weak, idx, knot_dt, lo, hi, count=neighbours)
            left = idx
            for x0 in seeds:
                if not left.size:
                    break
                x0 = x0[np.isin(idx, left)]
                k2, c2, _ = shooting_source(model, params, knot_dt=knot_dt, n_knots=n_knots, progress=progress,
                                            initial_knots=x0, library_first=False, label="robust")(targets[left])
                good = np.asarray(c2, dtype=bool) & ~fragile(model, params, k2, knot_dt, friction_scale)
                knots[left[good]] = k2[good]
                replaced += left[good].tolist()
                left = left[~good]
        info = dict(info)
        named = lambda rows: [[float(targets[i, 0]), float(targets[i, 1])] for i in sorted(rows)]  # noqa: E731
        info["summary"] = {**(info.get("summary") or {}),
                           "robust": {"friction_scale": float(friction_scale), "n_fragile": int(idx.size),
                                      "replaced": named(replaced),
                                      "still_fragile": named(set(idx.tolist()) - set(replaced))}}
        return knots, ok, info

    return knots_fn
