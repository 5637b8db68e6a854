"""Batched, differentiable event-driven simulation of a hybrid catapult model.

:func:`simulate` advances a batch of ``B`` command profiles (and optionally ``B`` parameter
sets: any parameter may be a tensor of shape ``(B,)``) through the hybrid states of a model
(:mod:`sysid.model.simple`, :mod:`sysid.model.rotor`) with a fixed-step explicit Runge-Kutta method and
per-row time, so that each row steps from its own release instant.

Event handling (the torchdiffeq/diffrax pattern: flow + signed guard + reset):

* ``pre`` is jumped over exactly: the release time is the profile's exact first crossing of
  the release level (:meth:`sysid.model.profiles.AbstractProfile.first_time_below`).
* steps end on the profile's breakpoints (knot times, ``t_d``) so that the piecewise-smooth
  command never degrades the step's order;
* after each step every active guard is compared at both ends; a sign change from ``< 0``
  to ``>= 0`` is located on the cubic Hermite interpolant of the step (Illinois
  regula falsi to round-off), the earliest crossing per row wins, and the model's reset
  is applied at the interpolated crossing state;
* the located time is refined by one Newton step carried by autograd, so that gradients of
  event times follow the implicit function theorem: ``ds/dp = -(dg/dp) / (dg/ds)``.

Everything is batch-first torch (float64 by default) and device-agnostic.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from sysid._errors import InputError, SimulationError
from sysid.model.hybrid import AbstractHybridModel, Aux
from sysid.solver.integrators import RK4, AbstractStepper, hermite
from sysid.model.params import CatapultParams
from sysid.model.profiles import AbstractProfile, require_float64

__all__ = ["simulate", "SimResult", "Trajectory", "DEFAULT_DT", "DEFAULT_T_END"]

DEFAULT_DT = 1e-3     # s, nominal step (5 steps per 5 ms knot interval; see tests/test_reference.py)
DEFAULT_T_END = 0.5   # s, simulation horizon
_ILLINOIS_ITERS = 40
_S_TOL = 1e-9
_SLOPE_DS = 1e-5


@dataclass(frozen=True)
class Trajectory:
    """Dense output: one column per loop iteration, rows are the batch.

    Attributes (all ``(B, N)`` unless noted): ``t`` [s], ``x`` ``(B, N, n_state)``,
    ``command`` (clipped commanded force [N]), ``tension`` [N], ``delivered`` [N],
    ``mode`` (internal mode index), ``valid`` (bool: the column is a new point of that row).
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
    did not launch before ``t_end``. ``peak_tension``/``min_tension`` [N] are over the moving
    phase (after release, up to launch). ``mode_log``/``mode_times`` ``(B, L)`` list the
    public states entered (index into ``public_names``, ``-1`` padding) with entry times.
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

    @property
    def batch(self) -> int:
        return int(self.launched.shape[0])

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
            v = float(v[i])
            return None if math.isnan(v) else v
        return {
            "model": self.model,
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

    def index(self, idx: torch.Tensor) -> "_Ctx":
        out = _Ctx.__new__(_Ctx)
        out.model, out.p, out.profile = self.model, self.p.index(idx), self.profile.index(idx)
        out.lo = self.lo[idx] if self.lo.dim() else self.lo
        out.hi = self.hi[idx] if self.hi.dim() else self.hi
        out.finite_limits = [v[idx] if v.dim() else v for v in self.finite_limits]
        return out

    def command(self, t: torch.Tensor) -> torch.Tensor:
        return torch.minimum(torch.maximum(self.profile.value(t), self.lo), self.hi)

    def evaluate(self, t, x, mode):
        u = self.command(t)
        xdot, aux = self.model.flow(t, x, u, self.p, mode)
        return xdot, aux, u

    def guards(self, t, x, mode):
        xdot, aux, u = self.evaluate(t, x, mode)
        return self.model.guards(t, x, u, aux, self.p, mode), xdot, aux, u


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
        Raise :class:`SimulationError` on a row that hits the event limit or goes non-finite;
        otherwise such rows are reported as not launched.
    compile
        Run the per-step hot path (step, flows, guards) through :func:`torch.compile` as one
        fused graph. The first call compiles (tens of seconds on a small CPU); afterwards a
        step at batch 1024 is several times faster. Results equal the eager path to round-off.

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
    step_fn = _step_function(compile)
    ref = _profile_ref(profile)
    require_float64(ref.dtype, "simulate: profile")
    _require_float64_params(params)
    B = profile.batch
    p = params.as_tensors(dtype=ref.dtype, device=ref.device)
    ctx = _Ctx(model, p, profile, ref)
    POST, PRE = model.POST, model.PRE


    t = torch.zeros(B, dtype=ref.dtype, device=ref.device)
    x = model.initial_state(p, B, ref.dtype, ref.device)
    mode = torch.full((B,), PRE, dtype=torch.long, device=ref.device)

    nan = torch.full((B,), math.nan, dtype=ref.dtype, device=ref.device)
    t_launch, om_launch, th_launch, t_release = nan.clone(), nan.clone(), nan.clone(), nan.clone()
    peak_T = torch.full((B,), -math.inf, dtype=ref.dtype, device=ref.device)
    min_T = torch.full((B,), math.inf, dtype=ref.dtype, device=ref.device)
    public_idx = _public_index(model).to(ref.device)
    L = max_events + 4
    log_m = torch.full((B, L), -1, dtype=torch.long, device=ref.device)
    log_t = torch.full((B, L), math.nan, dtype=ref.dtype, device=ref.device)
    n_log = torch.zeros(B, dtype=torch.long, device=ref.device)
    n_events = torch.zeros(B, dtype=torch.long, device=ref.device)
    failed = torch.zeros(B, dtype=torch.bool, device=ref.device)

    def log(rows: torch.Tensor, modes: torch.Tensor, times: torch.Tensor):
        """Append public-state entries for boolean ``rows`` where the public state changes."""
        nonlocal n_log
        pub = public_idx[modes.clamp(min=0)]
        last = log_m.gather(1, (n_log - 1).clamp(min=0)[:, None]).squeeze(1)
        add = rows & (modes >= 0) & ((n_log == 0) | (pub != last)) & (n_log < L)
        if bool(add.any()):
            r = add.nonzero().squeeze(1)
            log_m[r, n_log[r]] = pub[r]
            log_t[r, n_log[r]] = times[r].detach()
            n_log = n_log + add.long()

    log(torch.ones(B, dtype=torch.bool, device=ref.device), mode, t)

    lo_raw, hi_raw = profile.bounds()
    clipped = (lo_raw < ctx.lo) | (hi_raw > ctx.hi)
    if not bool(clipped.any()):
        ctx.finite_limits = []  # the clipped command has no kinks beyond the profile's breakpoints

    traj: list[tuple] = []

    def record(valid: torch.Tensor, aux: Aux, u: torch.Tensor):
        if dense:
            traj.append((t, x, u, aux.tension, aux.delivered, mode.clone(), valid.clone()))

    k1, aux, u = ctx.evaluate(t, x, mode)
    record(torch.ones(B, dtype=torch.bool, device=ref.device), aux, u)
    g0 = None
    max_steps = int(math.ceil(t_end / dt)) * 3 + 64 * (max_events + 1)
    n_steps = 0
    while True:
        # ---- pre: jump to the exact release instant
        in_pre = (mode == PRE) & (t < t_end) & ~failed
        if bool(in_pre.any()):
            t_rel = _release_time(ctx, t, x)
            released = in_pre & (t_rel <= t_end)
            t = torch.where(released, t_rel, torch.where(in_pre, torch.full_like(t, t_end), t))
            t_release = torch.where(released & torch.isnan(t_release), t, t_release)
            mode = torch.where(released, torch.full_like(mode, model.release_mode), mode)
            log(released, mode, t)
            x, mode = _entry_checks(ctx, t, x, mode, released, log, n_events, max_events)
            k1, aux, u = ctx.evaluate(t, x, mode)
            g0 = None
            moving_now = released & (mode != POST)
            peak_T = torch.where(moving_now, torch.maximum(peak_T, aux.tension), peak_T)
            min_T = torch.where(moving_now, torch.minimum(min_T, aux.tension), min_T)
            record(released, aux, u)
        active = (mode != PRE) & (mode != POST) & (t < t_end) & ~failed
        if not bool(active.any()):
            break
        n_steps += 1
        if n_steps > max_steps:
            raise SimulationError(f"simulate: step limit {max_steps} reached (t_end={t_end}, dt={dt})")
        if g0 is None:
            g0 = model.guards(t, x, u, aux, p, mode)
        x1, t1, h, f1, aux1, u1, g1, crossed = step_fn(model, stepper, ctx, t, x, k1, g0, mode, active, t_end, dt)
        bad = active & ~torch.isfinite(x1).all(dim=1)
        if bool(bad.any()):
            if throw:
                raise SimulationError(f"simulate: non-finite state at t={float(t[bad][0]):.6g} s (row {int(bad.nonzero()[0])})")
            failed = failed | bad
        any_event = bool(crossed.any())
        if not any_event:
            t, x, k1, aux, u, g0 = t1, x1, f1, aux1, u1, g1
            moving = active
            T_now = aux.tension
        else:
            rows = crossed.any(dim=1).nonzero().squeeze(1)
            s, j, xe_r, aux_e = _locate(ctx, rows, t, h, x, k1, x1, f1, mode, g0, g1, crossed)
            te_r = t[rows] + s * h[rows]
            # tension bookkeeping at the located point
            T_now = aux1.tension.index_put((rows,), aux_e.tension)
            t = t1.index_put((rows,), te_r)
            x_pre = x1.index_put((rows,), xe_r)
            ev = torch.zeros(B, dtype=torch.bool, device=ref.device)
            ev[rows] = True
            moving = active
            # apply resets on the event rows
            sub = ctx.index(rows)
            u_e = sub.command(te_r)
            new_m, new_x, via = model.transition(j, te_r, xe_r, u_e, aux_e, sub.p, mode[rows])
            launched_now = (new_m == POST) & (mode[rows] != POST)
            t_launch = t_launch.index_put((rows,), torch.where(launched_now, te_r, t_launch[rows]))
            om_launch = om_launch.index_put((rows,), torch.where(launched_now, xe_r[:, 1], om_launch[rows]))
            th_launch = th_launch.index_put((rows,), torch.where(launched_now, xe_r[:, 0], th_launch[rows]))
            via_full = torch.full_like(mode, -1).index_put((rows,), via)
            mode = mode.index_put((rows,), new_m)
            x = x_pre.index_put((rows,), new_x)
            log(ev & (via_full >= 0), via_full, t)
            log(ev, mode, t)
            n_events = n_events + ev.long()
            x, mode = _entry_checks(ctx, t, x, mode, ev, log, n_events, max_events)
            over = n_events > max_events
            if bool(over.any()):
                if throw:
                    raise SimulationError(f"simulate: more than {max_events} hybrid transitions in row {int(over.nonzero()[0])} (chattering?)")
                failed = failed | over
            # refresh the cached flow and guards of the event rows only
            sub = ctx.index(rows)
            g_r, k_r, aux_r, u_r = sub.guards(t[rows], x[rows], mode[rows])
            k1 = f1.index_put((rows,), k_r)
            aux = Aux(*(a.index_put((rows,), ar) for a, ar in zip(aux1, aux_r)))
            u = u1.index_put((rows,), u_r)
            g0 = g1.index_put((rows,), g_r)
        peak_T = torch.where(moving, torch.maximum(peak_T, T_now), peak_T)
        min_T = torch.where(moving, torch.minimum(min_T, T_now), min_T)
        record(active, aux, u)

    launched = torch.isfinite(t_launch) & ~failed
    peak_T = torch.where(torch.isfinite(peak_T), peak_T, nan)
    min_T = torch.where(torch.isfinite(min_T), min_T, nan)
    trajectory = None
    if dense:
        cols = list(zip(*traj))
        trajectory = Trajectory(
            t=torch.stack(cols[0], 1), x=torch.stack(cols[1], 1), command=torch.stack(cols[2], 1),
            tension=torch.stack(cols[3], 1), delivered=torch.stack(cols[4], 1), mode=torch.stack(cols[5], 1),
            valid=torch.stack(cols[6], 1), state_names=model.state_names, public_names=model.public_names,
        )
    return SimResult(
        model=model.name, launched=launched,
        t_launch=torch.where(launched, t_launch, nan), omega_launch=torch.where(launched, om_launch, nan),
        theta_launch=torch.where(launched, th_launch, nan), t_release=t_release,
        peak_tension=peak_T, min_tension=min_T, command_clipped=clipped,
        mode_log=log_m, mode_times=log_t, public_names=_public_names(model), n_steps=n_steps,
        trajectory=trajectory,
    )


# ----------------------------------------------------------------------------- helpers
def _step(model, stepper, ctx, t, x, k1, g0, mode, active, t_end: float, dt: float):
    """One step of every active row (the hot path; compiled as one graph with ``compile=True``).

    The step ends at ``dt``, the profile's next breakpoint, a kink of the clipped command, the
    horizon, or the model's stability limit, whichever comes first. Returns the end state,
    time, step, flow, :class:`Aux`, command and guards at the end, and the rows x guards
    that crossed during the step.
    """
    profile, p = ctx.profile, ctx.p
    h = torch.minimum(torch.minimum(profile.next_breakpoint(t) - t, t_end - t), torch.full_like(t, dt))
    for lim in ctx.finite_limits:  # kinks of the clipped command
        h = torch.minimum(h, profile.next_crossing(lim, t) - t)
    h = torch.minimum(h, _tensor(model.max_step(x, mode, p), t).expand_as(h))
    h = torch.where(active, h.clamp(min=0.0), torch.zeros_like(h))
    vf = lambda tt, xx: ctx.evaluate(tt, xx, mode)[0]  # noqa: E731 - the frozen-mode vector field
    x1 = model.project(stepper.step(vf, t, x, h, k1), mode, p)
    t1 = t + h
    g1, f1, aux1, u1 = ctx.guards(t1, x1, mode)
    # a guard fires when it crosses from < 0 to >= 0, or leaves 0 upward (e.g. a gap that is
    # exactly closed on entry and closes further)
    crossed = (((g0 < 0) & (g1 >= 0)) | ((g0 == 0) & (g1 > 0))) & active[:, None]
    return x1, t1, h, f1, aux1, u1, g1, crossed


_COMPILED_STEP = None


def _step_function(compile: bool):
    """The eager step, or its ``torch.compile`` d version (compiled once per process, dynamic shapes)."""
    global _COMPILED_STEP
    if not compile:
        return _step
    if _COMPILED_STEP is None:
        _COMPILED_STEP = torch.compile(_step, dynamic=True)
    return _COMPILED_STEP


def _require_float64_params(params: CatapultParams) -> None:
    """Refuse floating-point tensor fields of ``params`` that are not float64 (integers are exact)."""
    for group in dataclasses.fields(params):
        grp = getattr(params, group.name)
        for field in dataclasses.fields(grp):
            v = getattr(grp, field.name)
            if isinstance(v, torch.Tensor) and v.is_floating_point():
                require_float64(v.dtype, f"simulate: parameter '{group.name}.{field.name}'")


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


def _release_time(ctx: _Ctx, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """First ``t' >= t`` at which the clipped command drops below the model's release level."""
    level = _tensor(ctx.model.release_level(x, ctx.p), t).expand_as(t)
    lo, hi = ctx.lo.expand_as(t), ctx.hi.expand_as(t)
    t_raw = ctx.profile.first_time_below(torch.where(level > hi, hi, level), t)
    inf = torch.full_like(t, math.inf)
    return torch.where(level > hi, t, torch.where(level <= lo, inf, t_raw))


def _entry_checks(ctx, t, x, mode, rows, log, n_events, max_events, passes: int = 4):
    """Fire guards that already hold (``g > 0``) on entry to a new mode (e.g. slack at release).

    Works on the rows of the boolean mask ``rows`` only.
    """
    model = ctx.model
    r = rows.nonzero().squeeze(1)
    for _ in range(passes):
        if r.numel() == 0:
            break
        sub = ctx.index(r)
        tr, xr, mr = t[r], x[r], mode[r]
        g, _, aux, u = sub.guards(tr, xr, mr)
        fire = (g > 0) & (mr != model.POST)[:, None] & (mr != model.PRE)[:, None]
        hit = fire.any(dim=1)
        if not bool(hit.any()):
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
    return x, mode


def _locate(ctx, rows, t, h, x0, f0, x1, f1, mode, g0, g1, crossed):
    """Earliest guard crossing in the step for each of ``rows``.

    Returns the step fraction ``s`` (differentiable, IFT-refined), the guard index, the
    interpolated state and its :class:`Aux`, all restricted to ``rows``.
    """
    sub = ctx.index(rows)
    t0, hr = t[rows], h[rows]
    x0r, f0r, x1r, f1r, mr = x0[rows], f0[rows], x1[rows], f1[rows], mode[rows]
    R, G = crossed[rows].shape
    cr = crossed[rows]

    model = ctx.model

    def g_at(s, j):
        """Guard ``j`` (an int, or a per-row tensor) on the step's interpolant at fractions ``s``."""
        xs = hermite(x0r, f0r, x1r, f1r, hr, s)
        ts = t0 + s * hr
        us = sub.command(ts)
        if isinstance(j, int):
            return model.guard_value(j, ts, xs, us, sub.p, mr)
        g = torch.stack([model.guard_value(k, ts, xs, us, sub.p, mr) for k in range(G)], dim=1)
        return g.gather(1, j[:, None]).squeeze(1)

    # gradients wanted? then the located time gets an IFT (Newton) step carried by autograd
    need_grad = torch.is_grad_enabled() and (
        any(v.requires_grad for v in (x0r, f0r, x1r, f1r, t0, hr)) or sub.p.requires_grad())
    s_best = torch.full((R,), math.inf, dtype=t.dtype, device=t.device)
    j_best = torch.zeros(R, dtype=torch.long, device=t.device)
    slope_best = torch.ones(R, dtype=t.dtype, device=t.device)
    with torch.no_grad():
        for j in range(G):
            mask = cr[:, j]
            if not bool(mask.any()):
                continue
            jj = torch.full((R,), j, dtype=torch.long, device=t.device)
            a = torch.zeros(R, dtype=t.dtype, device=t.device)
            b = torch.ones(R, dtype=t.dtype, device=t.device)
            ga, gb = g0[rows, j].detach().clone(), g1[rows, j].detach().clone()
            side = torch.zeros(R, dtype=torch.long, device=t.device)
            for _ in range(_ILLINOIS_ITERS):
                denom = gb - ga
                s = torch.where(denom > 0, (a * gb - b * ga) / torch.where(denom > 0, denom, torch.ones_like(denom)), 0.5 * (a + b))
                s = torch.where((s <= a) | (s >= b), 0.5 * (a + b), s)
                gs = g_at(s, j)
                fire = gs >= 0
                # Illinois: halve the retained end's value when the same end is kept twice
                ga = torch.where(fire & (side == 1), 0.5 * ga, ga)
                gb = torch.where(~fire & (side == -1), 0.5 * gb, gb)
                b, gb = torch.where(fire, s, b), torch.where(fire, gs, gb)
                a, ga = torch.where(fire, a, s), torch.where(fire, ga, gs)
                side = torch.where(fire, torch.ones_like(side), -torch.ones_like(side))
                if not bool((mask & (b - a > _S_TOL) & (gs != 0)).any()):
                    break
            # dg/ds by a central difference on the (smooth) interpolant, for the IFT step below;
            # the final bracket is too narrow to give it (its ends differ by round-off only)
            if need_grad:
                slope = (g_at(b + _SLOPE_DS, j) - g_at(b - _SLOPE_DS, j)) / (2 * _SLOPE_DS)
            else:
                slope = torch.ones_like(b)
            better = mask & (b < s_best)
            s_best = torch.where(better, b, s_best)
            j_best = torch.where(better, jj, j_best)
            slope_best = torch.where(better, slope, slope_best)
    if need_grad:
        # one Newton step with the graph: value unchanged to round-off, gradient = IFT
        g_val = g_at(s_best, j_best) if not bool((j_best == j_best[0]).all()) else g_at(s_best, int(j_best[0]))
        slope_ok = torch.isfinite(slope_best) & (slope_best.abs() > 0)
        corr = torch.where(slope_ok, g_val / torch.where(slope_ok, slope_best, torch.ones_like(slope_best)),
                           torch.zeros_like(g_val))
        s = (s_best - corr).clamp(0.0, 1.0)
    else:
        s = s_best
    xs = hermite(x0r, f0r, x1r, f1r, hr, s)
    _, aux, _ = sub.evaluate(t0 + s * hr, xs, mr)
    return s, j_best, xs, aux
