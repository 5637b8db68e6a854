"""The correction of a round: re-aim each target by the model's error on its own recording, and solve its
knots from its recorded knots.

**The correction** (iterative learning control on the target, model-based): with ``u`` a recorded
profile's knots, ``y`` its recorded mean outcome and ``M(u)`` the outcome the round's (refitted,
retrained) model predicts for the same knots, the model's error there is ``e = y - M(u)``. The
table's knots for target ``y*`` are solved for the aim ``a = M(u) + L (y* - y)`` (eq. S1; at the
learning gain ``L = 1`` it is ``y* - e``: the model should land at ``a`` so that the rig, off by
``e``, lands at ``y*``). With an unchanged model this is the classic ``a_{k+1} = a_k + L (y* -
y_k)``; with a model that learnt from the recordings the error left, and so the move, is smaller.
The default gains ``L = (0.7, 0.8)`` (``rounds.learning_gain_*``): the bundled rigs' launch times
move 1.2-1.5 times as far as the model's for the same knot change near their slow edge, and on v2
a knot change that moves the time by 10 ms moves the rig's rate about twice as far as the model's,
where ``L = 1`` overshoots (measured on v1 round 2: p95 |dt| 2.31 ms at ``L = 1``, 1.16 ms at (0.7,
0.8); :func:`desired_aims`). A target without a recording of its own takes the error of the nearest
recorded target (scaled by the grid's spacing); no aim leaves the model's reachable ranges of launch
rates (below its slowest full stroke the rig may not launch at all) and launch times, nor asks the
rig for less than the slowest launch it made reliably (:func:`rig_floor`; ``a >= floor - e``, at full gain). With several rounds'
recordings each target is corrected from its latest one (:func:`latest_per_target`). A target with recorded knots ``u`` is solved *from them*: the shooting solver started at
``u`` alone, without its smoothness term (:func:`warm_source`), makes the near-smallest knot change
that moves the model's outcome by ``y* - y``, so the profile keeps the shape its error was
measured on (iterative learning control on the knots, the model's Jacobian as the learning
gain). Targets without a usable recording are solved by the export's own source (the shooting
solver from its seed library, or the inverse model). Every solution is checked against the model:
:func:`corrected_source` re-aims up to ``iterations`` times by the model's own miss of its quantised
knots, and leaves out a target whose quantised knots miss the aim by more than the export's
tolerances; corrected knots that move further than ``rounds.max_knot_move_N`` (3 N) from the target's
own recorded knots are pulled back onto that trust region along their step, and kept where the model
lands them nearer the aim than the recorded knots, else the recorded knots stay (the error was
measured there, not at distant knots); a corrected profile that no longer makes a full stroke with
``rounds.robust_friction_scale`` (2) times the fitted friction, where its recorded knots still do,
moves only part of its step (the robust pull-back of :func:`corrected_source`). Targets the recorded
table had left out stay out (:func:`recorded_only`).
``correction.json`` of each export stage says, per target, how far the recordings moved it
(``aim - target``), and which targets lie below the rig's recorded reach (:func:`below_rig_floor`:
more than its repeatability below its slowest reliable launch; their miss is the rig's, not the model's).

The recorded outcomes it reads are :func:`learned.orchestration.rounds.recorded_outcomes`; the
export stage that uses it is :func:`learned.orchestration.table_stages.stage_export` (``corrected``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Callable, Optional

import numpy as np

__all__ = ["model_errors", "desired_aims", "rig_floor", "below_rig_floor", "latest_per_target", "target_key", "plan_grid",
           "corrected_source", "recorded_only", "warm_source"]


def model_errors(rows: Sequence[Mapping], model, params) -> np.ndarray:
    """``e = recorded mean - model(knots)``, shape ``(N, 2)`` (omega [rad/s], t [s]); NaN where unknown.

    The recorded profiles are simulated in one batch (:func:`sysid.control.evaluation.evaluate_knots`).
    """
    import torch

    from sysid.control.evaluation import evaluate_knots

    e = np.full((len(rows), 2), np.nan)
    idx = [i for i, r in enumerate(rows) if r["knots_N"] and r["omega_mean_rad_s"] is not None]
    if not idx:
        return e
    by_dt: dict[tuple[float, int], list[int]] = {}
    for i in idx:
        by_dt.setdefault((rows[i]["knot_dt_s"], len(rows[i]["knots_N"])), []).append(i)
    for (dt, _), ii in by_dt.items():
        knots = torch.as_tensor(np.array([rows[i]["knots_N"] for i in ii]), dtype=torch.float64)
        ev = evaluate_knots(model, params, knots, dt)
        om, tl, la = ev.omega.numpy(), ev.t.numpy(), ev.launched.numpy()
        for j, i in enumerate(ii):
            if not la[j]:
                continue
            e[i, 0] = rows[i]["omega_mean_rad_s"] - om[j]
            if rows[i]["t_mean_s"] is not None:
                e[i, 1] = rows[i]["t_mean_s"] - tl[j]
    return e


def desired_aims(targets: np.ndarray, rows: Sequence[Mapping], e: np.ndarray, spacing: tuple[float, float],
                 bounds: Optional[tuple[float, float, float, float]] = None,
                 rig_floor: Optional[float] = None,
                 learning_gain: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Aims ``(N, 2)`` for ``targets`` ``(N, 2)``: by each target's own recording (eq. S1), else by the
    nearest recorded target's error (``target - e``).

    ``learning_gain`` ``L = (L_omega, L_t)``: a target with its own recording ``y`` (the model's
    outcome of the same knots ``m = y - e``) aims at ``m + L (y* - y)`` (eq. S1, iterative learning
    control with a learning gain; ``L = 1`` is ``y* - e``). On a rig whose outcome moves ``G`` times
    as far as the model's for the same knot change the miss after the round is ``(1 - L G)`` of the
    one before: ``L = 1`` overshoots where ``G > 1`` and diverges for ``G > 2``; ``L < 1`` converges
    for ``G < 2 / L`` and leaves ``1 - L`` of the miss where ``G = 1``. A target that borrows a
    neighbour's error aims at ``y* - e`` (that ``y`` is not its own). A target whose own recording
    fizzled in some of its trials (``n_launched < n_trials``: it sits at the rig's stick-slip edge)
    is not aimed slower than the model's outcome of its recorded knots: measured on v1, a fresh,
    slower solve for such a target fizzled on the rig.

    ``spacing`` ``(omega [rad/s], t [s])`` scales the distance between targets. ``bounds``
    ``(omega_lo, omega_hi, t_lo, t_hi)`` clip the aims: the model's reachable ranges, beyond which
    (below the slowest full stroke, typically) the rig may not launch at all. ``rig_floor`` [rad/s]
    (:func:`rig_floor`): no aim asks the rig for less than the slowest launch it made reliably, i.e.
    ``aim_omega >= rig_floor - e``, the model's rate at which its recorded error puts the rig at its
    floor; below it the rig may stick mid-stroke. That floor aim is taken at full gain, not through
    ``L``: ``L < 1`` damps the overshoot of a rig that moves further than the model, but near its
    floor the rig moves less (0.5-0.7 times the model's move, measured on v1's lowest row) and cannot go
    below it, so a damped floor aim leaves it short of the floor (v1 after one round of recordings:
    median miss below 80 rad/s 0.524 rad/s through ``L = 0.7``, 0.479 at full gain; the rig's own
    slowest stroke there is 0.39-0.47 rad/s above that row: ``scripts/rig_reach.py``). Returns the
    aims and, per target, the index into ``rows`` whose error it took (-1: none; the aim is the target).
    """
    targets = np.asarray(targets, dtype=float)
    rec = np.array([[r["target_omega_rad_s"], r["target_t_launch_s"]] for r in rows], dtype=float).reshape(-1, 2)
    ok = np.isfinite(e[:, 0]) if len(rows) else np.zeros(0, dtype=bool)
    aims = targets.copy()
    src = np.full(len(targets), -1)
    if not ok.any():
        return aims, src
    L = np.asarray(learning_gain, dtype=float).reshape(2)
    if not np.all(np.isfinite(L) & (L > 0)):
        raise ValueError(f"desired_aims: learning_gain must be positive and finite, got {L.tolist()}")
    sw, st = (max(float(s), 1e-12) for s in spacing)
    cand = np.flatnonzero(ok)
    ej = np.where(np.isfinite(e), e, 0.0)
    y = np.array([[r.get("omega_mean_rad_s"), r.get("t_mean_s")] for r in rows], dtype=float).reshape(-1, 2)
    own = np.zeros(len(targets), dtype=bool)          # the aim uses the target's own recording
    for n, (w, t) in enumerate(targets):
        d = ((rec[cand, 0] - w) / sw) ** 2 + ((rec[cand, 1] - t) / st) ** 2
        j = int(cand[int(np.argmin(d))])
        src[n] = j
        own[n] = target_key(w, t) == target_key(*rec[j])
    gain = np.where(own[:, None] & np.isfinite(y[src]) & np.isfinite(e[src]), L, 1.0)   # L on its own, else 1

    def aim(goal: np.ndarray) -> np.ndarray:
        """eq. S1 for goals ``(N, 2)``: ``m + L (goal - y) = goal - e + (L - 1) (goal - y)``."""
        return goal - ej[src] + (gain - 1.0) * (goal - np.nan_to_num(y[src]))
    aims = aim(targets)
    # a profile some of whose trials fizzled sits at the rig's stick-slip edge: it is not moved slower
    edge = np.array([bool(r.get("n_trials")) and (r.get("n_launched") or 0) < r["n_trials"] for r in rows], dtype=bool)
    at_edge = own & edge[src] & np.isfinite(y[src, 0])
    aims[at_edge, 0] = np.maximum(aims[at_edge, 0], (y[src, 0] - ej[src, 0])[at_edge])
    if rig_floor is not None and math.isfinite(rig_floor):
        # the aim at which the recorded error puts the rig at its floor (full gain: see the docstring),
        # for targets the floor would otherwise undercut
        floor_aim = rig_floor - ej[src, 0]
        aims[:, 0] = np.maximum(aims[:, 0], np.minimum(targets[:, 0], floor_aim))
    if bounds is not None:
        aims[:, 0] = np.clip(aims[:, 0], bounds[0], bounds[1])
        aims[:, 1] = np.clip(aims[:, 1], bounds[2], bounds[3])
    return aims, src


def rig_floor(rows: Sequence[Mapping], e: np.ndarray) -> Optional[float]:
    """The slowest launch rate [rad/s] the rig made reliably: the lowest recorded mean of the profiles
    whose every trial launched and whose recording is a model error (finite ``e``: no fizzle); None if none."""
    w = [r["omega_mean_rad_s"] for r, ok in zip(rows, np.isfinite(np.asarray(e, dtype=float).reshape(-1, 2)[:, 0]))
         if ok and r.get("omega_mean_rad_s") is not None and r.get("n_launched") == r.get("n_trials")]
    return float(min(w)) if w else None


def below_rig_floor(targets: np.ndarray, floor: Optional[float], spread: Optional[float]) -> np.ndarray:
    """Which targets ``(N, 2)`` ask for a launch rate below the rig's recorded reach: more than ``spread``
    [rad/s] (the rig's repeatability: the sd of a profile's recorded trials) below ``floor`` [rad/s], its
    slowest reliable launch (:func:`rig_floor`). Shape ``(N,)`` bool; all False without a floor.

    :func:`desired_aims` aims such a target at the floor, not below it (below it the rig sticks
    mid-stroke), so the rig lands it near the floor: its miss, ``floor - target`` and more, is where the
    rig can go, not the model's error, and no round of recordings takes it away. A lab reads these
    targets as outside the rig's reach, unless a recording launches there reliably (which lowers the floor).
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    if floor is None or not math.isfinite(floor):
        return np.zeros(len(targets), dtype=bool)
    margin = float(spread) if spread is not None and math.isfinite(spread) else 0.0
    return targets[:, 0] < float(floor) - max(margin, 0.0)


def latest_per_target(rows: Sequence[Mapping]) -> list[int]:
    """Per distinct target (in first-seen order), the index into ``rows`` of its latest recording.

    ``rows`` are in the order of their folders, oldest round first: a target recorded in several
    rounds is corrected from its latest recording only. If that one fizzled (no model error), the
    target takes the nearest recorded target's error and is solved afresh from the export's own
    source: the profile shape that fizzled is abandoned (measured on v2: better than going back to
    the last reliably launched knots, by re-solving from them or by halving the step that fizzled)."""
    by: dict[tuple[float, float], int] = {}
    for i, r in enumerate(rows):
        by[target_key(r["target_omega_rad_s"], r["target_t_launch_s"])] = i
    return list(by.values())


def target_key(omega, t) -> tuple[float, float]:
    """The key under which two plans' targets are the same target: ``(omega [rad/s], t [s])`` rounded to
    1e-6 rad/s and 1e-9 s (plans write 9 digits)."""
    return round(float(omega), 6), round(float(t), 9)


def plan_grid(rows: Sequence[Mapping]) -> tuple[np.ndarray, np.ndarray]:
    """The target grid's axes ``(omega (NW,), t (NT,))`` of the recorded plan's targets (sorted, distinct)."""
    W = np.unique(np.round([r["target_omega_rad_s"] for r in rows], 9))
    T = np.unique(np.round([r["target_t_launch_s"] for r in rows], 9))
    return W, T


def corrected_source(base: Callable, model, params, aims_of: Callable[[np.ndarray], np.ndarray], *,
                     calibration, knot_dt: float, tolerances: tuple[float, float], iterations: int = 2,
                     settle: tuple[float, float] = (0.05, 1e-4),
                     recorded_knots: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                     warm: Optional[Callable] = None, max_knot_move: float = math.inf,
                     fragile: Optional[Callable[[np.ndarray, float], np.ndarray]] = None,
                     robust_scale: float = 2.0, pull_back: Sequence[float] = (0.75, 0.5, 0.25)) -> Callable:
    """A knot source (:mod:`learned.deploy.sources`) that solves ``base`` for each target's aim, checked on the model.

    ``aims_of(targets (N, 2)) -> aims (N, 2)``. After the first solve the quantised knots are
    simulated on ``model`` (the hardware's counts: :func:`learned.deploy.calibration.quantise`); a
    target whose outcome misses its aim by more than ``settle`` is solved again for ``aim + (aim -
    outcome)`` (up to ``iterations`` times in all); one that still misses its aim by more than
    ``tolerances`` is left out with the reason.

    **Trust region.** The error ``e`` the aim corrects for was measured at the recorded knots
    ``u0``; it says nothing about knots far from them (a re-aimed step profile may release at
    another knot, or brake where the recorded one did not). ``recorded_knots(targets (N, 2)) ->
    (N, K)`` gives each target's own recorded knots (NaN rows: none); a target whose corrected
    knots move more than ``max_knot_move`` [N] from them in any knot (or that the source could not
    solve) keeps ``u0``, whose outcome on the rig is known: the correction never trades a measured
    profile for an unmeasured, distant one. ``info["kept_recorded"]`` lists those rows.

    **Partly corrected.** An aim the model cannot reach (outside its reachable set, or a solve that
    stalls), or knots that leave the trust region, still move: the solve's closest knots, pulled
    back onto the trust region along their step (``u0 + a (u - u0)``, ``a = max_knot_move / max|u -
    u0|`` where that is < 1), replace ``u0`` if the model says they land nearer the aim than ``u0``
    does (summed misses in units of ``tolerances``). The rig then lands as near the target as the
    model and the trust region let it, instead of repeating the recorded miss.
    ``info["partly_corrected"]`` lists those rows; ``info["kept_recorded"]`` the rest that keep ``u0``.

    **Robust pull-back.** ``fragile(knots (N, K), scale) -> (N,) bool`` (:func:`learned.deploy.sources.fragile`:
    no full stroke with ``scale`` times the fitted friction). A corrected profile that fails at
    ``robust_scale``, whose recorded knots ``u0`` pass, moves only part of its step, ``u0 + a (u -
    u0)`` with the largest ``a`` of ``pull_back`` that passes and makes a full stroke on the model,
    else keeps ``u0`` (which launched on the rig; as solved where the model does not stroke ``u0``
    fully, since the export would leave it out). A profile whose ``u0`` fails too is left as solved:
    the test cannot tell it from its recording. (Holding each correction to its recording's own
    margin, the highest of 1.25, 1.5, 2 at which ``u0`` passes, took one more fizzle out of v2's
    round 2 but pulled back v1's floor-aimed lowest row: its median miss went from 0.48 to 0.63
    rad/s with no fizzle to avoid.) The step of a correction brakes harder or releases later than
    the recorded profile; near the rig's stick-slip edge that is where it fizzles.
    ``info["robust_pulled_back"]`` lists ``(row, a)``.
    """
    import torch

    from sysid.control.evaluation import evaluate_knots, knot_bounds
    from sysid.model.hybrid import full_stroke

    from learned.deploy.calibration import quantise

    lo, hi = knot_bounds(model, params)

    def outcome(knots: np.ndarray, stroke: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The model's ``(omega, t)`` of the quantised knots and whether they launch (``stroke``: at full stroke)."""
        q = quantise(np.nan_to_num(knots), calibration, lo, hi).astype(np.float64) * calibration.newtons_per_count
        ev = evaluate_knots(model, params, torch.as_tensor(q, dtype=torch.float64), knot_dt)
        y = np.stack([ev.omega.numpy(), ev.t.numpy()], axis=1)
        la = ev.launched.numpy().astype(bool)
        if stroke:
            la = np.asarray(full_stroke(la, ev.theta.numpy(), float(params.extensor.theta_k)), dtype=bool)
        return y, la

    def knots_fn(targets: np.ndarray):
        targets = np.asarray(targets, dtype=float)
        aims = np.asarray(aims_of(targets), dtype=float)
        u0 = None
        if recorded_knots is not None:
            u0 = np.asarray(recorded_knots(targets), dtype=float)
        has_u0 = np.zeros(len(targets), dtype=bool)
        if warm is not None and u0 is not None and u0.ndim == 2 and u0.shape[0] == len(targets):
            has_u0 = np.all(np.isfinite(u0), axis=1)

        def solve(rows: np.ndarray, aim_rows: np.ndarray, start: Optional[np.ndarray]):
            """Knots for ``aim_rows`` of targets ``rows``: from ``start`` (or the recorded knots) where
            there are some, by ``base`` elsewhere."""
            k = np.full((len(rows), K), np.nan)
            r = np.zeros(len(rows), dtype=bool)
            inf: dict = {}
            w = has_u0[rows]
            if w.any():
                st = (start if start is not None else u0[rows])[w]
                kw, rw, inf_w = warm(aim_rows[w], st)
                k[w], r[w] = np.asarray(kw, dtype=float), np.asarray(rw, dtype=bool)
                inf = dict(inf_w or {})
            if (~w).any():
                kb, rb, inf_b = base(aim_rows[~w])
                k[~w], r[~w] = np.asarray(kb, dtype=float), np.asarray(rb, dtype=bool)
                inf_b = dict(inf_b or {})
                reasons_b = iter(inf_b.get("reasons") or [None] * int((~w).sum()))
                inf_b["reasons"] = [None if w[j] else next(reasons_b) for j in range(len(rows))]
                inf = {**inf_b, "summary": {**(inf_b.get("summary") or {}), **(inf.get("summary") or {})}}
            return k, r, inf

        K = int(np.asarray(u0).shape[1]) if has_u0.any() else None
        if K is None:                      # nothing recorded to learn from: the base source alone
            knots, reach, info = base(aims)
            K = int(np.asarray(knots).shape[1])
        else:
            knots, reach, info = solve(np.arange(len(targets)), aims, None)
        solve_for = aims.copy()
        knots = np.array(knots, dtype=float)
        reach = np.array(reach, dtype=bool)
        info = dict(info or {})
        info.setdefault("summary", {})
        info["summary"] = {**info["summary"], "learned_from_recorded_knots": int(has_u0.sum())}
        reasons = list(info.get("reasons") or [None] * len(targets))
        y, la = outcome(knots)
        for _ in range(max(0, int(iterations) - 1)):
            miss = reach & la & ((np.abs(y[:, 0] - aims[:, 0]) > settle[0]) | (np.abs(y[:, 1] - aims[:, 1]) > settle[1]))
            ii = np.flatnonzero(miss)
            if not ii.size:
                break
            solve_for[ii] = solve_for[ii] + (aims[ii] - y[ii])
            k2, r2, _ = solve(ii, solve_for[ii], knots[ii])
            k2, r2 = np.asarray(k2, dtype=float), np.asarray(r2, dtype=bool)
            y2, la2 = outcome(k2)
            better = r2 & la2 & (_scaled_miss(y2, aims[ii], tolerances) < _scaled_miss(y[ii], aims[ii], tolerances))
            for j, i in enumerate(ii):
                if better[j]:
                    knots[i], y[i], la[i] = k2[j], y2[j], la2[j]
        for i in range(len(targets)):
            if reach[i] and (not la[i] or abs(y[i, 0] - aims[i, 0]) > tolerances[0] or abs(y[i, 1] - aims[i, 1]) > tolerances[1]):
                reach[i] = False
                reasons[i] = (f"corrected: the model misses the aim {aims[i, 0]:.3f} rad/s at {aims[i, 1]:.5f} s "
                              f"({y[i, 0]:.3f} rad/s at {y[i, 1]:.5f} s)")
        kept: list[int] = []
        partly: list[int] = []
        with_u0 = [i for i in range(len(targets)) if u0 is not None and u0.shape[1:] == knots.shape[1:]
                   and np.all(np.isfinite(u0[i]))]
        # partly corrected (docstring): an aim the solve did not reach, or knots beyond the trust region,
        # pulled back onto it along the solve's step, kept where the model lands them nearer the aim than u0
        stalled = [i for i in with_u0 if np.all(np.isfinite(knots[i])) and la[i]
                   and (not reach[i] or float(np.max(np.abs(knots[i] - u0[i]))) > max_knot_move)]
        if stalled:
            y0, la0 = outcome(u0[stalled])
            trial = np.array([u0[i] + min(1.0, max_knot_move / max(float(np.max(np.abs(knots[i] - u0[i]))), 1e-300))
                              * (knots[i] - u0[i]) for i in stalled])
            yt, lat = outcome(trial)
            for j, i in enumerate(stalled):
                if la0[j] and lat[j] and _scaled_miss(yt[j], aims[i], tolerances) < _scaled_miss(y0[j], aims[i], tolerances):
                    knots[i], y[i], reach[i], reasons[i], partly = trial[j], yt[j], True, None, partly + [i]
        for i in with_u0:
            move = float(np.max(np.abs(knots[i] - u0[i]))) if reach[i] else math.inf
            if move > max_knot_move * (1.0 + 1e-9):
                knots[i], reach[i], kept = u0[i], True, kept + [i]
                reasons[i] = None
        pulled: list[tuple[int, float]] = []
        if fragile is not None:
            sc = float(robust_scale)
            moved = [i for i in with_u0 if reach[i] and np.all(np.isfinite(knots[i])) and not np.array_equal(knots[i], u0[i])]
            todo = []
            if moved:                                 # the corrected knots and their recorded ones, in one batch
                f = np.asarray(fragile(np.concatenate([knots[moved], u0[moved]]), sc), dtype=bool)
                todo = [i for i, a, b in zip(moved, f[:len(moved)], f[len(moved):]) if a and not b]
            if todo:
                for a in sorted((float(v) for v in pull_back if 0.0 < float(v) < 1.0), reverse=True):
                    if not todo:
                        break
                    trial = np.array([u0[i] + a * (knots[i] - u0[i]) for i in todo])
                    yt, lat = outcome(trial, stroke=True)
                    ok = lat & ~np.asarray(fragile(trial, sc), dtype=bool)
                    for j, i in enumerate(todo):
                        if ok[j]:
                            knots[i], y[i], reasons[i] = trial[j], yt[j], None
                            pulled.append((i, a))
                    todo = [i for j, i in enumerate(todo) if not ok[j]]
                if todo:                              # no part of the step passes: the recorded knots, where
                    y0, full0 = outcome(u0[todo], stroke=True)    # the model strokes them fully (else as solved)
                    for j, i in enumerate(todo):
                        if full0[j]:
                            knots[i], y[i], reasons[i] = u0[i], y0[j], None
                            pulled.append((i, 0.0))
        info["kept_recorded"] = kept
        info["partly_corrected"] = partly
        info["robust_pulled_back"] = pulled
        info["reasons"] = reasons
        info["aims"] = aims
        info["model_outcome"] = y
        summary = dict(info.get("summary") or {})
        summary["correction"] = ("aim = model(recorded knots) + learning gain x (target - recorded) of its own "
                                 "recording, else target - (recorded - model) of the nearest recorded target")
        summary["kept_recorded_knots"] = len(kept)
        summary["partly_corrected"] = len(partly)
        if fragile is not None:
            summary["robust_pulled_back"] = len(pulled)
        info["summary"] = summary
        return knots, reach, info

    return knots_fn


def recorded_only(source: Callable, in_plan: Callable[[np.ndarray], np.ndarray]) -> Callable:
    """The knot source ``source`` restricted to the targets of the recorded table.

    ``in_plan(targets (N, 2)) -> (N,) bool``. A corrected round re-aims the targets the recorded
    table held; a target of the grid that table left out (the model could not reach it) stays out,
    with the reason, instead of coming back through an aim moved by a neighbour's error: the rounds
    then compare the same targets."""
    def fn(targets: np.ndarray):
        targets = np.asarray(targets, dtype=float)
        keep = np.asarray(in_plan(targets), dtype=bool).reshape(-1)
        reasons: list = ["not in the recorded table (the table the recordings played had left it out)"] * len(targets)
        if not keep.any():                 # nothing recorded among them: the source's shapes, none kept
            k, _, info = source(targets)
            return np.asarray(k, dtype=float), np.zeros(len(targets), dtype=bool), {**dict(info or {}), "reasons": reasons}
        k, r, info = source(targets[keep])
        k, r, info = np.asarray(k, dtype=float), np.asarray(r, dtype=bool), dict(info or {})
        knots = np.full((len(targets), k.shape[1]), np.nan)
        reach = np.zeros(len(targets), dtype=bool)
        knots[keep], reach[keep] = k, r
        sub = iter(info.get("reasons") or [None] * int(keep.sum()))
        info["reasons"] = [next(sub) if kp else why for kp, why in zip(keep, reasons)]
        for key in ("aims", "model_outcome"):
            if key in info:
                full = np.full((len(targets), 2), np.nan)
                full[keep] = np.asarray(info[key], dtype=float)
                info[key] = full
        for key in ("kept_recorded", "partly_corrected"):
            if key in info:
                idx = np.flatnonzero(keep)
                info[key] = [int(idx[i]) for i in info[key]]
        info["summary"] = {**(info.get("summary") or {}), "not_in_recorded_table": int((~keep).sum())}
        return knots, reach, info

    return fn


def _scaled_miss(y: np.ndarray, aim: np.ndarray, tolerances: tuple[float, float]) -> np.ndarray:
    """``|y - aim|`` in units of the tolerances (omega [rad/s], t [s]), summed over the last axis
    (``(..., 2)`` -> ``(...)``): the miss a correction minimises."""
    y, aim = np.asarray(y, dtype=float), np.asarray(aim, dtype=float)
    return np.abs(y[..., 0] - aim[..., 0]) / tolerances[0] + np.abs(y[..., 1] - aim[..., 1]) / tolerances[1]


def warm_source(model, params, *, knot_dt: float, n_knots: int, smooth_weight: float = 0.0) -> Callable:
    """``warm(aims (M, 2), u0 (M, K)) -> (knots (M, K) [N], converged (M,), info)``: the shooting solver
    (:class:`sysid.control.shooting.ShootingProblem`) for ``aims``, started from ``u0`` alone (no library
    seed first, no restarts, no continuation) and without the smoothness term (``smooth_weight`` 0):
    the damped Gauss-Newton steps from ``u0`` then make a near-minimal knot change, so the profile
    keeps its shape (:func:`corrected_source`, "learning on the knots")."""
    from sysid.control.shooting import ShootingProblem

    def fn(aims: np.ndarray, u0: np.ndarray):
        prob = ShootingProblem(model, params, np.asarray(aims, dtype=float), knot_dt=knot_dt,
                               horizon=(n_knots - 1) * knot_dt, initial_knots=np.asarray(u0, dtype=float),
                               library_first=False, smooth_weight=smooth_weight, restarts=0, continuation=False)
        res = prob.solve(progress=False)
        reasons = [None if c else f"from the recorded knots: not converged (closest {w:.3f} rad/s at {t:.5f} s)"
                   for c, w, t in zip(res.converged, res.omega, res.t_launch)]
        info = {"reasons": reasons, "summary": {"learning": "shooting from the recorded knots (no smoothness term)",
                                                "learned_converged": int(np.sum(res.converged))}}
        return res.knots, np.asarray(res.converged, dtype=bool), info

    return fn
