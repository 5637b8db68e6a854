"""Initial guesses of the launch controllers: a library of step profiles and time-shifted knots.

:func:`step_library` is a family of force profiles: ``hi`` until a switch time, a drop over one
knot interval to a "dip" level (from just below the release level to ``lo``), then a ramp to a
final level; the two ends of the reachable set are members of it (the release just below the
release level then ``hi``; the steepest drop to ``lo``). :func:`build_library` simulates it once
(one batched call) and caches the outcomes per model, parameter set and knot grid;
:func:`nearest_seeds` picks, per target, the nearest admissible outcomes, greedily diverse.
:func:`time_shift` delays knot profiles: :func:`continuation_seeds` (the solutions of converged
neighbouring targets, shifted to a failed target's launch time) and the boundary search of the
reachable set use it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from sysid.control.evaluation import evaluate_knots, knot_bounds
from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END

__all__ = ["Library", "build_library", "clear_library_cache", "continuation_seeds", "library_cached", "nearest_seeds", "step_library",
           "time_shift"]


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


def library_cached(model: AbstractHybridModel, params: CatapultParams, knot_dt: float, n_knots: int, *,
                   dt: float = DEFAULT_DT, t_end: float = DEFAULT_T_END) -> bool:
    """Whether :func:`build_library` would return a cached library (no simulation)."""
    return _library_key(model, params, knot_dt, n_knots, dt, t_end) in _LIBRARY_CACHE


def clear_library_cache() -> None:
    """Forget every cached library (the next :func:`build_library` simulates again, as a fresh process)."""
    _LIBRARY_CACHE.clear()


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


def nearest_seeds(lib: Library, targets: np.ndarray, admissible: np.ndarray, omega_scale: np.ndarray,
                  t_scale: np.ndarray, count: int, skip: int = 0, sep: float = 1.0,
                  sep_t_unit: float = 1e-3) -> np.ndarray:
    """Library rows for ``n`` targets: the nearest admissible outcomes, greedily diverse.

    Parameters
    ----------
    lib : Library
        ``M`` profiles.
    targets : numpy.ndarray, shape ``(n, 2)``
        ``(omega* [rad/s], t* [s])``.
    admissible : numpy.ndarray of bool, shape ``(n, M)``
        Which outcomes each target accepts (launched, angle in its range).
    omega_scale, t_scale : numpy.ndarray, shape ``(n,)``
        Distance units [rad/s], [s] per target.
    count : int
        Picks per target.
    skip : int
        The first ``skip`` picks of each target are left out (already tried).
    sep : float
        Least distance between two picks of one target, in ``1 rad/s == sep_t_unit`` [s].

    Returns
    -------
    numpy.ndarray of int, shape ``(n, count)``
        Library indices (``-1`` where too few).
    """
    ok = admissible
    cand = np.nonzero(ok.any(axis=0))[0]
    out = np.full((len(targets), count), -1, dtype=int)
    if cand.size == 0 or count == 0:
        return out
    tg = targets
    d_om = (lib.omega[cand][None, :] - tg[:, :1]) / omega_scale[:, None]
    d_t = (lib.t[cand][None, :] - tg[:, 1:]) / t_scale[:, None]
    d = np.where(ok[:, cand], d_om**2 + d_t**2, np.inf)
    top = min(cand.size, 64 + 8 * (count + skip))
    order = np.argsort(d, axis=1)[:, :top]
    for r in range(len(targets)):
        chosen: list[int] = []
        for c in order[r]:
            j = cand[c]
            if not np.isfinite(d[r, c]):
                break
            if all((lib.omega[j] - lib.omega[k]) ** 2 + ((lib.t[j] - lib.t[k]) / sep_t_unit) ** 2 > sep**2
                   for k in chosen):
                chosen.append(j)
            if len(chosen) >= skip + count:
                break
        picks = chosen[skip:skip + count]
        out[r, :len(picks)] = picks
    return out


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


def continuation_seeds(targets: np.ndarray, knots: np.ndarray, solved: np.ndarray, fail: np.ndarray, knot_dt: float,
                       lo: float, hi: float, *, count: int = 2, omega_unit: float = 1.0,
                       t_unit: float = 1e-3) -> tuple[list, list]:
    """Starts for the targets ``fail`` from the knots of their ``count`` nearest solved targets, delayed.

    Parameters
    ----------
    targets : numpy.ndarray, shape ``(N, 2)``
        ``(omega* [rad/s], t* [s])``.
    knots : numpy.ndarray, shape ``(N, K)``
        Best knots of every target [N].
    solved : numpy.ndarray of bool, shape ``(N,)``
        Targets whose knots may seed others.
    fail : numpy.ndarray of int, shape ``(F,)``
        Targets to seed.
    knot_dt, lo, hi : float
        Knot interval [s] and bounds [N] (a delayed profile holds ``hi`` before its start).
    count : int
        Neighbours per failed target.
    omega_unit, t_unit : float
        Distance units [rad/s], [s] of the neighbour search.

    Returns
    -------
    (list of numpy.ndarray ``(F, K)``, list of numpy.ndarray ``(F,)``)
        One knot array and one target-index array per neighbour rank (empty lists: no solved target).
    """
    src = np.nonzero(solved)[0]
    if src.size == 0 or fail.size == 0:
        return [], []
    tg = targets
    d = ((tg[fail, None, 0] - tg[None, src, 0]) / omega_unit) ** 2 + \
        ((tg[fail, None, 1] - tg[None, src, 1]) / t_unit) ** 2
    order = np.argsort(d, axis=1)[:, :count]
    xs, ids = [], []
    for c in range(order.shape[1]):
        s = src[order[:, c]]
        shift = tg[fail, 1] - tg[s, 1]
        xs.append(np.clip(time_shift(knots[s], shift, knot_dt, fill=hi), lo, hi))
        ids.append(fail)
    return xs, ids
