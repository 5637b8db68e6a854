"""Event location for :func:`sysid.solver.simulator.simulate`: guard crossings inside a step, release times.

A guard ``g`` fires when it rises through zero. Within one step the state is the cubic Hermite
interpolant of the step's ends (:func:`sysid.solver.integrators.hermite`), so each guard is a smooth
function ``g(s)`` of the step fraction ``s`` in [0, 1] (the interpolant is not projected onto a
mode's constraint: a located state is off it by the interpolant's ``O(h^4)`` error):

* **end crossings** (``g(0) < 0 <= g(1)``) are bracketed by the step itself;
* **grazing crossings** (``g(0) < 0``, ``g(1) < 0``, but ``g`` rises through zero and back within the
  step: a brief slack, a grazing re-tension, ``theta_dot`` peaking near the arming level) are
  flagged by the step (:func:`grazing_candidates`, from the guard at the step's midpoint) and
  confirmed here by a search for the interpolant's maximum (:func:`confirm_grazing`); a confirmed
  crossing is bracketed by ``[0, s_max]``;
* :func:`locate` finds the first zero of each bracket (16 samples of the bracket in one
  evaluation narrow it to the first sign change they show, then Illinois regula falsi to
  round-off); the earliest crossing per row wins. The located fraction is refined by one Newton
  step carried by autograd, so that gradients of event times follow the implicit function theorem:
  ``ds/dp = -(dg/dp) / (dg/ds)``. With ``compile=True`` the iterations run in compiled blocks
  (:func:`illinois_block`, :func:`zoom_levels`) that apply an iteration only while the eager loop
  would still run it: the same iterations, one call and one host sync per block. Where nothing
  requires grad, the evaluations at one state per row (the located state, the bracket samples,
  the entry checks) are one compiled graph (:func:`compiled_evaluation`), and so are a reset and
  the evaluation after it (:func:`compiled_reset`).

Release from ``pre`` is not a guard: the simulator jumps to the exact first time the clipped command
leaves the hold band ``[F_hold - static, F_hold + static]`` (:func:`release_time`), downward (the leg
extends) or, for a leg held mid-stroke, upward (the rotor pulls it back).
"""

from __future__ import annotations

import math

import torch

from sysid.model.hybrid import Aux
from sysid.solver.integrators import hermite

__all__ = ["grazing_candidates", "confirm_grazing", "locate", "illinois_block", "zoom_levels", "release_time",
           "first_time_above", "entry_checks", "compiled_evaluation", "compiled_reset", "compiled_once"]

#: ``torch.compile`` d versions of the solver's compiled regions, made once per process (dynamic shapes)
_COMPILED: dict = {}


def compiled_once(fn):
    """``torch.compile(fn, dynamic=True)``, made once per process and kept (the event regions here and
    the step functions of :mod:`sysid.solver.stepping`)."""
    if fn not in _COMPILED:
        _COMPILED[fn] = torch.compile(fn, dynamic=True)
    return _COMPILED[fn]


_ILLINOIS_ITERS = 40
_ILLINOIS_BLOCK = 8    # Illinois iterations per compiled call (compile=True; divides _ILLINOIS_ITERS)
# the compiled blocks compute every iteration of a block (gated, not skipped): for more pairs or
# candidates than these the arithmetic of the iterations they skip outweighs a call's fixed cost
_COMPILED_MAX_PAIRS = 1024
_COMPILED_MAX_ZOOM = 64
_BRACKET_POINTS = 16   # samples of a crossing's bracket (one evaluation) before the Illinois iterations
_S_TOL = 1e-9
_SLOPE_DS = 1e-5
_SCAN_POINTS = 16      # samples per level of the zoom onto a grazing candidate's maximum (one evaluation)
_ZOOM_LEVELS = 7       # levels of that zoom: each narrows the interval by 2 / (_SCAN_POINTS + 1)
_GRAZE_MARGIN = 0.5    # relative enlargement of a step's guard bulge in the grazing test
_GRAZE_TOL = 1e-9      # a grazing maximum must exceed this (guard units): below it is round-off of a flat guard
_SCAN_ITERS = 4096     # breakpoints walked by first_time_above (a profile has far fewer before t_end)


def grazing_candidates(g0: torch.Tensor, gm: torch.Tensor, g1: torch.Tensor) -> torch.Tensor:
    """Guards that may rise through zero and back inside a step, ``(B, G)`` bool.

    ``g0``, ``gm``, ``g1`` ``(B, G)`` are the guards at the step's start, midpoint and end (state
    guards on the step's interpolant, guards that read :class:`Aux` from the integrator's midpoint
    stage).
    The parabola through the three values is the chord plus ``4 d s (1 - s)``, with the bulge
    ``d = gm - (g0 + g1) / 2``, so its maximum is at most ``max(g0, g1) + d``. A guard negative at
    both ends is a candidate when that bound, with the bulge enlarged by ``_GRAZE_MARGIN`` (the
    midpoint values are estimates), exceeds the round-off level ``_GRAZE_TOL``. Inactive guards (``-1`` at all
    three points) and rows that did not move (``h = 0``: the three values agree) never are.
    Elementwise and branch-free (it runs in the compiled step).
    """
    top = torch.maximum(g0, g1)
    bulge = gm - 0.5 * (g0 + g1)
    return (top < 0) & (top + (1.0 + _GRAZE_MARGIN) * bulge > _GRAZE_TOL)


class _StepInterpolant:
    """Guards of one step's rows on the cubic Hermite interpolant, at step fractions ``s`` ``(R,)``."""

    def __init__(self, ctx, rows, t, h, x0, f0, x1, f1, mode):
        self.sub = ctx.index(rows)
        self.model = ctx.model
        self.t0, self.h = t[rows], h[rows]
        self.x0, self.f0, self.x1, self.f1, self.mode = x0[rows], f0[rows], x1[rows], f1[rows], mode[rows]
        # the same cubic in powers of s, for the searches' many evaluations (Horner: 7 operations):
        # x(s) = x0 + s (h f0 + s (3 d - h (2 f0 + f1) + s (h (f0 + f1) - 2 d))), d = x1 - x0
        hh, d = self.h[:, None], self.x1 - self.x0
        self._c1 = hh * self.f0
        self._c2 = 3.0 * d - hh * (2.0 * self.f0 + self.f1)
        self._c3 = hh * (self.f0 + self.f1) - 2.0 * d

    def state(self, s: torch.Tensor) -> torch.Tensor:
        """The interpolant at ``s`` in the Hermite basis (the ends reproduced exactly)."""
        return hermite(self.x0, self.f0, self.x1, self.f1, self.h, s)

    def _state_horner(self, s: torch.Tensor) -> torch.Tensor:
        """The interpolant at ``s`` by Horner's rule (equal to :meth:`state` to round-off)."""
        s = s[:, None]
        return self.x0 + s * (self._c1 + s * (self._c2 + s * self._c3))

    def guard_samples(self, s: torch.Tensor, j, n_guards: int) -> torch.Tensor:
        """:meth:`guard` outside a compiled region: through the context's compiled evaluation where it has one."""
        if self.sub.evaluation is None:
            return self.guard(s, j, n_guards)
        g = self.sub.evaluation(self.sub, self.t0 + s * self.h, self._state_horner(s), self.mode)[0]
        return g[:, j] if isinstance(j, int) else g.gather(1, j[:, None]).squeeze(1)

    def guard(self, s: torch.Tensor, j, n_guards: int) -> torch.Tensor:
        """Guard ``j`` (an int, or a per-row tensor of columns) at fractions ``s``."""
        xs = self._state_horner(s)
        ts = self.t0 + s * self.h
        us = self.sub.command(ts)
        m, p = self.model, self.sub.p
        if isinstance(j, int):
            return m.guard_value(j, ts, xs, us, p, self.mode)
        # several columns: every guard from one flow evaluation, then each row's column
        aux = m.flow(ts, xs, us, p, self.mode)[1]
        return m.guards(ts, xs, us, aux, p, self.mode).gather(1, j[:, None]).squeeze(1)


def _zoom_level(ip, j, n_guards: int, lo, width, frac, s_best, g_best):
    """One level of :func:`confirm_grazing`'s zoom: the samples ``lo + width frac`` of every candidate.

    Returns the next level's ``(lo, width)`` (the neighbouring samples of the best one so far) and
    the best sample so far ``(s_best, g_best)`` (``None`` before the first level).
    """
    R = lo.shape[0]
    grid = lo[:, None] + width[:, None] * frac                                   # (R, S)
    vals = ip.guard(grid.reshape(-1), j, n_guards).view(R, -1)
    vals = torch.where(torch.isnan(vals), torch.full_like(vals, -math.inf), vals)
    k = vals.argmax(dim=1, keepdim=True)
    s_k, g_k = grid.gather(1, k).squeeze(1), vals.gather(1, k).squeeze(1)
    if s_best is None:
        s_best, g_best = s_k, g_k
    else:
        better = g_k > g_best
        s_best, g_best = torch.where(better, s_k, s_best), torch.where(better, g_k, g_best)
    dk = width / (frac.shape[0] + 1)
    return s_best - dk, 2.0 * dk, s_best, g_best


def zoom_levels(ip, j, n_guards: int, lo, width, frac):
    """Every level of :func:`confirm_grazing`'s zoom in one graph (the region ``compile=True`` compiles).

    A level after the first is applied only while some candidate is unconfirmed (its best sample not
    above ``_GRAZE_TOL``): the eager loop's stopping rule. ``j`` ``(R S,)`` is the guard column of
    every sample (every guard from one flow evaluation, then the sample's: one graph for all
    columns). Returns the best sample ``(s_best, g_best)`` ``(R,)`` of each candidate.
    """
    lo, width, s_best, g_best = _zoom_level(ip, j, n_guards, lo, width, frac, None, None)
    for _ in range(_ZOOM_LEVELS - 1):
        cont = ~(g_best > _GRAZE_TOL).all()
        lo1, width1, s1, g1 = _zoom_level(ip, j, n_guards, lo, width, frac, s_best, g_best)
        lo, width = torch.where(cont, lo1, lo), torch.where(cont, width1, width)
        s_best, g_best = torch.where(cont, s1, s_best), torch.where(cont, g1, g_best)
    return s_best, g_best


def _compiled_zoom():
    """:func:`zoom_levels` through :func:`torch.compile` (once per process, dynamic shapes)."""
    return compiled_once(zoom_levels)


def _evaluation(ctx, t, x, mode):
    return ctx.flow_guards(t, x, mode)


def compiled_evaluation(ctx, t, x, mode):
    """``ctx.flow_guards(t, x, mode)`` (guards ``(R, G)``, flow, :class:`Aux`, command) as one compiled graph.

    The event handling's evaluations at one state per row (the located crossing, the entry
    checks, the release) and the locator's bracket samples: at small batch one compiled call
    costs less than the flow's hundred-odd eager operations. Run without gradients (the
    simulator uses it only where nothing requires grad: one graph per profile type and size
    class, no backward). Compiled once per process (dynamic shapes).
    """
    with torch.no_grad():
        return _compiled_evaluation()(ctx, t, x, mode)


def _compiled_evaluation():
    """``ctx.flow_guards`` through :func:`torch.compile` (once per process, dynamic shapes)."""
    return compiled_once(_evaluation)


def _reset(ctx, j, t, x, aux, mode):
    u = ctx.command(t)
    new_mode, new_x, via = ctx.model.transition(j, t, x, u, aux, ctx.p, mode)
    return u, new_mode, new_x, via, ctx.flow_guards(t, new_x, new_mode)


def compiled_reset(ctx, j, t, x, aux, mode):
    """The reset of guard ``j`` at the located crossings and the evaluation after it, as one compiled graph.

    Rows are the event rows (``ctx`` indexed to them): ``t`` ``(R,)``, ``x`` ``(R, n_state)`` and
    ``aux`` the located state and its :class:`Aux`, ``mode`` the old modes. Returns the clipped
    command at ``t``, ``model.transition``'s ``(new_mode, new_x, via)`` and
    ``ctx.flow_guards(t, new_x, new_mode)`` (the entry checks' first evaluation). Without
    gradients, as :func:`compiled_evaluation`.
    """
    with torch.no_grad():
        return _compiled_reset()(ctx, j, t, x, aux, mode)


def _compiled_reset():
    """The reset and evaluation of :func:`compiled_reset` through :func:`torch.compile` (once per process)."""
    return compiled_once(_reset)


def confirm_grazing(ctx, t, h, x0, f0, x1, f1, mode, g1, crossed, candidates, compiled: bool = False):
    """Turn confirmed grazing candidates into crossings bracketed by ``[0, s_max]``.

    For each candidate (row, guard) the interpolant's guard is sampled at ``_SCAN_POINTS`` interior
    fractions, then (up to ``_ZOOM_LEVELS`` levels) at as many between the neighbours of the
    largest sample so far, each level one evaluation of all its samples; a sample above
    ``_GRAZE_TOL`` (a guard that stays at zero to round-off, e.g. ``theta0 - theta`` of a leg
    that barely moves, is not a crossing) is a crossing of the guard in ``[0, s_max]``, ``s_max``
    the largest sample's fraction (the first crossing lies before any positive sample, so that
    any of them ends a bracket of it). The zoom stops once every candidate is confirmed. With
    ``compiled`` the levels run as one graph through :func:`torch.compile` (:func:`zoom_levels`)
    for up to ``_COMPILED_MAX_ZOOM`` candidates of a column.

    Returns
    -------
    crossed : (B, G) bool
        ``crossed`` with the confirmed candidates added.
    s_hi, g_hi : (B, G)
        Upper end of each crossing's bracket (1, or ``s_max``) and the guard's value there.
    """
    B, G = crossed.shape
    s_hi = torch.ones_like(g1)
    g_hi = g1.detach().clone()
    crossed = crossed.clone()
    with torch.no_grad():
        todo = candidates & ~crossed
        for j, any_j in enumerate(todo.any(dim=0).tolist()):   # one host sync for every column
            if not any_j:
                continue
            cand = todo[:, j]
            rows = cand.nonzero().squeeze(1)
            R = rows.numel()
            # every sample of a level in one evaluation: the rows repeated, one fraction each
            ip = _StepInterpolant(ctx, rows.repeat_interleave(_SCAN_POINTS), t, h, x0, f0, x1, f1, mode)
            frac = torch.arange(1, _SCAN_POINTS + 1, dtype=t.dtype, device=t.device) / (_SCAN_POINTS + 1)
            lo, width = torch.zeros(R, dtype=t.dtype, device=t.device), torch.ones(R, dtype=t.dtype, device=t.device)
            if compiled and R <= _COMPILED_MAX_ZOOM:
                s_best, g_best = _compiled_zoom()(ip, torch.full((R * _SCAN_POINTS,), j, device=t.device), G, lo,
                                                  width, frac)
            else:
                s_best = g_best = None
                for _ in range(_ZOOM_LEVELS):
                    lo, width, s_best, g_best = _zoom_level(ip, j, G, lo, width, frac, s_best, g_best)
                    if bool((g_best > _GRAZE_TOL).all()):
                        break   # every candidate confirmed: a positive sample is a bracket's end as good as the maximum
            hit = g_best > _GRAZE_TOL
            if not bool(hit.any()):
                continue
            r = rows[hit]
            crossed[r, j] = True
            s_hi[r, j] = s_best[hit]
            g_hi[r, j] = g_best[hit]
    return crossed, s_hi, g_hi


def _illinois_iteration(ip, j, n_guards: int, a, b, ga, gb, side):
    """One Illinois (modified regula falsi) iteration on the brackets ``[a, b]`` of every pair, ``(P,)`` each.

    ``ga < 0 <= gb`` are the guard's values at the ends; ``side`` is the end replaced last (``1``:
    ``b``, ``-1``: ``a``, ``0``: none yet). Returns the new ``(a, b, ga, gb, side)`` and the
    guard at the new point.
    """
    denom = gb - ga
    s = torch.where(denom > 0, (a * gb - b * ga) / torch.where(denom > 0, denom, torch.ones_like(denom)), 0.5 * (a + b))
    s = torch.where((s <= a) | (s >= b), 0.5 * (a + b), s)
    gs = ip.guard(s, j, n_guards)
    fire = gs >= 0
    # Illinois: halve the retained end's value when the same end is kept twice
    ga = torch.where(fire & (side == 1), 0.5 * ga, ga)
    gb = torch.where(~fire & (side == -1), 0.5 * gb, gb)
    b, gb = torch.where(fire, s, b), torch.where(fire, gs, gb)
    a, ga = torch.where(fire, a, s), torch.where(fire, ga, gs)
    side = torch.where(fire, torch.ones_like(side), -torch.ones_like(side))
    return a, b, ga, gb, side, gs


def illinois_block(ip, j, n_guards: int, a, b, ga, gb, side, cont, n: int = 0):
    """``n`` (default ``_ILLINOIS_BLOCK``) gated Illinois iterations: the region ``compile=True`` compiles.

    An iteration is applied only while ``cont`` (0-d bool) holds, and ``cont`` then becomes
    whether any pair is unconverged (bracket wider than ``_S_TOL`` and the new guard value not 0):
    the eager loop's stopping rule, so that the blocks take the eager loop's iterations. ``j``
    ``(P,)`` are the pairs' guard columns (every guard from one flow evaluation, then each pair's:
    one graph for all columns). Returns ``(a, b, ga, gb, side, cont)``.
    """
    for _ in range(n or _ILLINOIS_BLOCK):
        a1, b1, ga1, gb1, side1, gs = _illinois_iteration(ip, j, n_guards, a, b, ga, gb, side)
        a, b = torch.where(cont, a1, a), torch.where(cont, b1, b)
        ga, gb, side = torch.where(cont, ga1, ga), torch.where(cont, gb1, gb), torch.where(cont, side1, side)
        cont = cont & ((b1 - a1 > _S_TOL) & (gs != 0)).any()
    return a, b, ga, gb, side, cont


def _compiled_illinois():
    """:func:`illinois_block` through :func:`torch.compile` (once per process, dynamic shapes)."""
    return compiled_once(illinois_block)


def locate(ctx, rows, t, h, x0, f0, x1, f1, mode, g0, g_hi, s_hi, crossed, compiled: bool = False):
    """Earliest guard crossing in the step for each of ``rows``.

    Each crossing of guard ``j`` is bracketed by ``[0, s_hi[:, j]]`` with the guard ``g0 < 0`` at 0
    and ``g_hi >= 0`` at ``s_hi`` (1 for an end crossing). Returns the step fraction ``s``
    (differentiable, IFT-refined), the guard index, the interpolated state and its :class:`Aux`,
    all restricted to ``rows``.

    All crossings (row, guard pairs) are searched together: one Illinois iteration evaluates each
    pair's guard at its own fraction (a single guard column by itself, several from one flow
    evaluation), so the search costs one loop whatever the number of guards that crossed; the
    earliest root of each row wins (the lowest column on a tie). With ``compiled`` the iterations
    run in blocks of ``_ILLINOIS_BLOCK`` through :func:`torch.compile` (:func:`illinois_block`):
    one call instead of as many flow evaluations and host syncs (up to ``_COMPILED_MAX_PAIRS``
    pairs; beyond, the iterations' arithmetic dominates and the eager loop skips more of it).
    """
    ip = _StepInterpolant(ctx, rows, t, h, x0, f0, x1, f1, mode)
    sub = ip.sub
    R, G = crossed[rows].shape
    cr = crossed[rows]
    dev, dt_ = t.device, t.dtype

    # gradients wanted? then the located time gets an IFT (Newton) step carried by autograd
    need_grad = torch.is_grad_enabled() and sub.evaluation is None and (   # (set only where nothing requires grad)
        any(v.requires_grad for v in (ip.x0, ip.f0, ip.x1, ip.f1, ip.t0, ip.h)) or sub.p.requires_grad())
    with torch.no_grad():
        pr, pj = cr.nonzero(as_tuple=True)                       # the crossings: (P,) rows and columns
        cols = torch.unique(pj).tolist()
        one_col = len(cols) == 1
        jarg = cols[0] if one_col else pj
        # pairs come row-major and every row has one: as many pairs as rows is one pair per row
        pip = ip if pr.numel() == R else _StepInterpolant(ctx, rows[pr], t, h, x0, f0, x1, f1, mode)
        a = torch.zeros(pr.shape, dtype=dt_, device=dev)
        b = s_hi[rows][pr, pj].detach().clone()
        ga, gb = g0[rows][pr, pj].detach().clone(), g_hi[rows][pr, pj].detach().clone()
        # one evaluation at _BRACKET_POINTS interior fractions of every bracket: the first sample
        # at or above zero and the one before it bracket the earliest crossing the samples show,
        # and Illinois starts from a bracket (_BRACKET_POINTS + 1) times narrower
        S = _BRACKET_POINTS
        frac = torch.arange(1, S + 1, dtype=dt_, device=dev) / (S + 1)
        grid = a[:, None] + (b - a)[:, None] * frac                                           # (P, S)
        gip = _StepInterpolant(ctx, rows[pr].repeat_interleave(S), t, h, x0, f0, x1, f1, mode)
        vals = gip.guard_samples(grid.reshape(-1), jarg if one_col else pj.repeat_interleave(S), G).view(-1, S)
        ext_s, ext_g = torch.cat([a[:, None], grid, b[:, None]], 1), torch.cat([ga[:, None], vals, gb[:, None]], 1)
        fires = ext_g >= 0
        fires[:, 0], fires[:, -1] = False, True
        k = fires.to(torch.int8).argmax(dim=1, keepdim=True)                                  # first firing sample
        a, ga = ext_s.gather(1, k - 1).squeeze(1), ext_g.gather(1, k - 1).squeeze(1)
        b, gb = ext_s.gather(1, k).squeeze(1), ext_g.gather(1, k).squeeze(1)
        side = torch.zeros(pr.shape, dtype=torch.long, device=dev)
        if compiled and pr.numel() <= _COMPILED_MAX_PAIRS:
            # blocks of _ILLINOIS_BLOCK iterations in one graph, each applied while the previous one
            # left a pair unconverged (the eager loop's stopping rule, tested in the graph)
            block, cont = _compiled_illinois(), torch.ones((), dtype=torch.bool, device=dev)
            jt = pj if not one_col else torch.full_like(pj, cols[0])
            for _ in range(_ILLINOIS_ITERS // _ILLINOIS_BLOCK):
                a, b, ga, gb, side, cont = block(pip, jt, G, a, b, ga, gb, side, cont)
                if not bool(cont):
                    break
        else:
            for _ in range(_ILLINOIS_ITERS):
                a, b, ga, gb, side, gs = _illinois_iteration(pip, jarg, G, a, b, ga, gb, side)
                if not bool(((b - a > _S_TOL) & (gs != 0)).any()):
                    break
        # dg/ds by a central difference on the (smooth) interpolant, for the IFT step below;
        # the final bracket is too narrow to give it (its ends differ by round-off only)
        if need_grad:
            slope = (pip.guard(b + _SLOPE_DS, jarg, G) - pip.guard(b - _SLOPE_DS, jarg, G)) / (2 * _SLOPE_DS)
        else:
            slope = torch.ones_like(b)
        # the earliest root per row, the lowest column among equal roots
        s_best = torch.full((R,), math.inf, dtype=dt_, device=dev).scatter_reduce(0, pr, b, reduce="amin")
        key = torch.where(b == s_best[pr], pj, torch.full_like(pj, G))
        j_best = torch.full((R,), G, dtype=torch.long, device=dev).scatter_reduce(0, pr, key, reduce="amin")
        win = key == j_best[pr]
        slope_best = torch.ones(R, dtype=dt_, device=dev).index_put((pr[win],), slope[win])
        j_best = j_best.clamp(max=G - 1)
    if need_grad:
        # one Newton step with the graph: value unchanged to round-off, gradient = IFT
        g_val = ip.guard(s_best, cols[0], G) if one_col else ip.guard(s_best, j_best, G)
        slope_ok = torch.isfinite(slope_best) & (slope_best.abs() > 0)
        corr = torch.where(slope_ok, g_val / torch.where(slope_ok, slope_best, torch.ones_like(slope_best)),
                           torch.zeros_like(g_val))
        s = (s_best - corr).clamp(0.0, 1.0)
    else:
        s = s_best
    xs = ip.state(s)
    _, aux, _ = sub.evaluate(ip.t0 + s * ip.h, xs, ip.mode)
    return s, j_best, xs, aux


def first_time_above(ctx, level: torch.Tensor, t_from: torch.Tensor, t_end: float) -> torch.Tensor:
    """Earliest ``t >= t_from`` (up to ``t_end``) with the clipped command ``> level`` (``inf`` if none), ``(R,)``.

    Walks the profile's smooth pieces (between breakpoints) with its ``next_crossing``; the
    located time gets one Newton step with the graph (differentiable where the crossing is
    transversal).
    """
    prof = ctx.profile
    inf = torch.full_like(t_from, math.inf)
    with torch.no_grad():
        lev = level.detach()
        now = ctx.command(t_from) > lev
        out = torch.where(now, t_from, inf)
        todo = ~now & torch.isfinite(lev) & (lev < ctx.hi.expand_as(lev))
        tt = t_from.detach().clone()
        for _ in range(_SCAN_ITERS):
            if not bool(todo.any()):
                break
            tb = prof.next_breakpoint(tt)
            tc = prof.next_crossing(lev, tt)
            hit = todo & torch.isfinite(tc) & (tc <= tb) & (tc <= t_end)
            out = torch.where(hit, tc, out)
            todo = todo & ~hit
            tb_c = torch.where(torch.isfinite(tb), tb, tt)
            at_b = todo & torch.isfinite(tb) & (tb <= t_end) & (ctx.command(tb_c) > lev)
            out = torch.where(at_b, tb_c, out)
            todo = todo & ~at_b & torch.isfinite(tb) & (tb < t_end)
            tt = torch.where(todo, tb_c, tt)
    # one Newton step on u(t) - level with the graph (slope by a central difference)
    ok = torch.isfinite(out) & ~now
    if torch.is_grad_enabled() and bool(ok.any()):
        ts = torch.where(ok, out, t_from)
        with torch.no_grad():
            eps = 1e-7
            slope = (ctx.command(ts + eps) - ctx.command(ts - eps)) / (2 * eps)
        good = ok & (slope > 0)
        corr = (ctx.command(ts) - level) / torch.where(good, slope, torch.ones_like(slope))
        out = torch.where(good, ts - corr, out)
    return out


def release_time(ctx, t: torch.Tensor, x: torch.Tensor, t_end: float):
    """First ``t' >= t`` at which the clipped command leaves the model's hold band, and the mode entered.

    Down: the command drops below ``model.release_level`` (the leg extends: ``model.release_mode``).
    Up: it rises above ``model.release_up_level`` (finite for a leg held mid-stroke: the rotor pulls
    it back, ``model.release_up_mode``). Returns ``(t_release (B,), mode (B,))``, ``inf`` where never.
    """
    model = ctx.model
    level = torch.as_tensor(model.release_level(x, ctx.p), dtype=t.dtype, device=t.device).expand_as(t)
    lo, hi = ctx.lo.expand_as(t), ctx.hi.expand_as(t)
    t_raw = ctx.profile.first_time_below(torch.where(level > hi, hi, level), t)
    inf = torch.full_like(t, math.inf)
    t_down = torch.where(level > hi, t, torch.where(level <= lo, inf, t_raw))
    mode = torch.full(t.shape, model.release_mode, dtype=torch.long, device=t.device)
    up = torch.as_tensor(model.release_up_level(x, ctx.p), dtype=t.dtype, device=t.device).expand_as(t)
    cand = torch.isfinite(up) & (up < hi) & torch.isfinite(t)
    if not bool(cand.any()):
        return t_down, mode
    r = cand.nonzero().squeeze(1)
    t_up = inf.index_put((r,), first_time_above(ctx.index(r), up[r], t[r], t_end))
    use_up = t_up < t_down
    return torch.where(use_up, t_up, t_down), torch.where(use_up, torch.full_like(mode, model.release_up_mode), mode)


def entry_checks(ctx, t, x, mode, rows, log, passes: int = 4, evaluation: bool = False, first_eval=None):
    """Fire guards that already hold (``g > 0``) on entry to a new mode (e.g. slack at release).

    Works on the rows of the boolean mask ``rows`` only; ``log(rows, modes, times)`` records the
    public states entered. Returns the new ``(x, mode)``; with ``evaluation`` also the first pass's
    ``ctx.index(r).guards(t[r], x[r], mode[r])`` for the rows ``r`` of the mask (guards, flow,
    :class:`Aux`, command at the returned state) where no guard fired, else None. ``first_eval``:
    that evaluation already computed (at ``x``, ``mode`` of the mask's rows, in their order).
    """
    model = ctx.model
    r = rows.nonzero().squeeze(1)
    first = None
    for k_pass in range(passes):
        if r.numel() == 0:
            break
        sub = ctx.index(r)
        tr, xr, mr = t[r], x[r], mode[r]
        g, xdot, aux, u = first_eval if (k_pass == 0 and first_eval is not None) else sub.guards(tr, xr, mr)
        fire = (g > 0) & (mr != model.POST)[:, None] & (mr != model.PRE)[:, None]
        hit = fire.any(dim=1)
        if not bool(hit.any()):
            if k_pass == 0:
                first = (g, xdot, aux, u)
            break
        k = hit.nonzero().squeeze(1)
        r = r[k]
        j = torch.argmax(fire[k].to(torch.int8), dim=1)
        new_m, new_x, via = model.transition(j, tr[k], xr[k], u[k], Aux(*(a[k] for a in aux)), sub.p.index(k), mr[k])
        via_full = torch.full_like(mode, -1).index_put((r,), via)
        sel = torch.zeros_like(rows)
        sel[r] = True
        mode = mode.index_put((r,), new_m)
        x = x.index_put((r,), new_x)
        log(sel & (via_full >= 0), via_full, t)
        log(sel, mode, t)
    return (x, mode, first) if evaluation else (x, mode)
