"""A batched, box-constrained Levenberg-Marquardt (damped Gauss-Newton) iteration.

``R`` independent least-squares problems ("rows", e.g. several starts of several targets) are
iterated together over vectors ``x`` of ``K`` variables within the box ``[lo, hi]``::

    minimise over x in [lo, hi]^K     c(x) = 0.5 (|r(x)|^2 + x^T P x)

with ``r(x)`` of ``m`` residuals (from a callable, with its Jacobian ``J = dr/dx``) and ``P`` a
constant positive semi-definite ``K x K`` penalty (a linear regulariser ``|S x|^2``, ``P = S^T S``).
The callable may return ``c = inf`` for an infeasible point: such a trial is rejected. The module
knows nothing of what ``r`` measures.

Every row keeps its own damping ``mu``, accepts or rejects its own steps and stops on its own. An
iteration:

* solves ``(J^T J + P + mu I) delta = -g`` (``g = J^T r + P x``) on the free variables (a variable
  at a bound whose gradient points outward is held: the projected Newton method of Bertsekas
  1982), at several dampings ``mu f`` (``f`` in :attr:`LMOptions.mu_factors`), and clips to the box;
* evaluates every trial point of every active row in ONE call without Jacobians (a parallel line
  search over the damping) and keeps each row's lowest accepted cost;
* updates ``mu`` by Nielsen's rule from the chosen trial (Madsen, Nielsen & Tingleff, *Methods for
  non-linear least squares problems*, 2004, sec. 3.2); a rejection raises it beyond the largest
  trial's damping, except that a rejection with a secant Jacobian first gets the exact one;
* after an accepted step whose gain ratio is at least :attr:`LMOptions.secant_rho` updates ``J`` by
  Broyden's rank-one secant formula; otherwise (or after a failed secant step) evaluates the exact
  Jacobians of the rows that go on, in one call.

A row stops when the caller's ``finished`` says so, or when ``mu > 1e10``, after
:attr:`LMOptions.max_stall` iterations each lowering its cost by less than ``stall_tol``, or
at a non-finite cost. With a ``fallback`` a row that stopped, or is slow after ``patience``
iterations, without being ``satisfied``, is replaced (once) by the fallback's start; its abandoned
state is returned too.

The cost of the caller's evaluation is assumed to be per call rather than per row (a batched
simulation), so the solver keeps the number of calls low: :class:`LMResult` counts them.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch

__all__ = ["LMEvaluation", "LMOptions", "LMResult", "levenberg_marquardt"]

_MU_INIT = 1e-3      # initial damping, relative to the largest diagonal entry of J^T J + P
_MU_MAX = 1e10       # a row whose damping exceeds this stops


@dataclass(frozen=True)
class LMEvaluation:
    """The caller's evaluation of ``n`` points.

    Attributes
    ----------
    residuals : torch.Tensor, shape ``(n, m)``
        ``r(x)`` (dimensionless).
    jacobian : torch.Tensor, shape ``(n, m, K)``, or None
        ``dr/dx`` (None when not requested).
    cost : torch.Tensor, shape ``(n,)``
        ``0.5 (|r|^2 + x^T P x)``, or ``inf`` where the point is infeasible.
    outputs : dict of str to torch.Tensor, each of shape ``(n,)``
        Per-point quantities the caller wants carried along with the accepted points (returned in
        :attr:`LMResult.outputs`, and passed to ``finished`` and ``satisfied``).
    """

    residuals: torch.Tensor
    jacobian: Optional[torch.Tensor]
    cost: torch.Tensor
    outputs: dict


@dataclass(frozen=True)
class LMOptions:
    """Settings of :func:`levenberg_marquardt`.

    Attributes
    ----------
    max_iter : int
        Iterations.
    stall_tol : float
        An iteration that lowers a row's cost by less than this fraction counts as a stall.
    max_stall : int
        A row stops after this many stalls in a row.
    secant : bool
        Broyden updates after well-predicted accepted steps (False: an exact Jacobian after every
        accepted step).
    mu_factors : tuple of float
        Damping multipliers of the trial steps evaluated together in each iteration.
    secant_rho : float
        Least gain ratio of an accepted step for a secant update.
    patience : int
        With a fallback, a row outside ``satisfied`` after this many iterations whose last
        relative gain was below 0.5 is replaced.
    solve_rows : int
        Rows of the damped systems solved at once (memory: ``solve_rows x T x K x K`` doubles);
        the iterates do not depend on it.
    """

    max_iter: int = 30
    stall_tol: float = 1e-2
    max_stall: int = 6
    secant: bool = True
    mu_factors: tuple = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)
    secant_rho: float = 0.5
    patience: int = 2
    solve_rows: int = 512


@dataclass(frozen=True)
class LMResult:
    """Final state of every row (``R'`` rows: the ``R`` starts, then the abandoned ones).

    Attributes
    ----------
    x : torch.Tensor, shape ``(R', K)``
        Final points.
    cost : torch.Tensor, shape ``(R',)``
    nit : torch.Tensor of int, shape ``(R',)``
        Iterations of each row (since its last replacement).
    outputs : dict of str to torch.Tensor, each of shape ``(R',)``
        The caller's outputs at ``x``.
    rows : numpy.ndarray of int, shape ``(R',)``
        Start index of each returned row (``0 .. R-1``, abandoned starts repeated).
    replaced : numpy.ndarray of bool, shape ``(R,)``
        Starts replaced by their fallback.
    n_jacobian_calls, n_trial_calls : int
        Calls of ``evaluate`` with and without Jacobians.
    n_jacobian_rows, n_trial_rows : int
        Points evaluated in them.
    """

    x: torch.Tensor
    cost: torch.Tensor
    nit: torch.Tensor
    outputs: dict
    rows: np.ndarray
    replaced: np.ndarray
    n_jacobian_calls: int
    n_trial_calls: int
    n_jacobian_rows: int
    n_trial_rows: int


def levenberg_marquardt(x0, evaluate: Callable[[torch.Tensor, torch.Tensor, bool], LMEvaluation],
                        penalty: torch.Tensor, lo: float, hi: float, options: LMOptions = LMOptions(), *,
                        finished: Optional[Callable[[dict, torch.Tensor, torch.Tensor], torch.Tensor]] = None,
                        satisfied: Optional[Callable[[dict, torch.Tensor], torch.Tensor]] = None,
                        fallback: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                        progress: bool = False, desc: str = "lm") -> LMResult:
    """Iterate the ``R`` rows of ``x0`` (see the module notes).

    Parameters
    ----------
    x0 : array_like, shape ``(R, K)``
        Starting points (clipped to the box).
    evaluate : callable
        ``evaluate(x (n, K), rows (n,) int tensor of start indices, jacobian: bool) -> LMEvaluation``.
    penalty : torch.Tensor, shape ``(K, K)``
        ``P`` (float64).
    lo, hi : float
        The box.
    options : LMOptions
    finished : callable, optional
        ``finished(outputs, cost, stall) -> (R,) bool``: rows that may stop (e.g. within a
        tolerance); ``stall`` counts each row's consecutive stalls.
    satisfied : callable, optional
        ``satisfied(outputs, cost) -> (R,) bool``: rows that never need their fallback.
    fallback : callable, optional
        ``fallback(rows (n,) numpy int) -> (n, K)`` replacement starts (NaN rows: none).
    progress, desc
        A tqdm progress bar (on stderr) and its label.

    Returns
    -------
    LMResult
    """
    opt = options
    x = torch.as_tensor(x0, dtype=torch.float64).clamp(lo, hi)
    R, K = x.shape
    StS = penalty
    all_rows = torch.arange(R)
    ev = evaluate(x, all_rows, True)
    res, J, cost = ev.residuals, ev.jacobian, ev.cost
    n_jac_rows, n_jac_calls, n_trial_rows, n_trial_calls = R, 1, 0, 0
    outs = {k: v.clone() for k, v in ev.outputs.items()}
    H = J.transpose(1, 2) @ J + StS
    mu = _MU_INIT * torch.diagonal(H, dim1=1, dim2=2).amax(1).clamp(min=1e-6)
    nu = torch.full((R,), 2.0, dtype=torch.float64)
    nit = torch.zeros(R, dtype=torch.long)
    stall = torch.zeros(R, dtype=torch.long)

    def is_done():
        stop = (mu > _MU_MAX) | (stall >= opt.max_stall) | ~torch.isfinite(cost)
        return stop if finished is None else finished(outs, cost, stall) | stop

    def in_tol():
        return torch.zeros(R, dtype=torch.bool) if satisfied is None else satisfied(outs, cost)

    done = is_done()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(opt.max_iter), desc=desc, unit="it", file=sys.stderr, leave=False)
    exact = torch.ones(R, dtype=torch.bool)          # J[r] is the exact Jacobian at x[r] (else a secant update)
    replaced = torch.zeros(R, dtype=torch.bool)
    last_gain = torch.full((R,), math.inf, dtype=torch.float64)
    abandoned: list[dict] = []
    fac = torch.as_tensor(opt.mu_factors, dtype=torch.float64)
    T = int(fac.numel())

    def refresh(need: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Exact Jacobians of the rows ``need``; hopeless starts swapped for their fallback (one call)."""
        nonlocal n_jac_rows, n_jac_calls
        swap = torch.zeros(0, dtype=torch.long)
        if fallback is not None:
            slow = (nit >= opt.patience) & (last_gain < 0.5)
            cand = (~replaced & ~in_tol() & (done | slow)).nonzero().squeeze(1)
            if cand.numel():
                x_fb = fallback(cand.numpy())                   # (n, K), NaN rows: no fallback
                has = torch.as_tensor(np.all(np.isfinite(x_fb), axis=1))
                swap = cand[has]
                if swap.numel():
                    abandoned.append({"x": x[swap].clone(), "cost": cost[swap].clone(), "nit": nit[swap].clone(),
                                      "outputs": {k: v[swap].clone() for k, v in outs.items()},
                                      "rows": swap.numpy().copy()})
                    x[swap] = torch.as_tensor(x_fb[has.numpy()], dtype=torch.float64).clamp(lo, hi)
                    replaced[swap] = True
                    need = need[~torch.isin(need, swap)]
        if need.numel() or swap.numel():
            rows_j = torch.cat([need, swap])
            ev_j = evaluate(x[rows_j], rows_j, True)
            J_new = ev_j.jacobian
            J[rows_j] = J_new
            exact[rows_j] = True
            n_jac_rows += int(rows_j.numel())
            n_jac_calls += 1
            if swap.numel():
                q = slice(need.numel(), None)
                res[swap], cost[swap] = ev_j.residuals[q], ev_j.cost[q]
                for k, v in outs.items():
                    v[swap] = ev_j.outputs[k][q]
                Hs = J_new[q].transpose(1, 2) @ J_new[q] + StS
                mu[swap] = _MU_INIT * torch.diagonal(Hs, dim1=1, dim2=2).amax(1).clamp(min=1e-6)
                nu[swap], nit[swap], stall[swap] = 2.0, 0, 0
                last_gain[swap] = math.inf
                done = is_done()
        return done

    if fallback is not None:
        done = refresh(torch.zeros(0, dtype=torch.long), done)
    for _ in range(int(opt.max_iter)):
        act = (~done).nonzero().squeeze(1)
        if act.numel() == 0:
            break
        A_ = act.numel()
        xa, Ja, ra = x[act], J[act], res[act]
        g = (Ja.transpose(1, 2) @ ra.unsqueeze(2)).squeeze(2) + xa @ StS    # J^T r + P x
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
        # the (A, T, K, K) systems in chunks of rows (a 10,000-row batch would need ~0.8 GB at once)
        delta = torch.empty(A_, T, K, dtype=torch.float64)
        for c0 in range(0, A_, opt.solve_rows):
            c = slice(c0, min(A_, c0 + opt.solve_rows))
            Am = Hf[c] + eye * diag[c].unsqueeze(3)
            delta[c] = torch.linalg.solve(Am, b[c, None, :, None].expand(Am.shape[0], T, K, 1)).squeeze(3)
        xn = (xa.unsqueeze(1) + delta).clamp(lo, hi)
        step = xn - xa.unsqueeze(1)
        pred = -((g.unsqueeze(1) * step).sum(2)
                 + 0.5 * (step.unsqueeze(2) @ Ha.unsqueeze(1) @ step.unsqueeze(3)).squeeze(3).squeeze(2))
        # all trial points of all active rows in ONE call without Jacobians
        rows_t = act.repeat_interleave(T)
        ev_n = evaluate(xn.reshape(A_ * T, K), rows_t, False)
        res_n = ev_n.residuals
        n_trial_rows += A_ * T
        n_trial_calls += 1
        cost_n = ev_n.cost.reshape(A_, T)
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
        stall[act] = torch.where(accept & (rel_gain > opt.stall_tol), torch.zeros_like(stall[act]),
                                 torch.where(stale, stall[act], stall[act] + 1))
        nit[act] += 1
        sel = act[accept]
        if sel.numel():
            a = flat[accept]
            s_acc = step.reshape(A_ * T, K)[a]
            y_acc = res_n[a] - ra[accept]
            x[sel] = xn.reshape(A_ * T, K)[a]
            res[sel], cost[sel] = res_n[a], cost_n.reshape(-1)[a]
            for k, v in outs.items():
                v[sel] = ev_n.outputs[k][a]
            # Broyden's (rank-one, least-change) secant update of the accepted rows' Jacobians
            Js = J[sel]
            corr = (y_acc - (Js @ s_acc.unsqueeze(2)).squeeze(2)) / (s_acc * s_acc).sum(1, keepdim=True).clamp(min=1e-300)
            J[sel] = Js + corr.unsqueeze(2) * s_acc.unsqueeze(1)
            exact[sel] = False
        done = is_done()
        # exact Jacobians where iterating goes on and the linear model was poor (or a secant step failed)
        good = torch.zeros(R, dtype=torch.bool)
        good[act] = accept & (rho >= opt.secant_rho) & opt.secant
        need = act[(~done[act]) & ((accept & ~good[act]) | stale)]
        done = refresh(need, done)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(active=int((~done).sum()))
    if bar is not None:
        bar.close()
    rows = np.arange(R)
    for ab in abandoned:
        x, cost, nit = torch.cat([x, ab["x"]]), torch.cat([cost, ab["cost"]]), torch.cat([nit, ab["nit"]])
        outs = {k: torch.cat([v, ab["outputs"][k]]) for k, v in outs.items()}
        rows = np.concatenate([rows, ab["rows"]])
    return LMResult(x=x, cost=cost, nit=nit, outputs=outs, rows=rows, replaced=replaced.numpy(),
                    n_jacobian_calls=n_jac_calls, n_trial_calls=n_trial_calls, n_jacobian_rows=n_jac_rows,
                    n_trial_rows=n_trial_rows)
