"""Maps of targets against the reachable set: the shooting map and the export grid.

Two questions about a grid of launch targets (:class:`sysid.control.targets.TargetGrid`) are
asked of the reachable set (:func:`sysid.control.reachable.reachable_set`):

* :func:`solve_target_map` (``python -m sysid.shoot --grid``): solve every target of a shooting
  problem in one batch, search the reachable set at the map's launch times (and beyond), say
  which targets lie inside it, and compare with the polynomial-decay families of the simple and
  rotordynamics models (:func:`sysid.control.sweep.sweep_poly`). The result, a
  :class:`TargetMap`, writes ``targets.csv``, ``targets.png``, ``reachable.csv``,
  ``reachable.png`` and ``summary.json``;
* :func:`reachable_grid` (the pipeline's ``reachable`` stage): search the full-stroke boundary
  of the rotordynamics model over :data:`SEARCH_T_RANGE`, then place an ``n_omega x n_t`` export
  grid inside the range of the set found, a margin away from its edges and never past the
  knot horizon (the firmware player brakes after the last knot). The result, a
  :class:`ReachableGrid`, gives the ``grid.json`` content.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from sysid._defaults import REACHABLE_MODES
from sysid._errors import InputError
from sysid.control.reachable import ReachableSet, family_area, reachable_set
from sysid.control.shooting import DEFAULT_HORIZON, ShootingProblem, ShootingResult
from sysid.control.targets import TargetGrid, linear_axis
from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams

__all__ = ["TargetMap", "solve_target_map", "targets_csv", "csv_float", "ReachableGrid", "reachable_grid", "SEARCH_T_RANGE",
           "REACHABLE_MODES"]

#: Launch times [s] of the export grid's first boundary search (extended beyond, see reachable_set).
SEARCH_T_RANGE = (0.03, 0.15)
#: Where :func:`solve_target_map` searches the reachable set (module notes of sysid.shoot):
#: ``REACHABLE_MODES`` of :mod:`sysid._defaults`, imported above.


# ============================================================================ the shooting map
def csv_float(v) -> str:
    """A CSV cell of a float: its shortest exact ``repr``, or empty for NaN and infinities."""
    v = float(v)
    return repr(v) if math.isfinite(v) else ""


def targets_csv(result: ShootingResult, reachable: Optional[np.ndarray] = None) -> str:
    """``targets.csv``: one row per target (``repr`` floats, empty where not launched).

    Columns: ``target_omega_rad_s, target_t_launch_s, omega_launch_rad_s, t_launch_s,
    theta_launch_rad, error_omega_rad_s, error_t_s, distance, converged, reachable, full_stroke,
    peak_tension_N, min_tension_N, iterations, attempts, knot_00_N ... knot_{K-1}_N``.
    """
    K = result.knots.shape[1]
    width = max(2, len(str(K - 1)))
    cols = ["target_omega_rad_s", "target_t_launch_s", "omega_launch_rad_s", "t_launch_s", "theta_launch_rad",
            "error_omega_rad_s", "error_t_s", "distance", "converged", "reachable", "full_stroke", "peak_tension_N",
            "min_tension_N", "iterations", "attempts"] + [f"knot_{k:0{width}d}_N" for k in range(K)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)

    f = csv_float
    full = result.full_stroke
    for i in range(result.n_targets):
        reach = "" if reachable is None else ("true" if reachable[i] else "false")
        w.writerow([f(result.targets[i, 0]), f(result.targets[i, 1]), f(result.omega[i]), f(result.t_launch[i]),
                    f(result.theta_launch[i]), f(result.error_omega[i]), f(result.error_t[i]), f(result.distance[i]),
                    "true" if result.converged[i] else "false", reach, "true" if full[i] else "false",
                    f(result.peak_tension[i]), f(result.min_tension[i]), int(result.iterations[i]),
                    int(result.attempts[i])] + [repr(float(v)) for v in result.knots[i]])
    return buf.getvalue()


@dataclass(frozen=True)
class TargetMap:
    """A solved target map (:func:`solve_target_map`).

    Attributes
    ----------
    model : AbstractHybridModel
    params : CatapultParams
    problem : ShootingProblem
        The problem that was solved (its targets ``(N, 2)``, knot grid, angle bounds).
    result : ShootingResult
        The batched solve.
    reachable_set : ReachableSet or None
        The set searched (None with ``reachable="off"``).
    reachable : numpy.ndarray of bool, shape ``(N,)``, or None
        Which targets lie in the set (the fizzle band counts when launches before ``theta_k``
        are allowed).
    sweeps : dict of str to SweepResult
        ``"simple model"`` and ``"rotor model"`` polynomial-decay families.
    allow_fizzle : bool
        The problem accepted launches before the spring's end (``full_stroke=False``).
    map_wall_time_s, total_wall_time_s : float
        Wall time of the batched solve, and of everything [s].
    """

    model: AbstractHybridModel
    params: CatapultParams
    problem: ShootingProblem
    result: ShootingResult
    reachable_set: Optional[ReachableSet]
    reachable: Optional[np.ndarray]
    sweeps: dict = field(default_factory=dict)
    allow_fizzle: bool = False
    map_wall_time_s: float = 0.0
    total_wall_time_s: float = 0.0

    @property
    def n_reachable(self) -> Optional[int]:
        """Targets inside the reachable set (None without a set)."""
        return None if self.reachable is None else int(self.reachable.sum())

    @property
    def n_reachable_converged(self) -> Optional[int]:
        """Converged targets inside the reachable set (None without a set)."""
        return None if self.reachable is None else int((self.result.converged & self.reachable).sum())

    def summary(self, head: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
        """``summary.json``'s content (JSON-ready); ``head`` items (e.g. the config file) follow ``model``."""
        problem, result, rs = self.problem, self.result, self.reachable_set
        t_grid = np.unique(problem.targets[:, 1])
        n_reach, n_reach_conv = self.n_reachable, self.n_reachable_converged
        outside_conv = None if self.reachable is None else int((result.converged & ~self.reachable).sum())
        return {
            "model": self.model.name, **dict(head or {}),
            "grid": {"omega_rad_s": [float(problem.targets[:, 0].min()), float(problem.targets[:, 0].max()),
                                     int(np.unique(problem.targets[:, 0]).size)],
                     "t_launch_s": [float(t_grid.min()), float(t_grid.max()), int(t_grid.size)]},
            "n_targets": result.n_targets,
            "n_converged": int(result.converged.sum()),
            "n_reachable": n_reach,
            "n_reachable_converged": n_reach_conv,
            "success_rate_reachable": (n_reach_conv / n_reach) if n_reach else None,
            "n_converged_outside_boundary": outside_conv,
            "tolerance": {"omega_rad_s": result.tolerances[0], "t_s": result.tolerances[1]},
            "full_stroke_required": not self.allow_fizzle,
            "map_wall_time_s": self.map_wall_time_s,
            "time_per_target_s": self.map_wall_time_s / max(result.n_targets, 1),
            "median_iterations": float(np.median(result.iterations)),
            "n_simulations": result.n_simulations,
            "reachable": rs.summary() if rs is not None else None,
            "sweeps": {k: v.summary() for k, v in self.sweeps.items()},
            "areas_rad": {**({"reachable_full_stroke": rs.area(), "reachable_up_to_horizon": rs.area(problem.horizon)}
                             if rs is not None else {}),
                          **{k: family_area(v.t_launch, v.omega_launch) for k, v in self.sweeps.items()}},
            "total_wall_time_s": self.total_wall_time_s,
        }

    def write(self, out_dir: Path | str, summary: Mapping[str, Any], *, what: str = "output") -> list[str]:
        """Write the map's files into ``out_dir`` all-or-nothing; returns their names.

        ``summary`` is the ``summary.json`` content (:meth:`summary`); ``what`` names the folder
        in error messages.
        """
        from sysid._cli import AtomicOutputs
        from sysid.plotting.reachable import reachable_figure
        from sysid.plotting.shooting import targets_figure

        out_dir = Path(out_dir)
        rs = self.reachable_set
        csv_text = targets_csv(self.result, self.reachable)
        fig_t = targets_figure(self.result, self.model, self.params)
        fig_r = reachable_figure(rs, self.sweeps, self.result) if rs is not None else None
        json_text = json.dumps(dict(summary), indent=2, allow_nan=False) + "\n"
        names = ["targets.csv", "targets.png"] + (["reachable.csv", "reachable.png"] if rs is not None else [])
        with AtomicOutputs() as out:
            out.stage(out_dir / "targets.csv", lambda tmp: tmp.write_text(csv_text), what=what)
            out.stage(out_dir / "targets.png", lambda tmp: fig_t.savefig(tmp, format="png", dpi=110), what=what)
            if rs is not None:
                out.stage(out_dir / "reachable.csv", lambda tmp: tmp.write_text(rs.csv_text()), what=what)
                out.stage(out_dir / "reachable.png", lambda tmp: fig_r.savefig(tmp, format="png", dpi=110),
                          what=what)
            out.stage(out_dir / "summary.json", lambda tmp: tmp.write_text(json_text), what=what)
        return names + ["summary.json"]


def solve_target_map(problem: ShootingProblem, *, reachable: str = "extend", progress: bool = False) -> TargetMap:
    """Solve a map of targets and place it against the reachable set (module notes).

    Parameters
    ----------
    problem : ShootingProblem
        The targets ``(N, 2)`` (usually a :class:`~sysid.control.targets.TargetGrid`'s) with the
        model, parameters, knot grid and angle bounds.
    reachable : {"extend", "grid", "off"}
        Search the reachable set at the map's launch times and beyond (``extend``), at those
        times only (``grid``), or not at all (``off``).
    progress : bool
        Progress bars (stderr).

    Returns
    -------
    TargetMap

    Notes
    -----
    The fizzle band of the set counts as reachable when the problem accepts launches before the
    spring's end (``full_stroke=False``) or its angle bounds reach below ``theta_k``.
    """
    from sysid import make_model
    from sysid.control.sweep import DEFAULT_GRID, DEFAULT_N_RANGE, DEFAULT_TD_RANGE, sweep_poly

    if reachable not in REACHABLE_MODES:
        raise InputError(f"target map: reachable must be one of {', '.join(REACHABLE_MODES)}, got {reachable!r}")
    model, params = problem.model, problem.params
    t0 = time.perf_counter()
    result = problem.solve(progress=progress)
    t_map = time.perf_counter() - t0
    t_grid = np.unique(problem.targets[:, 1])
    rs = None
    if reachable != "off":
        rs = reachable_set(model, params, t_grid, knot_dt=problem.knot_dt, horizon=problem.horizon,
                           extend=(reachable == "extend"), extra_knots=result.knots[result.converged],
                           progress=progress)
    td = np.linspace(*DEFAULT_TD_RANGE, DEFAULT_GRID[0])
    nn = np.linspace(*DEFAULT_N_RANGE, DEFAULT_GRID[1])
    sweeps = {f"{name} model": sweep_poly(make_model(name), params, td, nn) for name in ("simple", "rotor")}
    allow_fizzle = not problem.full_stroke
    fizzle = bool(allow_fizzle or (problem._th_lo < float(params.extensor.theta_k) - 1e-6).any())
    reach = rs.contains(problem.targets[:, 0], problem.targets[:, 1], fizzle=fizzle) if rs is not None else None
    return TargetMap(model=model, params=params, problem=problem, result=result, reachable_set=rs, reachable=reach,
                     sweeps=sweeps, allow_fizzle=allow_fizzle, map_wall_time_s=t_map,
                     total_wall_time_s=time.perf_counter() - t0)


# ============================================================================ the export grid
@dataclass(frozen=True)
class ReachableGrid:
    """An export grid placed inside a reachable set (:func:`reachable_grid`).

    Attributes
    ----------
    reachable_set : ReachableSet
        The full-stroke set searched.
    grid : TargetGrid
        The export grid (full-precision bounds).
    inside : numpy.ndarray of bool, shape ``(NW * NT,)``
        Which of ``grid.targets()`` (launch rate major) lie in the set.
    """

    reachable_set: ReachableSet
    grid: TargetGrid
    inside: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """The grid, its ``--grid`` arguments and every target with its verdict (``grid.json``)."""
        tg = self.grid.targets()
        return {**self.grid.to_dict(), "args": self.grid.args(), "n_targets": int(tg.shape[0]),
                "n_inside": int(self.inside.sum()),
                "targets": [{"omega_rad_s": float(w), "t_launch_s": float(t), "reachable": bool(c)}
                            for (w, t), c in zip(tg, self.inside)]}


def reachable_grid(model: AbstractHybridModel, params: CatapultParams, *, n_search: int, n_omega: int, n_t: int,
                   omega_margin: float, t_margin: float, horizon: float = DEFAULT_HORIZON, max_iter: int = 25,
                   continuation_rounds: int = 1, progress: bool = False) -> ReachableGrid:
    """The full-stroke reachable set and an export grid inside it (module notes).

    Parameters
    ----------
    model, params
        Hybrid model and parameter set.
    n_search : int
        Launch times of the boundary search, evenly over :data:`SEARCH_T_RANGE` (extended by the
        search to the fastest and latest launches).
    n_omega, n_t : int
        Size of the export grid.
    omega_margin, t_margin : float
        Distance of the grid from the set's extreme launch rates [rad/s] and times [s].
    horizon : float
        Time of the last knot [s]: the grid's launch times stay below it by ``t_margin``.
    max_iter, continuation_rounds : int
        Of :func:`~sysid.control.reachable.reachable_set`.
    progress : bool
        Progress bars (stderr).

    Raises
    ------
    RuntimeError
        The set found leaves no room for a grid.
    """
    rs = reachable_set(model, params, linear_axis(*SEARCH_T_RANGE, int(n_search)), fizzle=False,
                       max_iter=int(max_iter), continuation_rounds=int(continuation_rounds), extend=True,
                       progress=progress)
    tn = [t for t, a, b in zip(rs.t, rs.omega_min, rs.omega_max) if np.isfinite(a) and np.isfinite(b)]
    t_lo = float(rs.t_fastest) + t_margin
    t_hi = float(max(tn)) if tn else float(rs.t_latest)
    t_hi = min(t_hi, float(rs.t_latest), float(horizon)) - t_margin
    w_lo = float(np.nanmin(rs.omega_min)) + omega_margin
    w_hi = float(np.nanmax(rs.omega_max)) - omega_margin
    if not (t_hi > t_lo and w_hi > w_lo):
        raise RuntimeError(f"reachable set too small for a grid (t {t_lo:.4f}..{t_hi:.4f} s, "
                           f"omega {w_lo:.2f}..{w_hi:.2f} rad/s)")
    grid = TargetGrid(w_lo, w_hi, int(n_omega), t_lo, t_hi, int(n_t))
    tg = grid.targets()
    return ReachableGrid(reachable_set=rs, grid=grid, inside=rs.contains(tg[:, 0], tg[:, 1]))
