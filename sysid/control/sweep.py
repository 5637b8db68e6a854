"""Sweeps of the polynomial force decay over ``(t_d, n)``: the paper's Fig. 4 (a/b, d/e).

A sweep simulates the eq. 7 command ``f0 (1 - (t/t_d)^n)`` (``f0 = F_bal`` for the simple
model, ``f_max`` for the rotordynamics model, by default) on a rectangular grid of decay
times ``t_d`` [s] and exponents ``n`` in ONE batched call of :func:`sysid.solver.simulator.simulate`
(grids larger than ``chunk`` rows are split into batches of that size, with a progress bar),
and reports the launch time and launch rate of every grid point and their ranges.

Public API: :func:`sweep_poly` -> :class:`SweepResult` (``.summary()``, ``.csv_text()``: the
``sweep.csv`` columns :data:`CSV_COLUMNS`); the figure is :func:`sysid.plotting.sweep.sweep_figure`. ``python -m sysid.sweep``
(:mod:`sysid.sweep`) is the command line over these.
"""

from __future__ import annotations

import csv
import io
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np
import torch

from sysid._defaults import DEFAULT_N_RANGE, DEFAULT_SWEEP_POINTS, DEFAULT_TD_RANGE
from sysid._errors import InputError
from sysid.model.hybrid import AbstractHybridModel, full_stroke
from sysid.model.params import CatapultParams
from sysid.model.profiles import PolyDecay
from sysid.solver.simulator import DEFAULT_DT, DEFAULT_T_END, simulate

__all__ = ["SweepResult", "sweep_poly", "DEFAULT_TD_RANGE", "DEFAULT_N_RANGE", "DEFAULT_GRID",
           "CSV_COLUMNS"]

# the t_d range [s] (the paper's Fig. 4), the exponent range and the (NT, NN) points: sysid._defaults
DEFAULT_GRID = DEFAULT_SWEEP_POINTS
DEFAULT_CHUNK = 8192             # rows per simulate() call (one call for every grid up to this size)
CSV_COLUMNS = ("t_d_s", "n", "launched", "t_launch_s", "omega_launch_rad_s")


@dataclass
class SweepResult:
    """Outcome of a ``(t_d, n)`` sweep on an ``NT x NN`` grid.

    Attributes
    ----------
    model : str
        ``"simple"`` or ``"rotor"``.
    t_d : numpy.ndarray, shape ``(NT,)``
        Decay times [s].
    n : numpy.ndarray, shape ``(NN,)``
        Exponents [-].
    f0 : float
        Initial command [N].
    launched : numpy.ndarray of bool, shape ``(NT, NN)``
        The leg launched before the simulation horizon.
    t_launch, omega_launch, theta_launch : numpy.ndarray, shape ``(NT, NN)``
        Launch time [s], launch rate [rad/s], launch angle [rad] (NaN where not launched).
    theta_k : float
        Spring-end angle [rad] (a launch at ``theta_k`` is a full stroke).
    wall_time_s : float
        Wall-clock time of the simulation [s].
    """

    model: str
    t_d: np.ndarray
    n: np.ndarray
    f0: float
    launched: np.ndarray
    t_launch: np.ndarray
    omega_launch: np.ndarray
    theta_launch: np.ndarray
    theta_k: float
    wall_time_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def full_stroke(self) -> np.ndarray:
        """``(NT, NN)`` bool: launched at the spring's end ``theta_k`` (to ``FULL_STROKE_EPS``)."""
        return full_stroke(self.launched, self.theta_launch, self.theta_k)

    def _range(self, values: np.ndarray) -> dict[str, Any]:
        ok = self.launched & np.isfinite(values)
        if not ok.any():
            return {"min": None, "max": None, "spread": None, "argmin": None, "argmax": None}
        v = np.where(ok, values, np.nan)
        i_min = np.unravel_index(np.nanargmin(v), v.shape)
        i_max = np.unravel_index(np.nanargmax(v), v.shape)
        lo, hi = float(v[i_min]), float(v[i_max])
        return {"min": lo, "max": hi, "spread": hi - lo,
                "argmin": {"t_d_s": float(self.t_d[i_min[0]]), "n": float(self.n[i_min[1]])},
                "argmax": {"t_d_s": float(self.t_d[i_max[0]]), "n": float(self.n[i_max[1]])}}

    def area(self) -> float:
        """Area [rad] of the family's launches in the ``(t_launch, omega)`` plane (:func:`~sysid.control.reachable.family_area`)."""
        from sysid.control.reachable import family_area

        return family_area(self.t_launch, self.omega_launch)

    def summary(self) -> dict[str, Any]:
        """JSON-ready ranges: ``omega_launch_rad_s`` and ``t_launch_s`` each with ``min, max, spread``
        and the grid points ``argmin``/``argmax`` where they occur; counts; grid; timing."""
        return {
            "model": self.model,
            "f0_N": self.f0,
            "grid": {"t_d_s": [float(self.t_d[0]), float(self.t_d[-1]), int(self.t_d.size)],
                     "n": [float(self.n[0]), float(self.n[-1]), int(self.n.size)]},
            "n_points": int(self.launched.size),
            "n_launched": int(self.launched.sum()),
            "n_full_stroke": int(self.full_stroke.sum()),
            "omega_launch_rad_s": self._range(self.omega_launch),
            "t_launch_s": self._range(self.t_launch),
            "wall_time_s": self.wall_time_s,
            **self.meta,
        }

    def rows(self):
        """Yield ``(t_d, n, launched, t_launch, omega_launch)`` per grid point, ``t_d``-major."""
        for i, td in enumerate(self.t_d):
            for j, nn in enumerate(self.n):
                yield (float(td), float(nn), bool(self.launched[i, j]), float(self.t_launch[i, j]),
                       float(self.omega_launch[i, j]))

    def csv_text(self) -> str:
        """``sweep.csv`` content: header :data:`CSV_COLUMNS`, one row per grid point (``t_d``-major);
        floats in ``repr`` form, empty launch fields where the leg did not launch."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for td, nn, ok, tl, om in self.rows():
            w.writerow([repr(td), repr(nn), "true" if ok else "false",
                        repr(tl) if ok else "", repr(om) if ok else ""])
        return buf.getvalue()


def sweep_poly(model: AbstractHybridModel, params: CatapultParams, t_d: Sequence[float], n: Sequence[float], *,
               f0: Optional[float] = None, dt: float = DEFAULT_DT, t_end: float = DEFAULT_T_END,
               chunk: int = DEFAULT_CHUNK, progress: bool = False) -> SweepResult:
    """Simulate the polynomial decay on the grid ``t_d x n`` (batched, no gradients).

    Parameters
    ----------
    model
        :class:`sysid.SimpleModel` or :class:`sysid.RotorModel`.
    params
        Parameter set.
    t_d : sequence of float, shape ``(NT,)``
        Decay times [s], each > 0.
    n : sequence of float, shape ``(NN,)``
        Exponents, each > 0.
    f0
        Initial command [N] (default: ``model.default_f0(params)``: ``F_bal`` for the simple
        model, ``f_max`` for the rotordynamics model).
    dt, t_end
        Simulator step and horizon [s] (the :func:`sysid.solver.simulator.simulate` defaults).
    chunk
        Rows per ``simulate`` call; the grid is one call when ``NT * NN <= chunk``.
    progress
        Show a tqdm progress bar over the chunks (only when there is more than one).

    Returns
    -------
    SweepResult
    """
    t_d = np.asarray(t_d, dtype=float).reshape(-1)
    n = np.asarray(n, dtype=float).reshape(-1)
    if t_d.size == 0 or n.size == 0:
        raise InputError("sweep: the grid is empty")
    if not (np.all(np.isfinite(t_d)) and np.all(t_d > 0)):
        raise InputError("sweep: every t_d must be a positive number [s]")
    if not (np.all(np.isfinite(n)) and np.all(n > 0)):
        raise InputError("sweep: every n must be a positive number")
    if f0 is None:
        f0 = float(model.default_f0(params))
    TD, NN = np.meshgrid(t_d, n, indexing="ij")
    td_flat, n_flat = TD.reshape(-1), NN.reshape(-1)
    total = td_flat.size
    out = {k: np.full(total, np.nan) for k in ("t", "om", "th")}
    launched = np.zeros(total, dtype=bool)
    starts = list(range(0, total, max(int(chunk), 1)))
    bar = None
    if progress and len(starts) > 1:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc=f"sweep {model.name}", unit="run", file=sys.stderr)
    t0 = time.perf_counter()
    with torch.no_grad():
        for s in starts:
            e = min(s + chunk, total)
            prof = PolyDecay(torch.full((e - s,), float(f0), dtype=torch.float64),
                             torch.as_tensor(td_flat[s:e]), torch.as_tensor(n_flat[s:e]))
            r = simulate(model, params, prof, dt=dt, t_end=t_end, throw=False)
            launched[s:e] = r.launched.numpy()
            out["t"][s:e] = r.t_launch.numpy()
            out["om"][s:e] = r.omega_launch.numpy()
            out["th"][s:e] = r.theta_launch.numpy()
            if bar is not None:
                bar.update(e - s)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    shape = TD.shape
    return SweepResult(model=model.name, t_d=t_d, n=n, f0=float(f0), launched=launched.reshape(shape),
                       t_launch=out["t"].reshape(shape), omega_launch=out["om"].reshape(shape),
                       theta_launch=out["th"].reshape(shape), theta_k=float(params.extensor.theta_k),
                       wall_time_s=wall)
