"""Sampling the simulator's dense output between its points: the cubic Hermite interpolant.

The dense trajectory of :func:`sysid.solver.simulator.simulate` holds, per row, the state at
every accepted step (about ``dt`` apart), and at each hybrid transition two points at the same
time: the state before the jump, then the reset state. Between two points the leg angle is
interpolated by the cubic Hermite polynomial that matches theta and theta_dot at both ends, so the
sampled angle is C1 and its time derivatives are available in closed form; the interval that ends
at a transition ends on the pre-jump point, the one that starts there starts on the reset state
(a query at the transition's time takes the reset state). Outside the simulated span the leg is at
rest at ``theta0`` before the first point (the command starts at ``t = 0``), and after the last
point (the launch, or the horizon) the angle is extrapolated at the last rate *before* the last
transition: at a launch that is the launch rate ``omega_launch`` (a re-tension impact's reset
state has a lower ``theta_dot``). A failed row's samples after its last point are NaN.

Two forms, for two kinds of caller:

* :func:`hermite` (numpy, one row): value, first and second derivative of the interpolant; the
  trial fit uses the derivatives for its closed-form offset Jacobian. :class:`DenseRows` holds
  the rows of one :class:`~sysid.solver.simulator.SimResult` for it.
* :func:`sample_trajectory` (torch, a batch, differentiable): the Hermite value and the linear
  interpolant of the simulated rate, for training and evaluating the residual network.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["DenseRows", "hermite", "sample_trajectory"]


def hermite(td: np.ndarray, y: np.ndarray, v: np.ndarray, tq: np.ndarray,
            y0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite value, first and second derivative of the samples ``(td, y, v)`` at ``tq``.

    Parameters
    ----------
    td : ndarray, shape (N,)
        Non-decreasing sample times [s]; at a repeated time (a transition: pre-jump point, then
        reset state) the interval before ends on the first point and queries at or after it use
        the last.
    y, v : ndarray, shape (N,)
        Values and their time derivatives at ``td`` (theta [rad], theta_dot [rad/s]).
    tq : ndarray, shape (M,)
        Query times [s].
    y0 : float
        Value before ``td[0]`` (at rest: derivatives 0).

    Returns
    -------
    value, rate, acceleration : ndarray, shape (M,)
        After ``td[-1]`` the value is extrapolated at the constant rate ``v[-1]`` (acceleration 0).
    """
    val = np.full(tq.shape, float(y0))
    der = np.zeros(tq.shape)
    acc = np.zeros(tq.shape)
    if td.size == 0:
        return val, der, acc
    after = tq >= td[-1]
    val[after] = y[-1] + v[-1] * (tq[after] - td[-1])
    der[after] = v[-1]
    inside = (tq >= td[0]) & ~after
    if td.size >= 2 and inside.any():
        tt = tq[inside]
        i = np.clip(np.searchsorted(td, tt, side="right") - 1, 0, td.size - 2)
        h = td[i + 1] - td[i]
        s = (tt - td[i]) / h
        y0_, y1_, v0, v1 = y[i], y[i + 1], v[i] * h, v[i + 1] * h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        val[inside] = h00 * y0_ + h10 * v0 + h01 * y1_ + h11 * v1
        der[inside] = (d00 * y0_ + d10 * v0 + d01 * y1_ + d11 * v1) / h
        acc[inside] = (a00 * y0_ + a10 * v0 + a01 * y1_ + a11 * v1) / (h * h)
    return val, der, acc


class DenseRows:
    """The dense rows of one simulation as numpy arrays, sampled with :func:`hermite`.

    Parameters
    ----------
    result : SimResult
        A dense result (``simulate(..., dense=True)``), ``B`` rows.
    theta0 : float
        Rest angle [rad] (the value before a row's first point).

    Attributes
    ----------
    rows : list of tuple
        Per row ``(t, theta, theta_dot, x_dot)``, each ``(N_i,)``, non-decreasing ``t``: a
        transition inside the row is its pre-jump point and its reset state at the same time; at
        the row's last time only the first point is kept (at a launch the pre-jump state, so that
        the rate after the last point is the launch rate).
    launched : ndarray of bool, shape (B,)
    t_launch : ndarray, shape (B,)
        Simulated launch time [s] (command time).
    """

    def __init__(self, result, theta0: float):
        tr = result.trajectory
        t = tr.t.detach().cpu().numpy()
        x = tr.x.detach().cpu().numpy()
        valid = tr.valid.cpu().numpy()
        self.theta0 = float(theta0)
        self.rows = []
        for i in range(t.shape[0]):
            v = valid[i]
            ti, th, om, xd = t[i][v], x[i][v, 0], x[i][v, 1], x[i][v, 3]
            n = int(np.searchsorted(ti, ti[-1], side="left")) + 1 if ti.size else 0
            self.rows.append((ti[:n], th[:n], om[:n], xd[:n]))
        self.launched = result.launched.cpu().numpy()
        self.t_launch = result.t_launch.detach().cpu().numpy()

    def __len__(self) -> int:
        return len(self.rows)

    def eval(self, i: int, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta [rad], theta_dot [rad/s], theta_ddot [rad/s^2] of row ``i`` at command times ``ts`` ``(M,)``."""
        td, th, om, _ = self.rows[i]
        return hermite(td, th, om, ts, self.theta0)

    def eval_rate(self, i: int, ts: np.ndarray) -> np.ndarray:
        """theta_dot at ``ts`` (the Hermite derivative of theta; consistent with :meth:`eval`)."""
        return self.eval(i, ts)[1]

    def peak_rotor_speed(self, i: int) -> float:
        """Largest rotor speed ``|x_dot|`` [m/s] of row ``i`` over its dense points."""
        xd = self.rows[i][3]
        return float(np.max(np.abs(xd))) if xd.size else 0.0


def sample_trajectory(traj, tq: torch.Tensor, theta0: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Simulated ``theta`` [rad] and ``theta_dot`` [rad/s] at command times ``tq`` ``(B, M)`` (differentiable).

    ``traj`` is a dense :class:`sysid.solver.simulator.Trajectory` (``t`` ``(B, N)`` non-decreasing
    per row, ``x`` ``(B, N, 4)``). theta is the cubic Hermite interpolant of ``(theta, theta_dot)``
    (as :func:`hermite`), theta_dot the linear interpolant of the simulated rate (smooth in the
    network's parameters, no second derivative of the interpolant). An interval that ends at a
    transition ends on its pre-jump point; a query at the transition's time takes the reset state
    (a zero-length interval, where one is reached, takes its left point). Before ``t = 0`` the leg
    rests at ``theta0``; after a row's last time theta is extrapolated at the rate of the first
    point at that time (at a launch the pre-jump rate, ``omega_launch``), and a failed row
    (``traj.failed``) gives NaN there.
    """
    t, th, om = traj.t, traj.x[..., 0], traj.x[..., 1]
    N = t.shape[1]
    t_last = t[:, -1:]
    idx = (torch.searchsorted(t.contiguous(), tq.contiguous(), right=True) - 1).clamp(0, max(N - 2, 0))
    i1 = (idx + 1).clamp(max=N - 1)
    t0, t1 = t.gather(1, idx), t.gather(1, i1)
    y0, y1, v0, v1 = th.gather(1, idx), th.gather(1, i1), om.gather(1, idx), om.gather(1, i1)
    h = t1 - t0
    ok = h > 0
    hs = torch.where(ok, h, torch.ones_like(h))
    s = ((tq - t0) / hs).clamp(0.0, 1.0)
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    val = h00 * y0 + h10 * v0 * hs + h01 * y1 + h11 * v1 * hs
    rate = v0 + s * (v1 - v0)
    val = torch.where(ok, val, y0)
    rate = torch.where(ok, rate, v0)
    after = tq >= t_last
    il = torch.searchsorted(t.contiguous(), t_last.contiguous(), right=False).clamp(max=N - 1)
    th_l, om_l = th.gather(1, il).expand_as(tq), om.gather(1, il).expand_as(tq)
    val = torch.where(after, th_l + om_l * (tq - t_last), val)
    rate = torch.where(after, om_l, rate)
    failed = getattr(traj, "failed", None)
    if failed is not None and bool(failed.any()):
        gone = failed[:, None] & (tq > t_last)
        val = torch.where(gone, torch.full_like(val, float("nan")), val)
        rate = torch.where(gone, torch.full_like(rate, float("nan")), rate)
    before = tq < t[:, :1]
    val = torch.where(before, torch.full_like(val, theta0), val)
    rate = torch.where(before, torch.zeros_like(rate), rate)
    return val, rate
