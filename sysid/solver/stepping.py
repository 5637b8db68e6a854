"""One fixed step of every active row of :func:`sysid.solver.simulator.simulate` (the hot path).

:func:`step_rows` advances the rows by one explicit Runge-Kutta step (cut at the profile's
breakpoints, the command's kinks, the horizon and the model's step limit), evaluates the flow and
the guards at the step's end, and flags the guards that crossed (end values) or may have crossed
and recrossed inside the step (the guards at the midpoint stage). It is the region that
``simulate(..., compile=True)`` runs through :func:`torch.compile` (:func:`step_function`), and,
several at a time, as :func:`step_chunk` (:func:`chunk_function`): a compiled call has a fixed
cost (guards, wrapper) well above a step's arithmetic at small batch.

In the eager loop a :class:`ModePlan` carries what depends on the rows' modes alone, built once
per mode vector (modes change only at events): which guards any row activates (the others are not
evaluated) and the model's step limit. At batch 1 a step's cost is its number of tensor
operations, so the step also evaluates the command once per distinct stage time.
"""

from __future__ import annotations

import math

import torch

from sysid.model.hybrid import AbstractHybridModel
from sysid.solver.events import compiled_once, grazing_candidates

__all__ = ["step_rows", "step_chunk", "ModePlan", "step_function", "chunk_function", "CHUNK_STEPS",
           "EAGER_CHUNK_STEPS", "SINGLE_CHUNK_STEPS", "ROUND_STEPS",
           "ROUND_WASTE"]

#: steps one call of :func:`step_chunk` takes at most (compiled: one graph of that many steps)
CHUNK_STEPS = 4
#: the same at batch 1 (compiled): there a call's fixed cost is most of a chunk's time
SINGLE_CHUNK_STEPS = 8
#: the same in the eager loop (no graph to grow: the chunk ends when no row steps)
EAGER_CHUNK_STEPS = 16
#: steps of chunks (several calls) the loop takes before it handles the events of the rows that
#: stopped meanwhile: the event handling is a fixed cost per round, whatever the number of rows
ROUND_STEPS = 32
#: ... as long as the waiting rows' share of the chunks (a chunk computes every row) stays below
#: this many row-steps per round (about one event round's cost at small batch; at large batch the
#: chunks' arithmetic dominates and the rounds end early)
ROUND_WASTE = 16384


def _tensor(v, ref: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(v, dtype=ref.dtype, device=ref.device)


def step_rows(model, stepper, ctx, t, x, k1, g0, mode, active, t_end: float, dt: float, plan=None):
    """One step of every active row (the hot path; compiled as one graph with ``compile=True``).

    The step ends at ``dt``, the profile's next breakpoint, a kink of the clipped command, the
    horizon, or the model's stability limit, whichever comes first. Returns the end state,
    time, step, flow, :class:`Aux`, command and guards at the end, the rows x guards that
    crossed during the step, and those that may have crossed and recrossed inside it
    (:func:`sysid.solver.events.grazing_candidates`, from the guards at the step's midpoint: no
    extra flow evaluation).

    ``plan`` (eager only, :class:`ModePlan`) holds what depends on the rows' modes alone (the
    stability limit, which guards any row activates), computed once per mode vector; without it
    (the compiled graph) they are computed here. The command is evaluated once per distinct stage
    time: both RK4 midpoint stages share it, and the flow at the step's end reuses the last stage's.
    """
    profile, p = ctx.profile, ctx.p
    h = torch.minimum(profile.next_breakpoint(t) - t, (t_end - t).clamp(max=dt))
    for lim in ctx.finite_limits:  # kinks of the clipped command
        h = torch.minimum(h, profile.next_crossing(lim, t) - t)
    h_max = _tensor(model.max_step(x, mode, p), t) if plan is None else plan.h_max
    if h_max is not None:
        h = torch.minimum(h, h_max.expand_as(h))
    h = torch.where(active, h.clamp(min=0.0), 0.0)
    stages = []

    def vf(tt, xx):  # the frozen-mode vector field; keeps each stage for the midpoint guards
        u = next((st_[2] for st_ in stages if st_[0] is tt), None)
        if u is None:
            u = ctx.command(tt)
        xdot, aux = model.flow(tt, xx, u, p, mode)
        stages.append((tt, xx, u, aux))
        return xdot

    x1 = model.project(stepper.step(vf, t, x, h, k1), mode, p)
    end = stepper.end_stage
    if end is not None and end < len(stages):
        t1, u1 = stages[end][0], stages[end][2]    # t1 = t + h, as the stage computed it
    else:
        t1 = t + h
        u1 = ctx.command(t1)
    f1, aux1 = model.flow(t1, x1, u1, p, mode)
    g1 = model.guards(t1, x1, u1, aux1, p, mode) if plan is None else plan.guards(t1, x1, u1, aux1, p, mode)
    # a guard fires when it crosses from < 0 to >= 0, or leaves 0 upward (e.g. a gap that is
    # exactly closed on entry and closes further)
    crossed = (((g0 < 0) & (g1 >= 0)) | ((g0 == 0) & (g1 > 0))) & active[:, None]
    mid = stepper.mid_stage
    if mid is not None and mid < len(stages) and (plan is None or plan.stage_cols):
        # the guards at the midpoint: state guards on the step's Hermite interpolant (s = 1/2, the
        # curve events are located on), those that read Aux from the midpoint stage's flow
        tm, _, um, auxm = stages[mid]
        xm = 0.5 * (x + x1) + (0.125 * h)[:, None] * (k1 - f1)
        if plan is None:
            gm = model.stage_guards(tm, xm, um, auxm, p, mode)
        else:
            gm = plan.guards(tm, xm, um, auxm, p, mode, stage=True)
        grazing = grazing_candidates(g0, gm, g1)
    else:
        grazing = torch.zeros_like(crossed)
    return x1, t1, h, f1, aux1, u1, g1, crossed, grazing


def step_chunk(model, stepper, ctx, t, x, k1, g0, aux, u, peak_T, min_T, mode, active, t_end: float, dt: float,
               n: int = CHUNK_STEPS, plan=None):
    """Up to ``n`` consecutive steps of every active row, each row stopping before its first eventful step.

    A step is *accepted* for a row when :func:`step_rows` reports no crossing and no grazing
    candidate for it and its end is finite; the row then moves to the step's end (state, time,
    flow, :class:`Aux`, command, guards) and its tension extremes ``peak_T``/``min_T`` ``(B,)``
    [N] take the end's tension. At the first step that is not accepted the row stops where it
    is, at that step's start, for the caller to take that step itself (event location, reset,
    or a failed row's bookkeeping): every row's sequence of steps is the one step-by-step
    stepping gives, since a row's step depends on its own state only.

    ``n`` steps are one graph with ``compile=True`` (one call instead of ``n``: at small batch a
    compiled call's fixed cost exceeds the step's arithmetic). Eager (``plan``, the rows'
    :class:`ModePlan`: modes do not change inside a chunk), the chunk ends as soon as no row
    steps any more (one host sync per step, in place of the plain loop's several).

    Returns ``(t, x, k1, g0, aux, u, peak_T, min_T, flags, stopped)``; ``flags`` ``(3,)`` long:
    whether a row stopped at an eventful step, whether a rejected step had a non-finite end (its
    values are in the graph: the caller discards the chunk), the most steps any row accepted;
    ``stopped`` ``(B,)`` bool: the rows that stopped (a caller may go on with the others, another
    chunk, and take the stopped rows' eventful steps together afterwards).
    """
    go = active
    taken = torch.zeros_like(mode)
    stopped = torch.zeros_like(active)
    bad = torch.zeros_like(active)
    for _ in range(n):
        act = go & (t < t_end)
        if plan is not None and not bool(act.any()):
            break
        x1, t1, h, f1, aux1, u1, g1, crossed, grazing = step_rows(model, stepper, ctx, t, x, k1, g0, mode, act,
                                                                  t_end, dt, plan)
        finite = torch.isfinite(x1.sum(dim=1) + f1.sum(dim=1) + t1)
        ok = act & ~(crossed | grazing).any(dim=1) & finite
        stop = act & ~ok
        stopped = stopped | stop
        bad = bad | (act & ~finite)
        go = go & ~stop
        t = torch.where(ok, t1, t)
        x = torch.where(ok[:, None], x1, x)
        k1 = torch.where(ok[:, None], f1, k1)
        g0 = torch.where(ok[:, None], g1, g0)
        u = torch.where(ok, u1, u)
        aux = type(aux)(*(torch.where(ok, a1, a0) for a1, a0 in zip(aux1, aux)))
        peak_T = torch.where(ok, torch.maximum(peak_T, aux1.tension), peak_T)
        min_T = torch.where(ok, torch.minimum(min_T, aux1.tension), min_T)
        taken = taken + ok.long()
    flags = torch.stack([stopped.any().long(), bad.any().long(), taken.max()])
    return t, x, k1, g0, aux, u, peak_T, min_T, flags, stopped


class ModePlan:
    """What one step needs that depends on the rows' modes (and the parameters) alone (eager loop).

    Built once per mode vector (modes change only at events): the guards' activity ``act``
    ``(B, G)`` (bool), the guard columns that any row activates (``cols``) and those of them that
    can graze (``stage_cols``), the model's step limit ``h_max`` (``(B,)`` [s], None where it is
    ``inf`` for every row), and which rows move (``moving``: neither ``pre`` nor ``post``).
    Guards no row activates are not evaluated (they are ``-1`` throughout).
    """

    def __init__(self, model: AbstractHybridModel, mode: torch.Tensor, x: torch.Tensor, p):
        self.model, self.mode = model, mode
        self.act = model._active_table(mode.device)[mode]
        used = self.act.any(dim=0).tolist()
        specs = model.guard_specs
        self.cols = [j for j, on in enumerate(used) if on]
        self.stage_cols = [j for j in self.cols if specs[j].can_graze]
        # a model that redefines guards() (e.g. a learned force in the guards' command) is asked itself
        self.own_guards = type(model).guards is not AbstractHybridModel.guards
        self.own_stage_guards = type(model).stage_guards is not AbstractHybridModel.stage_guards
        lim = model.max_step(x, mode, p)
        if isinstance(lim, torch.Tensor):
            self.h_max = None if bool(torch.isinf(lim).all()) else lim.to(x.dtype)
        else:
            self.h_max = None if math.isinf(lim) else torch.tensor(float(lim), dtype=x.dtype, device=x.device)
        self.moving = (mode != model.PRE) & (mode != model.POST)
        self.neg = torch.full(mode.shape, -1.0, dtype=x.dtype, device=x.device)

    def guards(self, t, x, u, aux, p, mode, stage: bool = False) -> torch.Tensor:
        """Guard values ``(B, G)`` (``-1`` where inactive; at a stage only the grazing ones, as
        :meth:`AbstractHybridModel.stage_guards`)."""
        if stage and self.own_stage_guards:
            return self.model.stage_guards(t, x, u, aux, p, mode)
        if self.own_guards and not stage:
            return self.model.guards(t, x, u, aux, p, mode)
        specs = self.model.guard_specs
        vals = [self.neg] * len(specs)
        for j in (self.stage_cols if stage else self.cols):
            vals[j] = specs[j].fn(t, x, u, aux, p, mode).expand(self.neg.shape)
        return torch.where(self.act, torch.stack(vals, dim=1), -1.0)


def _maybe_compiled(fn, compile: bool):
    """``fn``, or its ``torch.compile`` d version (:func:`sysid.solver.events.compiled_once`)."""
    return compiled_once(fn) if compile else fn


def step_function(compile: bool):
    """The eager step, or its ``torch.compile`` d version (compiled once per process, dynamic shapes)."""
    return _maybe_compiled(step_rows, compile)


def chunk_function(compile: bool):
    """The ``torch.compile`` d :func:`step_chunk` (compiled once per process, dynamic shapes), or the eager one."""
    return _maybe_compiled(step_chunk, compile)
