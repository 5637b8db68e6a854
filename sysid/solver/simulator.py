"""Batched, differentiable event-driven simulation of a hybrid catapult model.

:func:`simulate` advances a batch of ``B`` command profiles (and optionally ``B`` parameter
sets: any parameter may be a tensor of shape ``(B,)``) through the hybrid states of a model
(:mod:`sysid.model.simple`, :mod:`sysid.model.rotor`) with a fixed-step explicit Runge-Kutta method and
per-row time, so that each row steps from its own release instant.

Event handling (the torchdiffeq/diffrax pattern: flow + signed guard + reset; the location itself
is :mod:`sysid.solver.events`):

* ``pre`` is jumped over exactly: the release time is the profile's exact first exit of the
  model's hold band (:func:`sysid.solver.events.release_time`).
* steps end on the profile's breakpoints (knot times, ``t_d``) so that the piecewise-smooth
  command never degrades the step's order;
* after each step every active guard is compared at both ends, and at the step's midpoint stage
  for crossings that rise through zero and back within the step; a crossing is located on the
  cubic Hermite interpolant of the step, the earliest per row wins, and the model's reset is
  applied at the interpolated crossing state (gradients of event times follow the implicit
  function theorem).

Failed rows (a non-finite state, more than ``max_events`` transitions, the step limit): with
``throw=False`` a failed row is frozen at its last finite state (later dense points ``valid=False``)
and reported with status ``"failed"`` and a reason (:attr:`SimResult.failure`). So that it cannot
poison the other rows' gradients (``0 * NaN`` in a batched backward), the iteration in which a row
went non-finite is run again with that row restarted from the iteration's start, its state
detached and its parameters replaced by a healthy row's (detached): nothing non-finite of it is
left in the graph.

The step itself (the region ``compile=True`` compiles) is :mod:`sysid.solver.stepping`. The loop
advances in rounds of chunks (:func:`sysid.solver.stepping.step_chunk`: up to ``CHUNK_STEPS`` steps
per compiled call, ``SINGLE_CHUNK_STEPS`` at batch 1, ``EAGER_CHUNK_STEPS`` eager at batch 2 or
more, each row stopping before its first step with a crossing, a grazing candidate or a
non-finite end): compiled, the rows that have not stopped go on in further chunks, up to
``ROUND_STEPS`` steps (fewer where the waiting rows' share of the chunks' arithmetic exceeds
``ROUND_WASTE`` row-steps), while the stopped rows wait at their eventful step; then one step of
every active row takes those steps together, with the event handling below (a fixed cost per
round, whatever the number of rows in it). A chunk that met a non-finite end is discarded (the single step then
fails that row as above). Every row's sequence of steps is the step-by-step one; the dense output
is recorded step by step (no chunks). With ``compile=True`` the event location's iterations are
compiled regions too (:func:`sysid.solver.events.illinois_block`,
:func:`sysid.solver.events.zoom_levels`), and, where nothing requires grad, so are the event
handling's flow and guard evaluations (the located state, the locator's bracket samples, the entry
checks: :func:`sysid.solver.events.compiled_evaluation`) and each event's reset with the entry
checks' first evaluation after it (:func:`sysid.solver.events.compiled_reset`): at batch 1 one
compiled call costs less than the flow's eager operations. In the
eager loop, parameter fields that are plain numbers stay Python floats (products of parameters are
then not tensor operations), and the loop asks about rows in ``pre`` only after an event (rows
enter ``pre`` only there) and tests finiteness on one sum over the batch before looking per row:
at batch 1 a launch's cost is its number of tensor operations.

Everything is batch-first torch (float64 by default) and device-agnostic.

This module is over 600 lines: the loop, its failure handling (snapshot, restart) and the event
bookkeeping share the loop's per-row state and closures; split, each part would take all of it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from sysid._errors import SimulationError
from sysid.model.hybrid import AbstractHybridModel, Aux
from sysid.model.params import CatapultParams
from sysid.model.profiles import AbstractProfile, require_float64
from sysid.solver.events import compiled_evaluation, compiled_reset, confirm_grazing, entry_checks, locate, release_time
from sysid.solver.integrators import RK4, AbstractStepper
from sysid.solver.stepping import (CHUNK_STEPS, EAGER_CHUNK_STEPS, ROUND_STEPS, ROUND_WASTE, SINGLE_CHUNK_STEPS,
                                   ModePlan, chunk_function, step_function, step_rows)

__all__ = ["simulate", "SimResult", "Trajectory", "DEFAULT_DT", "DEFAULT_T_END", "STATUSES"]

DEFAULT_DT = 1e-3     # s, nominal step (5 steps per 5 ms knot interval; see tests/test_reference.py)
DEFAULT_T_END = 0.5   # s, simulation horizon
#: per-row outcomes of :func:`simulate` (:attr:`SimResult.status`)
STATUSES = ("launched", "not_launched", "failed")


@dataclass(frozen=True)
class Trajectory:
    """Dense output: one column per recorded point, rows are the batch.

    Attributes (all ``(B, N)`` unless noted): ``t`` [s], ``x`` ``(B, N, n_state)``,
    ``command`` (clipped commanded force [N]), ``tension`` [N], ``delivered`` [N],
    ``mode`` (internal mode index), ``valid`` (bool: the column is a new point of that row),
    ``failed`` ``(B,)`` (bool, or None: the row failed; its points end at the failure).

    A row's valid points are in time order. A hybrid transition located inside a step is two
    points at the same time: first the state *before* the jump (the old mode, its tension),
    then the reset state (the new mode). The launch rate is the first of the two (a re-tension
    impact changes ``theta_dot``); sampling after an event wants the second. Invalid columns of
    a row repeat its latest point (same time).
    """

    t: torch.Tensor
    x: torch.Tensor
    command: torch.Tensor
    tension: torch.Tensor
    delivered: torch.Tensor
    mode: torch.Tensor
    valid: torch.Tensor
    state_names: tuple[str, ...]
    public_names: tuple[str, ...]
    failed: Optional[torch.Tensor] = None

    def row(self, i: int) -> dict[str, np.ndarray]:
        """Numpy columns of row ``i`` (valid points only): ``t``, states, forces, ``state``."""
        v = self.valid[i].cpu().numpy()
        out = {"t": self.t[i].detach().cpu().numpy()[v]}
        xs = self.x[i].detach().cpu().numpy()[v]
        for k, name in enumerate(self.state_names):
            out[name] = xs[:, k]
        out["command"] = self.command[i].detach().cpu().numpy()[v]
        out["tension"] = self.tension[i].detach().cpu().numpy()[v]
        out["delivered"] = self.delivered[i].detach().cpu().numpy()[v]
        out["state"] = np.array([self.public_names[m] for m in self.mode[i].cpu().numpy()[v]])
        return out


@dataclass(frozen=True)
class SimResult:
    """Per-trajectory outcome of :func:`simulate` (tensors of shape ``(B,)``).

    ``t_launch`` [s], ``omega_launch`` [rad/s], ``theta_launch`` [rad] are NaN where the row
    did not launch before ``t_end`` (or failed). ``omega_launch`` is the rate just before the
    launch event (``theta_dot^-``). ``peak_tension``/``min_tension`` [N] are over the moving
    phase (after release, up to launch). ``mode_log``/``mode_times`` ``(B, L)`` list the
    public states entered (index into ``public_names``, ``-1`` padding) with entry times.
    ``failed`` (bool) marks rows that failed (``launched`` is False there) and ``failure`` gives
    each row's reason (None where it did not fail); :attr:`status` combines the two.
    """

    model: str
    launched: torch.Tensor
    t_launch: torch.Tensor
    omega_launch: torch.Tensor
    theta_launch: torch.Tensor
    t_release: torch.Tensor
    peak_tension: torch.Tensor
    min_tension: torch.Tensor
    command_clipped: torch.Tensor
    mode_log: torch.Tensor
    mode_times: torch.Tensor
    public_names: tuple[str, ...]
    n_steps: int
    trajectory: Optional[Trajectory] = None
    failed: Optional[torch.Tensor] = None
    failure: tuple[Optional[str], ...] = ()

    def __post_init__(self):
        if self.failed is None:
            object.__setattr__(self, "failed", torch.zeros_like(self.launched, dtype=torch.bool))
        if not self.failure:
            object.__setattr__(self, "failure", (None,) * self.batch)

    @property
    def batch(self) -> int:
        return int(self.launched.shape[0])

    @property
    def status(self) -> tuple[str, ...]:
        """Per row: ``"launched"``, ``"not_launched"`` (no launch before ``t_end``) or ``"failed"``."""
        f, la = self.failed.tolist(), self.launched.tolist()
        return tuple("failed" if fi else "launched" if li else "not_launched" for fi, li in zip(f, la))

    def modes(self, i: int) -> list[tuple[str, float]]:
        """``[(state_name, t_enter_s), ...]`` of row ``i``."""
        out = []
        for m, tt in zip(self.mode_log[i].tolist(), self.mode_times[i].tolist()):
            if m < 0:
                break
            out.append((self.public_names[m], float(tt)))
        return out

    def summary(self, i: int = 0) -> dict[str, Any]:
        """JSON-ready dict of row ``i`` (the ``python -m sysid.simulate`` contract)."""
        def f(v):
            v = float(v[i].detach())
            return None if math.isnan(v) else v
        return {
            "model": self.model,
            "status": self.status[i],
            "failure": self.failure[i],
            "launched": bool(self.launched[i]),
            "t_launch_s": f(self.t_launch),
            "omega_launch_rad_s": f(self.omega_launch),
            "theta_launch_rad": f(self.theta_launch),
            "t_release_s": f(self.t_release),
            "modes": [[n, t] for n, t in self.modes(i)],
            "peak_tension_N": f(self.peak_tension),
            "min_tension_N": f(self.min_tension),
            "command_clipped": bool(self.command_clipped[i]),
        }


def _tensor(v, ref: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(v, dtype=ref.dtype, device=ref.device)


class _Ctx:
    """Per-call constants: model, parameters, profile and the clipped command."""

    def __init__(self, model: AbstractHybridModel, p: CatapultParams, profile: AbstractProfile, ref: torch.Tensor):
        self.model, self.p, self.profile = model, p, profile
        lo, hi = model.command_limits(p)
        self.lo, self.hi = _tensor(lo, ref), _tensor(hi, ref)
        self.finite_limits = [v for v in (self.lo, self.hi) if bool(torch.isfinite(v).all())]
        self.clip = True   # False once the profile is known to lie within [lo, hi] (the clip is then the identity)
        # the event handling's flow and guard evaluations through one compiled graph (compile=True
        # without gradients: sysid.solver.events.compiled_evaluation), or None: computed here
        self.evaluation = None

    def index(self, idx: torch.Tensor) -> "_Ctx":
        out = _Ctx.__new__(_Ctx)
        out.model, out.p, out.profile = self.model, self.p.index(idx), self.profile.index(idx)
        out.lo = self.lo[idx] if self.lo.dim() else self.lo
        out.hi = self.hi[idx] if self.hi.dim() else self.hi
        out.finite_limits = [v[idx] if v.dim() else v for v in self.finite_limits]
        out.clip = self.clip
        out.evaluation = self.evaluation
        return out

    def with_params(self, p: CatapultParams) -> "_Ctx":
        """The same context with the parameter set ``p`` (same kink rule for the clipped command)."""
        out = _Ctx(self.model, p, self.profile, self.lo)
        if not self.finite_limits:
            out.finite_limits = []
        out.clip = self.clip
        out.evaluation = self.evaluation
        return out

    def command(self, t: torch.Tensor) -> torch.Tensor:
        if not self.clip:
            return self.profile.value(t)
        return torch.minimum(torch.maximum(self.profile.value(t), self.lo), self.hi)

    def evaluate(self, t, x, mode):
        """Flow ``(R, n_state)``, :class:`Aux` and clipped command ``(R,)`` at ``(t, x)`` in each row's mode."""
        if self.evaluation is not None:
            _, xdot, aux, u = self.evaluation(self, t, x, mode)
            return xdot, aux, u
        u = self.command(t)
        xdot, aux = self.model.flow(t, x, u, self.p, mode)
        return xdot, aux, u

    def guards(self, t, x, mode):
        """Guards ``(R, G)`` and :meth:`evaluate`'s values at ``(t, x)`` (through ``evaluation`` where set)."""
        if self.evaluation is not None:
            return self.evaluation(self, t, x, mode)
        return self.flow_guards(t, x, mode)

    def flow_guards(self, t, x, mode):
        """:meth:`guards` computed here (the region :func:`sysid.solver.events.compiled_evaluation` compiles)."""
        u = self.command(t)
        xdot, aux = self.model.flow(t, x, u, self.p, mode)
        return self.model.guards(t, x, u, aux, self.p, mode), xdot, aux, u


class _State:
    """The loop's per-row tensors (replaced, never modified in place, so a copy of ``vars`` is a snapshot)."""
    def snapshot(self) -> dict:
        return dict(vars(self))

    def restore(self, snap: dict) -> None:
        vars(self).clear(), vars(self).update(snap)


def simulate(
    model: AbstractHybridModel,
    params: CatapultParams,
    profile: AbstractProfile,
    *,
    dt: float = DEFAULT_DT,
    t_end: float = DEFAULT_T_END,
    stepper: Optional[AbstractStepper] = None,
    dense: bool = False,
    max_events: int = 32,
    throw: bool = True,
    compile: bool = False,
) -> SimResult:
    """Simulate ``profile.batch`` launches of ``model``.

    Parameters
    ----------
    model
        :class:`sysid.model.simple.SimpleModel` or :class:`sysid.model.rotor.RotorModel`.
    params
        Parameter set; fields may be floats, 0-d tensors or ``(B,)`` tensors (one parameter
        set per row). Tensors that require grad receive gradients.
    profile
        Raw command profiles, ``B`` rows (their device sets the simulation's; their dtype
        must be ``torch.float64``, as must that of any floating-point tensor field of
        ``params``: the event tolerances are below float32 resolution).
    dt
        Nominal step [s]; steps also end on profile breakpoints and events.
    t_end
        Horizon [s]; rows not launched by then report ``launched = False``.
    stepper
        Fixed-step method (default :class:`sysid.solver.integrators.RK4`).
    dense
        Also return the :class:`Trajectory`.
    max_events
        Per-row limit on hybrid transitions (guards against chattering).
    throw
        Raise :class:`SimulationError` on the first row that fails (non-finite state, more than
        ``max_events`` transitions, the step limit); otherwise such rows are frozen and reported
        with status ``"failed"`` (module notes), and the other rows' results and gradients are
        those they have without them.
    compile
        Run the per-step hot path (step, flows, guards) through :func:`torch.compile` as one
        fused graph, several steps per call, and the event location's iterations as compiled
        regions (module notes). The first call per profile type and batch size 1 or more
        compiles (minutes on a small CPU); afterwards a launch is several times faster. Results
        equal the eager path to round-off (event times to the locator's tolerance).

    Returns
    -------
    SimResult

    Raises
    ------
    InputError
        The profile or a floating-point tensor field of ``params`` is not float64.
    SimulationError
        ``dt`` is not a positive number, or (with ``throw``) a row failed.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise SimulationError(f"simulate: dt must be a positive number, got {dt!r}")
    stepper = stepper or RK4()
    step_fn = step_function(compile)
    ref = _profile_ref(profile)
    require_float64(ref.dtype, "simulate: profile")
    _require_float64_params(params)
    B = profile.batch
    dev = ref.device
    p = params.as_tensors(dtype=ref.dtype, device=dev) if compile else _eager_params(params, ref.dtype, dev)
    ctx = _Ctx(model, p, profile, ref)
    POST, PRE = model.POST, model.PRE

    lo_raw, hi_raw = profile.bounds()
    clipped = (lo_raw < ctx.lo) | (hi_raw > ctx.hi)
    if not bool(clipped.any()):
        ctx.finite_limits = []  # the clipped command has no kinks beyond the profile's breakpoints
        # and equals the raw command where no value touches a limit (at a tie the clip splits its gradient)
        ctx.clip = not bool(((lo_raw > ctx.lo) & (hi_raw < ctx.hi)).all())
    if compile and not _requires_grad(model, p, profile):
        ctx.evaluation = compiled_evaluation
    cx = ctx                    # the context the loop runs with (failed rows' parameters replaced)

    nan = torch.full((B,), math.nan, dtype=ref.dtype, device=dev)
    yes = torch.ones(B, dtype=torch.bool, device=dev)
    public_idx = _public_index(model).to(dev)
    L = max_events + 4
    st = _State()
    st.t = torch.zeros(B, dtype=ref.dtype, device=dev)
    st.x = model.initial_state(p, B, ref.dtype, dev)
    st.mode = torch.full((B,), PRE, dtype=torch.long, device=dev)
    st.t_launch, st.om_launch, st.th_launch, st.t_release = nan.clone(), nan.clone(), nan.clone(), nan.clone()
    st.peak_T, st.min_T = torch.full_like(nan, -math.inf), torch.full_like(nan, math.inf)
    st.log_m = torch.full((B, L), -1, dtype=torch.long, device=dev)
    st.log_t = torch.full((B, L), math.nan, dtype=ref.dtype, device=dev)
    st.n_log = torch.zeros(B, dtype=torch.long, device=dev)
    st.n_events, st.n_steps = torch.zeros(B, dtype=torch.long, device=dev), 0
    failed, any_failed = torch.zeros(B, dtype=torch.bool, device=dev), False
    failure: list[Optional[str]] = [None] * B

    def log(rows: torch.Tensor, modes: torch.Tensor, times: torch.Tensor):
        """Append public-state entries for boolean ``rows`` where the public state changes."""
        pub = public_idx[modes.clamp(min=0)]
        last = st.log_m.gather(1, (st.n_log - 1).clamp(min=0)[:, None]).squeeze(1)
        add = rows & (modes >= 0) & ((st.n_log == 0) | (pub != last)) & (st.n_log < L)
        if bool(add.any()):
            r = add.nonzero().squeeze(1)
            st.log_m = st.log_m.index_put((r, st.n_log[r]), pub[r])
            st.log_t = st.log_t.index_put((r, st.n_log[r]), times[r].detach())
            st.n_log = st.n_log + add.long()

    def fail(rows: torch.Tensor, why) -> None:  # mark boolean rows failed with reason why(i), or raise
        nonlocal failed, any_failed
        idx = rows.nonzero().squeeze(1).tolist()
        if throw:
            raise SimulationError(f"simulate: {why(idx[0])} (row {idx[0]})")
        for i in idx:
            failure[i] = why(i)
        failed = failed | rows
        any_failed = True

    traj: list[tuple] = []

    def record(valid: torch.Tensor, t=None, x=None, u=None, tension=None, delivered=None, mode=None):
        if dense:
            traj.append((st.t if t is None else t, st.x if x is None else x, st.u if u is None else u,
                         st.aux.tension if tension is None else tension,
                         st.aux.delivered if delivered is None else delivered,
                         st.mode if mode is None else mode, valid))
    record.dense = dense

    log(yes, st.mode, st.t)
    st.k1, st.aux, st.u = cx.evaluate(st.t, st.x, st.mode)
    record(yes)
    st.g0 = None
    st.plan = None
    eager = step_fn is step_rows
    # eager at batch 1 the chunk's selections and the repeated eventful step cost more operations
    # than the loop's own bookkeeping they replace (counted: 469 -> 511 per step)
    chunk_fn = None if dense or (B == 1 and not compile) else chunk_function(compile)
    n_chunk = EAGER_CHUNK_STEPS if eager else SINGLE_CHUNK_STEPS if B == 1 else CHUNK_STEPS
    max_steps = int(math.ceil(t_end / dt)) * 3 + 64 * (max_events + 1)
    maybe_pre = True   # whether a row may be in pre (rows enter it only at events)
    while True:
        snap, n_rec = st.snapshot(), len(traj)
        released = None
        # ---- pre: jump to the exact release instant
        in_pre = ((st.mode == PRE) & (st.t < t_end) & ~failed) if maybe_pre else None
        if in_pre is not None and not bool(in_pre.any()):
            maybe_pre = False
        elif in_pre is not None:
            t_rel, m_rel = release_time(cx, st.t, st.x, t_end)
            released = in_pre & (t_rel <= t_end)
            st.t = torch.where(released, t_rel, torch.where(in_pre, torch.full_like(st.t, t_end), st.t))
            st.t_release = torch.where(released & torch.isnan(st.t_release), st.t, st.t_release)
            st.mode = torch.where(released, m_rel, st.mode)
            log(released, st.mode, st.t)
            st.x, st.mode, now = entry_checks(cx, st.t, st.x, st.mode, released, log, evaluation=True)
            if now is not None and int(released.sum()) == B:   # every row released: the entry checks' evaluation
                g_now, st.k1, st.aux, st.u = now
            else:
                st.k1, st.aux, st.u = cx.evaluate(st.t, st.x, st.mode)
            st.g0 = None
            moving_now = released & (st.mode != POST)
            st.peak_T = torch.where(moving_now, torch.maximum(st.peak_T, st.aux.tension), st.peak_T)
            st.min_T = torch.where(moving_now, torch.minimum(st.min_T, st.aux.tension), st.min_T)
            record(released)
        if st.plan is None or st.plan.mode is not st.mode:
            st.plan = ModePlan(model, st.mode, st.x, cx.p)
        active = st.plan.moving & (st.t < t_end)
        if any_failed:
            active = active & ~failed
        stepping = bool(active.any())
        one_step = stepping
        if stepping and chunk_fn is not None and st.n_steps + n_chunk < max_steps:
            # several steps in one call; the step that holds a row's event is then taken below
            # (near the step limit single steps: the limit is the same step's as without chunks)
            if st.g0 is None:
                st.g0 = st.plan.guards(st.t, st.x, st.u, st.aux, cx.p, st.mode)
            # chunks until ROUND_STEPS steps, each with the rows that have not stopped yet: the rows
            # that stopped wait at their eventful step, which the single step below takes for all
            go, any_stopped, waiting, waste = active, False, 0, 0
            # (compiled only: an eager chunk of EAGER_CHUNK_STEPS is its round, its fixed cost per
            # step is its host sync, and at large batch the waiting rows' arithmetic costs more)
            for _ in range(1 if eager else ROUND_STEPS // n_chunk):
                waste += waiting * n_chunk
                if waste > ROUND_WASTE:   # the waiting rows' arithmetic would outweigh an event round
                    break
                if st.n_steps + n_chunk >= max_steps:
                    break
                # inputs that are one tensor twice (the rotor's tension is its delivered force) make the
                # compiled graph guard on their aliasing: one copy keeps the graphs apart
                aux_in = st.aux if eager else Aux(*(a.clone() if any(a is b for b in st.aux[:k]) else a
                                                    for k, a in enumerate(st.aux)))
                out = chunk_fn(model, stepper, cx, st.t, st.x, st.k1, st.g0, aux_in, st.u, st.peak_T, st.min_T,
                               st.mode, go, t_end, dt, n_chunk, *((st.plan,) if eager else ()))
                stopped, bad_chunk, n_taken = out[8].tolist()
                if bad_chunk:   # discard it: the single step below meets the non-finite row
                    any_stopped = True
                    break
                st.t, st.x, st.k1, st.g0, st.aux, st.u, st.peak_T, st.min_T = out[:8]
                st.n_steps += n_taken
                any_stopped = any_stopped or bool(stopped)
                if n_taken < n_chunk:   # every row stopped or reached t_end
                    break
                go = go & ~out[9]
                if stopped:
                    waiting = int((active & ~go).sum())
            active = st.plan.moving & (st.t < t_end)
            if any_failed:
                active = active & ~failed
            one_step = any_stopped and bool(active.any())
        if stepping and st.n_steps + one_step > max_steps:
            t_now = st.t.tolist()
            fail(active, lambda i: f"step limit {max_steps} reached at t={t_now[i]:.6g} s (t_end={t_end}, dt={dt})")
            break
        if one_step:
            st.n_steps += 1
            if _advance(st, cx, model, stepper, step_fn, active, t_end, dt, any_failed, failed, log, record, eager,
                        compile):
                maybe_pre = True
                over = (st.n_events > max_events) & ~failed
                if bool(over.any()):
                    fail(over, lambda i: f"more than {max_events} hybrid transitions (chattering?)")
        # ---- a row that went non-finite: run the iteration again without it (a sum is non-finite
        # where any of its terms is; one sum over the batch first: failed rows are frozen finite)
        if released is None and not stepping:
            break
        bad = None
        if not bool(torch.isfinite(st.x.sum() + st.k1.sum() + st.t.sum())):
            touched = active if released is None else (released | active if stepping else released)
            bad = touched & ~failed & ~torch.isfinite(st.x.sum(dim=1) + st.k1.sum(dim=1) + st.t)
        if bad is not None and bool(bad.any()):
            t_bad = st.t.tolist()
            fail(bad, lambda i: f"non-finite state at t={t_bad[i]:.6g} s")
            st.restore(snap)
            del traj[n_rec:]
            cx = ctx.with_params(_sanitized_params(ctx.p, failed))
            st.x = torch.where(failed[:, None], st.x.detach(), st.x)
            st.k1, st.aux, st.u = cx.evaluate(st.t, st.x, st.mode)   # a graph without the failed rows' values
            st.g0 = None
            st.plan = None   # its step limit read the old parameters
            maybe_pre = True
            continue
        if not stepping:
            break

    launched = torch.isfinite(st.t_launch) & ~failed
    peak_T = torch.where(torch.isfinite(st.peak_T), st.peak_T, nan)
    min_T = torch.where(torch.isfinite(st.min_T), st.min_T, nan)
    trajectory = None
    if dense:
        cols = list(zip(*traj))
        trajectory = Trajectory(
            t=torch.stack(cols[0], 1), x=torch.stack(cols[1], 1), command=torch.stack(cols[2], 1),
            tension=torch.stack(cols[3], 1), delivered=torch.stack(cols[4], 1), mode=torch.stack(cols[5], 1),
            valid=torch.stack(cols[6], 1), state_names=model.state_names, public_names=model.public_names,
            failed=failed,
        )
    return SimResult(
        model=model.name, launched=launched,
        t_launch=torch.where(launched, st.t_launch, nan), omega_launch=torch.where(launched, st.om_launch, nan),
        theta_launch=torch.where(launched, st.th_launch, nan), t_release=st.t_release,
        peak_tension=peak_T, min_tension=min_T, command_clipped=clipped,
        mode_log=st.log_m, mode_times=st.log_t, public_names=_public_names(model), n_steps=st.n_steps,
        trajectory=trajectory, failed=failed, failure=tuple(failure),
    )


def _advance(st: _State, cx: _Ctx, model, stepper, step_fn, active, t_end: float, dt: float, any_failed: bool,
             failed: torch.Tensor, log, record, eager: bool = True, compiled_events: bool = False) -> bool:
    """One step of the active rows, with the located event and reset of each row that has one (returns whether any).

    ``compiled_events``: the event location's iterations through :func:`torch.compile` as well.
    """
    B = st.t.shape[0]
    POST = model.POST
    if st.g0 is None:
        st.g0 = st.plan.guards(st.t, st.x, st.u, st.aux, cx.p, st.mode)
    x1, t1, h, f1, aux1, u1, g1, crossed, grazing = step_fn(model, stepper, cx, st.t, st.x, st.k1, st.g0, st.mode,
                                                           active, t_end, dt, st.plan if eager else None)
    if any_failed:   # failed rows stay where they are
        x1 = torch.where(failed[:, None], st.x, x1)
        t1 = torch.where(failed, st.t, t1)
    event = bool((crossed | grazing).any())
    if event and bool(grazing.any()):
        crossed, s_hi, g_hi = confirm_grazing(cx, st.t, h, st.x, st.k1, x1, f1, st.mode, g1, crossed, grazing,
                                               compiled=compiled_events)
        event = bool(crossed.any())
    else:
        s_hi, g_hi = torch.ones_like(g1), g1
    if not event:
        st.t, st.x, st.k1, st.aux, st.u, st.g0 = t1, x1, f1, aux1, u1, g1
        T_now = st.aux.tension
    else:
        rows = crossed.any(dim=1).nonzero().squeeze(1)
        s, j, xe_r, aux_e = locate(cx, rows, st.t, h, st.x, st.k1, x1, f1, st.mode, st.g0, g_hi, s_hi, crossed,
                                   compiled=compiled_events)
        te_r = st.t[rows] + s * h[rows]
        # tension bookkeeping at the located point
        T_now = aux1.tension.index_put((rows,), aux_e.tension)
        t = t1.index_put((rows,), te_r)
        x_pre = x1.index_put((rows,), xe_r)
        ev = torch.zeros(B, dtype=torch.bool, device=t.device)
        ev[rows] = True
        sub = cx.index(rows)
        mode = st.mode
        if cx.evaluation is not None:   # reset and the entry checks' first evaluation in one compiled call
            u_e, new_m, new_x, via, first = compiled_reset(sub, j, te_r, xe_r, aux_e, mode[rows])
        else:
            u_e, first = sub.command(te_r), None
        # the state before the jump (in the old mode) is a point of the dense output too
        if record.dense:
            record(ev, t=t, x=x_pre, u=u1.index_put((rows,), u_e), tension=T_now, mode=st.mode,
                   delivered=aux1.delivered.index_put((rows,), aux_e.delivered))
        # apply resets on the event rows
        if first is None:
            new_m, new_x, via = model.transition(j, te_r, xe_r, u_e, aux_e, sub.p, mode[rows])
        launched_now = (new_m == POST) & (mode[rows] != POST)
        st.t_launch = st.t_launch.index_put((rows,), torch.where(launched_now, te_r, st.t_launch[rows]))
        st.om_launch = st.om_launch.index_put((rows,), torch.where(launched_now, xe_r[:, 1], st.om_launch[rows]))
        st.th_launch = st.th_launch.index_put((rows,), torch.where(launched_now, xe_r[:, 0], st.th_launch[rows]))
        via_full = torch.full_like(mode, -1).index_put((rows,), via)
        st.t = t
        st.mode = mode.index_put((rows,), new_m)
        x = x_pre.index_put((rows,), new_x)
        log(ev & (via_full >= 0), via_full, t)
        log(ev, st.mode, t)
        st.n_events = st.n_events + ev.long()
        st.x, st.mode, now = entry_checks(cx, t, x, st.mode, ev, log, evaluation=True, first_eval=first)
        # refresh the cached flow and guards of the event rows only (the entry checks' own where none fired)
        g_r, k_r, aux_r, u_r = now if now is not None else sub.guards(t[rows], st.x[rows], st.mode[rows])
        st.k1 = f1.index_put((rows,), k_r)
        st.aux = Aux(*(a.index_put((rows,), ar) for a, ar in zip(aux1, aux_r)))
        st.u = u1.index_put((rows,), u_r)
        st.g0 = g1.index_put((rows,), g_r)
    st.peak_T = torch.where(active, torch.maximum(st.peak_T, T_now), st.peak_T)
    st.min_T = torch.where(active, torch.minimum(st.min_T, T_now), st.min_T)
    record(active)
    return event


# ----------------------------------------------------------------------------- helpers
def _require_float64_params(params: CatapultParams) -> None:
    """Refuse floating-point tensor fields of ``params`` that are not float64 (integers are exact)."""
    for group in dataclasses.fields(params):
        grp = getattr(params, group.name)
        for field in dataclasses.fields(grp):
            v = getattr(grp, field.name)
            if isinstance(v, torch.Tensor) and v.is_floating_point():
                require_float64(v.dtype, f"simulate: parameter '{group.name}.{field.name}'")


def _requires_grad(model: AbstractHybridModel, p: CatapultParams, profile: AbstractProfile) -> bool:
    """Whether gradients are on and a tensor of ``p``, of the profile or of the model (a learned part) requires them."""
    if not torch.is_grad_enabled():
        return False
    if p.requires_grad():
        return True

    def any_grad(obj, depth: int = 0) -> bool:
        if isinstance(obj, torch.nn.Module) and any(q.requires_grad for q in obj.parameters()):
            return True
        for v in vars(obj).values():
            if isinstance(v, torch.Tensor) and v.requires_grad:
                return True
            if isinstance(v, torch.nn.Module) and any(q.requires_grad for q in v.parameters()):
                return True
            if isinstance(v, AbstractProfile) and depth < 4 and any_grad(v, depth + 1):
                return True
        return False
    return any_grad(profile) or any_grad(model)


def _eager_params(params: CatapultParams, dtype: torch.dtype, device) -> CatapultParams:
    """``params`` for the eager loop: tensor fields cast to ``dtype`` on ``device``, plain numbers kept.

    A field that is a Python float enters the flows as a scalar operand: products of parameters
    (``l_f l_t``, ``m / I``...) are then Python arithmetic, not one tensor operation each per flow
    evaluation (at batch 1 the step's cost is its number of tensor operations). The compiled step
    gets 0-d tensors instead (:meth:`CatapultParams.as_tensors`), so that a new parameter set does
    not recompile it.
    """
    def cast(v):
        if isinstance(v, torch.Tensor):
            return v.to(dtype=dtype, device=device)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
        return v
    return _map_fields(params, cast)


def _sanitized_params(p: CatapultParams, failed: torch.Tensor) -> CatapultParams:
    """``p`` with the failed rows' values replaced by detached finite placeholders.

    Per-row fields take the first healthy row's value (detached); 0-d fields that require grad
    become ``(B,)`` tensors, detached in the failed rows. The failed rows' flows then compute
    with a healthy parameter set that carries no gradient, so their (frozen) lanes add exact
    zeros to the gradients of shared tensors.
    """
    ok = (~failed).nonzero()
    if ok.numel() == 0:
        return p
    ref = int(ok[0, 0])

    def placeholder(v):
        if isinstance(v, torch.Tensor) and v.is_floating_point():
            if v.dim() > 0:
                return torch.where(failed, v[ref].detach(), v)
            if v.requires_grad:
                return torch.where(failed, v.detach(), v)
        return v
    return _map_fields(p, placeholder)


def _map_fields(params: CatapultParams, fn) -> CatapultParams:
    """``params`` with every field value ``v`` of every group replaced by ``fn(v)`` (validated, warmed)."""
    groups = {}
    for group in dataclasses.fields(params):
        grp = getattr(params, group.name)
        groups[group.name] = type(grp)(**{f.name: fn(getattr(grp, f.name)) for f in dataclasses.fields(grp)})
    return CatapultParams(**groups)._warm()


def _profile_ref(profile: AbstractProfile) -> torch.Tensor:
    for name in ("values", "f0", "f"):
        v = getattr(profile, name, None)
        if isinstance(v, torch.Tensor):
            return v
    raise SimulationError("simulate: profile holds no tensor")


def _public_names(model: AbstractHybridModel) -> tuple[str, ...]:
    seen: list[str] = []
    for n in model.public_names:
        if n not in seen:
            seen.append(n)
    return tuple(seen)


def _public_index(model: AbstractHybridModel) -> torch.Tensor:
    names = _public_names(model)
    return torch.tensor([names.index(n) for n in model.public_names], dtype=torch.long)
