"""Training data of the inverse model: the shooting solver's verdicts over a target grid.

:func:`shooting_table` solves a grid of targets ``(omega*, t*)`` over the target box with the
batched shooting solver (:class:`sysid.control.shooting.ShootingProblem`, full stroke) on the model the
inverse is trained for. It gives two things:

* **pairs** ``(y, u)``: every admissible solve (launched at full stroke) is an exact inverse
  sample: the knots ``u`` produce the outcome ``y = (omega, t_launch)`` *achieved* (not the
  target asked for). They warm-start the network (supervised) and are the fallback of a
  training target whose predicted knots do not launch;
* **reachability labels**: a grid target is reachable if the solver converged on it (within
  0.5 rad/s and 1 ms); every achieved point is reachable too (it lies on the boundary when the
  target was not reached). The reachability head is fitted to these labels, i.e. calibrated
  against the shooting solver's reachable set.

:class:`InverseDataModule` samples training targets around the achieved points (uniform jitter of
``jitter`` grid cells; :meth:`InverseDataModule.set_pool` replaces them, e.g. by the switch
family's outcomes, :mod:`learned.inversion.family`) and validates on the centres of grid cells whose four corners converged
(targets the training set never holds). The table is cached (``.npz``, written atomically) under
``cache_dir`` (default: the trainer's ``default_root_dir``), keyed by a digest of the parameter
set, the model's weights, the box and the grid, so a rerun or a resumed run does not solve it again.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, RandomSampler, TensorDataset

from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import DEFAULT_KNOT_DT
from sysid.control.shooting import DEFAULT_HORIZON, ShootingProblem
from sysid._threads import torch_threads
from sysid.control.targets import TargetGrid

from learned.inversion.network import DEFAULT_BOX

__all__ = ["ShootingTable", "shooting_table", "InverseDataModule"]


@dataclass
class ShootingTable:
    """Shooting solutions over a target grid (arrays over the ``N`` grid targets).

    ``targets`` ``(N, 2)`` asked; ``knots`` ``(N, K)`` [N]; ``achieved`` ``(N, 2)`` (NaN if not
    launched); ``admissible`` (launched at full stroke), ``converged`` (within tolerance); ``shape``
    ``(n_t, n_omega)`` of the grid; ``knot_dt`` [s]; ``wall_time_s`` of the solve.
    """

    targets: np.ndarray
    knots: np.ndarray
    achieved: np.ndarray
    admissible: np.ndarray
    converged: np.ndarray
    shape: tuple[int, int]
    knot_dt: float
    wall_time_s: float

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact inverse samples ``(achieved (M, 2), knots (M, K))`` of the admissible solves."""
        ok = self.admissible & np.all(np.isfinite(self.achieved), axis=1)
        return self.achieved[ok], self.knots[ok]

    def labels(self) -> tuple[np.ndarray, np.ndarray]:
        """Reachability labels ``(points (P, 2), y (P,) in {0, 1})``: grid verdicts and achieved points."""
        pa, _ = self.pairs()
        return (np.concatenate([self.targets, pa]),
                np.concatenate([self.converged.astype(float), np.ones(len(pa))]))

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp.npz")
        os.close(fd)
        try:
            np.savez(tmp, targets=self.targets, knots=self.knots, achieved=self.achieved, admissible=self.admissible,
                     converged=self.converged, shape=np.array(self.shape), knot_dt=self.knot_dt,
                     wall_time_s=self.wall_time_s)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path: Path) -> "ShootingTable":
        with np.load(path) as z:
            return cls(z["targets"], z["knots"], z["achieved"], z["admissible"].astype(bool), z["converged"].astype(bool),
                       tuple(int(v) for v in z["shape"]), float(z["knot_dt"]), float(z["wall_time_s"]))


def shooting_table(model: AbstractHybridModel, params: CatapultParams, box: Sequence[float] = DEFAULT_BOX,
                   grid: Sequence[int] = (16, 16), *, knot_dt: float = DEFAULT_KNOT_DT,
                   horizon: float = DEFAULT_HORIZON, progress: bool = True) -> ShootingTable:
    """Solve the ``grid = (n_omega, n_t)`` targets over ``box`` in one batched shooting problem."""
    n_w, n_t = (int(v) for v in grid)
    tg = TargetGrid.from_box(box, n_w, n_t).targets(fastest="omega")   # rows reshape to (n_t, n_w, 2)
    with torch_threads(1):
        res = ShootingProblem(model, params, tg, knot_dt=knot_dt, horizon=horizon).solve(progress=progress)
    return ShootingTable(tg, res.knots, np.stack([res.omega, res.t_launch], axis=1), res.admissible & res.launched,
                         res.converged, (n_t, n_w), knot_dt, res.wall_time_s)


def table_key(model: AbstractHybridModel, params: CatapultParams, box, grid, knot_dt, horizon) -> str:
    fp = model.fingerprint() if callable(getattr(model, "fingerprint", None)) else model.name
    desc = json.dumps({"params": params.to_dict(), "model": [model.name, fp], "box": [float(v) for v in box],
                       "grid": [int(v) for v in grid], "knot_dt": knot_dt, "horizon": horizon}, sort_keys=True, default=str)
    return hashlib.sha256(desc.encode()).hexdigest()[:16]


def _cell_centres(table: ShootingTable) -> np.ndarray:
    n_t, n_w = table.shape
    conv = table.converged.reshape(n_t, n_w)
    tg = table.targets.reshape(n_t, n_w, 2)
    ok = conv[:-1, :-1] & conv[1:, :-1] & conv[:-1, 1:] & conv[1:, 1:]
    c = 0.25 * (tg[:-1, :-1] + tg[1:, :-1] + tg[:-1, 1:] + tg[1:, 1:])
    return c[ok]


MAX_GRID = 1000          # shooting-grid points per axis
MAX_SAMPLES = 1_000_000  # targets per epoch, batch size, validation targets


class InverseDataModule(L.LightningDataModule):
    """Targets for the amortised training of the inverse model (module notes).

    Parameters
    ----------
    box : 4 floats
        Target box ``(omega_lo, omega_hi, t_lo, t_hi)`` [rad/s, s].
    grid : 2 ints
        ``(n_omega, n_t)`` of the shooting grid.
    samples_per_epoch, batch_size : int
        Training targets drawn per epoch (from a fixed pool of jittered achieved points) and batch size.
    jitter : float
        Half-width of the uniform jitter around the achieved points, in grid cells.
    val_targets : int
        Validation targets (cell centres, evenly subsampled).
    cache_dir : str or None
        Where the shooting table is cached (default: the trainer's ``default_root_dir``).
    seed : int
        Pool and subsampling seed.

    The shooting table is solved on the LightningModule's model and parameters (the model the
    inverse is trained for), taken in :meth:`setup` (or given with :meth:`attach`).
    """

    def __init__(self, box: list[float] = list(DEFAULT_BOX), grid: list[int] = [16, 16],  # noqa: B006
                 samples_per_epoch: int = 256, batch_size: int = 64, jitter: float = 0.5, val_targets: int = 48,
                 cache_dir: Optional[str] = None, seed: int = 0, progress: bool = True):
        super().__init__()
        if int(samples_per_epoch) < 1 or int(batch_size) < 1 or int(val_targets) < 1:
            raise ValueError("InverseDataModule: samples_per_epoch, batch_size and val_targets must be >= 1")
        if len(grid) != 2 or min(int(g) for g in grid) < 2:
            raise ValueError(f"InverseDataModule: grid must be two ints >= 2, got {grid!r}")
        # sizes bounded up front (a 100000 x 100000 shooting table would run for days, then fail)
        for name, v, hi in (("grid[0]", grid[0], MAX_GRID), ("grid[1]", grid[1], MAX_GRID),
                            ("samples_per_epoch", samples_per_epoch, MAX_SAMPLES), ("batch_size", batch_size, MAX_SAMPLES),
                            ("val_targets", val_targets, MAX_SAMPLES)):
            if int(v) > hi:
                raise ValueError(f"InverseDataModule: --data.{name.split('[')[0]} {name} must be at most {hi}, got {v!r}")
        self.save_hyperparameters()
        self.table: ShootingTable | None = None
        self._model: AbstractHybridModel | None = None
        self._params: CatapultParams | None = None

    def attach(self, model: AbstractHybridModel, params: CatapultParams, knot_dt: float, horizon: float) -> None:
        """Use this model and parameter set (the LightningModule's) for the shooting table."""
        self._model, self._params, self._knot_dt, self._horizon = model, params, knot_dt, horizon

    def _cache_path(self) -> Path:
        root = self.hparams.cache_dir
        if root is None:
            root = self.trainer.default_root_dir if self.trainer is not None else "out/inverse"
        key = table_key(self._model, self._params, self.hparams.box, self.hparams.grid, self._knot_dt, self._horizon)
        return Path(root) / f"shooting_table_{key}.npz"

    def setup(self, stage: str | None = None) -> None:
        if self.table is not None:
            return
        if self._model is None:
            lm = self.trainer.lightning_module if self.trainer is not None else None
            if lm is None or not hasattr(lm, "model"):
                raise RuntimeError("InverseDataModule: attach(model, params, ...) or train with an InverseSystem")
            self.attach(lm.model, lm.params, lm.hparams.knot_dt, lm.hparams.horizon)
        path = self._cache_path()
        if path.is_file():
            self.table = ShootingTable.load(path)
        else:
            self.table = shooting_table(self._model, self._params, self.hparams.box, self.hparams.grid,
                                        knot_dt=self._knot_dt, horizon=self._horizon, progress=self.hparams.progress)
            self.table.save(path)
        ya, ua = self.table.pairs()
        if len(ya) < 4:
            raise RuntimeError(f"InverseDataModule: only {len(ya)} admissible shooting solutions over the box "
                               f"{list(self.hparams.box)}: the box misses the reachable set")
        rng = np.random.default_rng(int(self.hparams.seed))
        n_w, n_t = (int(v) for v in self.hparams.grid)
        w_lo, w_hi, t_lo, t_hi = (float(v) for v in self.hparams.box)
        cell = np.array([(w_hi - w_lo) / (n_w - 1), (t_hi - t_lo) / (n_t - 1)])
        reps = max(1, int(np.ceil(8 * int(self.hparams.samples_per_epoch) / len(ya))))
        src = np.repeat(np.arange(len(ya)), reps)
        pool = ya[src] + rng.uniform(-1, 1, size=(len(src), 2)) * cell * float(self.hparams.jitter)
        self.pool_targets = torch.as_tensor(pool, dtype=torch.float64)
        self.pool_fallback = torch.as_tensor(self._nearest(pool, ya, ua, cell), dtype=torch.float64)
        val = _cell_centres(self.table)
        if len(val) == 0:
            val = ya
        if len(val) > int(self.hparams.val_targets):
            val = val[np.linspace(0, len(val) - 1, int(self.hparams.val_targets)).round().astype(int)]
        self.val_targets = torch.as_tensor(val, dtype=torch.float64)
        self.val_fallback = torch.as_tensor(self._nearest(val, ya, ua, cell), dtype=torch.float64)

    def set_pool(self, targets: torch.Tensor, fallback: torch.Tensor) -> None:
        """Train on these targets ``(M, 2)`` with these fallback knots ``(M, K)`` instead (the switch family's exact pairs)."""
        if targets.ndim != 2 or targets.shape[1] != 2 or fallback.shape[0] != targets.shape[0] or len(targets) < 1:
            raise ValueError(f"InverseDataModule.set_pool: targets (M, 2) and fallback (M, K), got "
                             f"{tuple(targets.shape)} and {tuple(fallback.shape)}")
        self.pool_targets = targets.detach().to(torch.float64).cpu()
        self.pool_fallback = fallback.detach().to(torch.float64).cpu()

    @staticmethod
    def _nearest(q: np.ndarray, ya: np.ndarray, ua: np.ndarray, cell: np.ndarray) -> np.ndarray:
        d = (((q[:, None, :] - ya[None, :, :]) / cell) ** 2).sum(-1)
        return ua[np.argmin(d, axis=1)]

    def train_dataloader(self) -> DataLoader:
        ds = TensorDataset(self.pool_targets, self.pool_fallback)
        g = torch.Generator().manual_seed(int(self.hparams.seed) + 1)
        sampler = RandomSampler(ds, replacement=False, num_samples=min(int(self.hparams.samples_per_epoch), len(ds)),
                                generator=g)
        return DataLoader(ds, batch_size=int(self.hparams.batch_size), sampler=sampler)

    def val_dataloader(self) -> DataLoader:
        ds = TensorDataset(self.val_targets, self.val_fallback)
        return DataLoader(ds, batch_size=max(int(self.hparams.batch_size), len(ds)), shuffle=False)
