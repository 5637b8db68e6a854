"""Knot sources of the export: where a table's force knots come from.

A knot source is a function ``knots_fn(targets (N, 2)) -> (knots_N (N, K) [N], reachable (N,)
bool, info dict)``: the knots it proposes for each target ``(omega* [rad/s], t_launch* [s])``,
whether it deems the target reachable, and ``info["reasons"]`` (N entries, ``str`` or None: why
a target is not) and ``info["summary"]`` (JSON-ready, deterministic: recorded in the table).

* :func:`shooting_source`: the shooting solver alone
  (:class:`sysid.control.shooting.ShootingProblem`; source kind ``"shooting"``);
* :func:`inverse_source`: an inverse policy (:func:`learned.inversion.network.load_inverse`;
  ``"inverse"``), optionally refined by the shooting solver warm-started from its knots
  (``"inverse+shooting"``).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

from sysid._errors import InputError

__all__ = ["KnotsFn", "shooting_source", "inverse_source", "REACHABLE_P"]

REACHABLE_P = 0.5                          # inverse model: reachable if p_reachable >= this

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
