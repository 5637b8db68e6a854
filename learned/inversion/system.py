"""Amortised training of the inverse model through the differentiable hybrid model.

:class:`InverseSystem` holds an :class:`~learned.inversion.network.InverseNet` (target → knots), a
:class:`~learned.inversion.network.ReachNet` (target → reachable?) and the model they serve: the
rotordynamics physics of ``physics`` (a ``sysid.fit`` ``params.yaml`` or ``configs/catapult.yaml``),
optionally with the residual network of a ``learned.train`` checkpoint (``hybrid``; frozen, its
weights copied into this module's state so the checkpoint is self-contained).

Training (one Lightning ``fit``):

1. **Warm start** (once, at the start of a fresh fit; a buffer ``warm_done`` in the state dict keeps a
   resumed fit from redoing it): the reachability head is fitted by full-batch BCE to the shooting
   solver's verdicts (:meth:`learned.inversion.data.ShootingTable.labels`), ``reach_steps`` Adam
   steps, and frozen afterwards. The knot network, ``parametrisation="switch"`` (the default): the
   switch family is simulated on a ``family_grid`` and the network's ``(s, a)`` fitted by full-batch
   L-BFGS (``warm_steps`` iterations at most) to hit the family's own outcomes inside the box through
   the table's bilinear surrogate (:mod:`learned.inversion.family`; errors in 0.1 rad/s and 0.1 ms);
   ``"knots"``: full-batch least squares on the shooting table's exact pairs (achieved outcome →
   knots), ``warm_steps`` Adam steps.
2. **Amortised optimisation** (the Lightning epochs): every step simulates the batch's predicted
   knots with the batched simulator (with ``"switch"`` the batch is drawn from the switch family's
   full-stroke outcomes inside the box, exact and reachable targets, their family knots as
   ``u_nearest``; with ``"knots"`` from the data module's jittered shooting pairs) and minimises,
   over the network's weights::

       loss = mean_ok[ rho((omega - omega*) / s_omega) + rho((t - t*) / s_t) ]
              + w_fb mean_not_ok[ 1 + rho(rms(u - u_nearest) / 0.3 N) + rho((theta_k - theta_L) / 0.1 rad) ]
              + w_s mean[ (u_{i+1} - u_i)^2 / f_ref^2 ]

   with ``rho = soft_l1`` (:func:`learned.losses.soft_l1`), ``s_omega = 1 rad/s``, ``s_t = 1 ms`` (the
   shooting solver's units), ``ok`` = launched at full stroke (``theta >= theta_k``; not the fizzle
   branch), ``u_nearest`` the knots of the nearest exact pair: a target whose predicted knots do not
   launch at full stroke gets a supervised pull back (its constant 1 only counts it in the loss), a
   fizzle the gradient of its launch-angle shortfall ``theta_k - theta_L`` as well (both soft L1:
   bounded gradients, so one failing row cannot dictate a clipped step); ``f_ref = f_max``, ``w_s``
   the smoothness weight.
   Gradients of the launch rate and time come through the simulator's event times (implicit function
   theorem); non-finite gradient entries (a row on an event's grazing edge) are zeroed.

Validation targets are grid-cell centres the training pool never holds; ``val/loss`` is the loss
above, and ``val/median_abs_domega_rad_s``, ``val/median_abs_dt_ms``, ``val/p95_*`` are logged.
"""

from __future__ import annotations

import math
from typing import Any, Optional

import lightning as L
import torch

from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.control.evaluation import n_knots_for
from sysid.control.shooting import DEFAULT_HORIZON
from sysid.model.hybrid import full_stroke
from sysid.solver.simulator import simulate

from learned._paths import resolve_path
from learned.inversion.family import family_table, fit_switch_net
from learned.inversion.network import DEFAULT_BOX, PARAMETRISATIONS, InverseNet, ReachNet, hybrid_model, switch_knots
from learned.losses import soft_l1
from learned.physics import load_physics
from learned.residual.network import ResidualNet

__all__ = ["InverseSystem", "physics_and_residual", "FALLBACK_SCALE_N"]

FALLBACK_SCALE_N = 0.3   # N: unit of the pull towards the nearest exact pair (rms over the knots)


def physics_and_residual(physics: Optional[str], hybrid: Optional[str]) -> tuple[CatapultParams, Optional[ResidualNet]]:
    """Parameter set and (optional) residual network of the model the inverse is trained for.

    ``physics`` is a parameter file, ``hybrid`` a ``learned.train`` checkpoint. The physics file
    wins when both are given; without it a residual checkpoint brings its own (the parameter set
    stored in it: the physics it was trained to correct), else ``configs/catapult.yaml``.
    """
    residual, params = None, None
    if hybrid:
        from learned.residual.checkpoint import load_checkpoint

        system, _ = load_checkpoint(resolve_path(hybrid))
        residual, params = system.net, system.params
    if physics or params is None:
        params = load_physics(physics)
    return params, residual


def _sanitise(g: torch.Tensor) -> torch.Tensor:
    return torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)


class InverseSystem(L.LightningModule):
    """Trains the inverse model (module notes).

    Parameters
    ----------
    physics : str or None
        Parameter file (``sysid.fit`` ``params.yaml``); None: the residual checkpoint's, else the project's config.
    hybrid : str or None
        A ``learned.train`` checkpoint: train for the hybrid (physics + residual) model.
    box : 4 floats
        Target box ``(omega_lo, omega_hi, t_lo, t_hi)`` [rad/s, s] (linked to the data module's).
    knot_dt, horizon : float
        Knot interval and last knot time [s] (5 ms, 0.2 s: 41 knots, the shooting solver's).
    hidden, reach_hidden : list of int
        Hidden widths of the knot and reachability networks.
    lr, weight_decay : float
        AdamW settings of the amortised phase (cosine-annealed over ``max_epochs``).
    smooth_weight, fallback_weight : float
        ``w_s`` and ``w_fb`` of the loss.
    omega_scale, t_scale : float
        ``s_omega`` [rad/s] and ``s_t`` [s].
    warm_steps, warm_lr, reach_steps : int, float, int
        Warm-start settings (0 steps: no warm start); ``warm_lr`` is the ``"knots"`` warm start's Adam rate.
    parametrisation : str
        ``"switch"`` or ``"knots"`` (:class:`~learned.inversion.network.InverseNet`).
    family_grid : 2 ints
        ``(n_s, n_a)`` of the switch family's outcome table (``"switch"``).
    dt, t_end : float
        Simulator step and horizon [s].
    """

    def __init__(self, physics: Optional[str] = None, hybrid: Optional[str] = None,
                 box: list[float] = list(DEFAULT_BOX), knot_dt: float = 0.005, horizon: float = DEFAULT_HORIZON,  # noqa: B006
                 hidden: list[int] = [64, 64, 64], reach_hidden: list[int] = [32, 32],  # noqa: B006
                 lr: float = 1e-3, weight_decay: float = 0.0, smooth_weight: float = 1e-3, fallback_weight: float = 10.0,
                 omega_scale: float = 1.0, t_scale: float = 1e-3, warm_steps: int = 500, warm_lr: float = 3e-3,
                 reach_steps: int = 2000, dt: float = 1e-3, t_end: float = 0.4, parametrisation: str = "switch",
                 family_grid: list[int] = [33, 161]):  # noqa: B006
        super().__init__()
        for name, v in (("lr", lr), ("omega_scale", omega_scale), ("t_scale", t_scale), ("dt", dt), ("t_end", t_end),
                        ("warm_lr", warm_lr)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"InverseSystem: {name} must be > 0, got {v!r}")
        for name, v in (("weight_decay", weight_decay), ("smooth_weight", smooth_weight),
                        ("fallback_weight", fallback_weight)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"InverseSystem: {name} must be >= 0, got {v!r}")
        if int(warm_steps) < 0 or int(reach_steps) < 0:
            raise ValueError("InverseSystem: warm_steps and reach_steps must be >= 0")
        if parametrisation not in PARAMETRISATIONS:
            raise ValueError(f"InverseSystem: parametrisation must be one of {list(PARAMETRISATIONS)}, got {parametrisation!r}")
        if len(family_grid) != 2 or not all(2 <= int(v) <= 2000 for v in family_grid):
            raise ValueError(f"InverseSystem: family_grid must be two ints in [2, 2000], got {family_grid!r}")
        self.save_hyperparameters()
        self.params, residual = physics_and_residual(physics, hybrid)
        n_knots = n_knots_for(horizon, knot_dt)
        self.f_max = float(self.params.actuator.f_max)
        lo, hi = -self.f_max, self.f_max
        # what the checkpoint needs to stand alone (load_inverse reads these, never the files)
        self.hparams["physics_params"] = self.params.to_dict()
        self.hparams["residual_config"] = dict(residual.config) if residual is not None else None
        self.hparams["n_knots"] = n_knots
        self.hparams["bounds"] = [lo, hi]
        self.net = InverseNet(n_knots, lo, hi, box, hidden, parametrisation, knot_dt).double()
        self.reach = ReachNet(box, reach_hidden).double()
        if residual is not None:
            self.residual = residual
        self.model = hybrid_model(residual)
        self.register_buffer("warm_done", torch.zeros((), dtype=torch.bool))
        self._p = self.params.as_tensors(dtype=torch.float64)
        self.theta_k = float(self.params.extensor.theta_k)

    # ------------------------------------------------------------------ pieces
    def forward(self, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(knots (B, K) [N], reachability logit (B,))`` for targets ``(B, 2)``."""
        return self.net(targets), self.reach(targets)

    def _params_on(self, device: torch.device):
        if device.type == "cpu":
            return self._p
        return self.params.as_tensors(dtype=torch.float64, device=device)

    def outcome(self, knots: torch.Tensor):
        """Simulated launch of ``(B, K)`` knots: ``(omega, t, ok, launched, theta)`` (ok: at full stroke)."""
        r = simulate(self.model, self._params_on(knots.device), Knots(knots, self.hparams.knot_dt),
                     dt=self.hparams.dt, t_end=self.hparams.t_end, throw=False)
        ok = full_stroke(r.launched, r.theta_launch, self.theta_k)
        return r.omega_launch, r.t_launch, ok, r.launched, r.theta_launch

    def _losses(self, targets: torch.Tensor, fallback: torch.Tensor) -> dict[str, torch.Tensor]:
        knots = self.net(targets)
        if knots.requires_grad:
            knots.register_hook(_sanitise)
        omega, t, ok, launched, theta = self.outcome(knots)
        zero = torch.zeros_like(omega)
        # a row that does not launch at full stroke (no launch, or the fizzle branch: theta_launch <
        # theta_k at ~5 rad/s) is pulled back towards the nearest exact pair's knots, with a weight that
        # makes leaving the full-stroke branch costlier than any error on it (else the optimiser
        # escapes a hard target's error by dropping it into the fizzle branch)
        e_w = torch.where(ok, omega - targets[:, 0], zero) / self.hparams.omega_scale
        e_t = torch.where(ok, t - targets[:, 1], zero) / self.hparams.t_scale
        task = torch.where(ok, soft_l1(e_w) + soft_l1(e_t), zero)
        # soft L1 keeps the pull's gradient bounded like a task row's: with gradient clipping, an
        # unbounded penalty of one row would set the direction of the whole batch's step
        rms = torch.sqrt(((knots - fallback) ** 2).mean(-1) + 1e-12) / FALLBACK_SCALE_N
        fb = torch.where(ok, zero, 1.0 + soft_l1(rms))
        # a fizzle also gets the gradient of its launch angle (event-time IFT): back to a full stroke
        short = torch.where(launched & ~ok, (self.theta_k - torch.nan_to_num(theta, nan=self.theta_k)) / 0.1, zero)
        fb = fb + torch.where(launched & ~ok, soft_l1(short), zero)
        smooth = ((knots[:, 1:] - knots[:, :-1]) ** 2).mean() / self.f_max**2
        B = targets.shape[0]
        loss = task.sum() / B + self.hparams.fallback_weight * fb.sum() / B + self.hparams.smooth_weight * smooth
        dw = torch.where(ok, (omega - targets[:, 0]).abs(), torch.full_like(omega, float("nan"))).detach()
        dtl = torch.where(ok, (t - targets[:, 1]).abs(), torch.full_like(omega, float("nan"))).detach()
        return {"loss": loss, "task": task.detach().sum() / B, "ok": ok.float().mean(), "dw": dw, "dt": dtl}

    def _log_metrics(self, stage: str, m: dict[str, torch.Tensor], B: int) -> None:
        self.log(f"{stage}/loss", m["loss"], prog_bar=True, batch_size=B)
        self.log(f"{stage}/task", m["task"], batch_size=B)
        self.log(f"{stage}/ok_fraction", m["ok"], batch_size=B)
        for key, name, scale in (("dw", "abs_domega_rad_s", 1.0), ("dt", "abs_dt_ms", 1e3)):
            v = m[key][torch.isfinite(m[key])]
            if v.numel():
                self.log(f"{stage}/median_{name}", float(v.median()) * scale, prog_bar=(stage == "val"), batch_size=B)
                self.log(f"{stage}/p95_{name}", float(torch.quantile(v, 0.95)) * scale, batch_size=B)

    # ------------------------------------------------------------------ warm start
    def warm_start(self, datamodule) -> dict[str, float]:
        """Fit the reachability head and warm-start the knot network on the shooting table (module notes)."""
        table = datamodule.table
        out: dict[str, float] = {}
        dev = self.device
        with torch.enable_grad():
            if int(self.hparams.reach_steps) > 0:
                pts, y = table.labels()
                x = torch.as_tensor(pts, dtype=torch.float64, device=dev)
                yt = torch.as_tensor(y, dtype=torch.float64, device=dev)
                for q in self.reach.parameters():
                    q.requires_grad_(True)
                opt = torch.optim.Adam(self.reach.parameters(), lr=1e-2)
                for _ in range(int(self.hparams.reach_steps)):
                    opt.zero_grad()
                    bce = torch.nn.functional.binary_cross_entropy_with_logits(self.reach(x), yt)
                    bce.backward()
                    opt.step()
                out["reach_bce"] = float(bce.detach())
                out["reach_accuracy"] = float(((self.reach(x) > 0).double() == yt).double().mean())
            if int(self.hparams.warm_steps) > 0 and self.hparams.parametrisation == "switch":
                fam = self.family()
                tg = fam.targets(self.hparams.box)
                out.update(fit_switch_net(self.net, fam, tg.to(dev), int(self.hparams.warm_steps)))
                out["family_targets"] = float(len(tg))
            elif int(self.hparams.warm_steps) > 0:
                ya, ua = table.pairs()
                x = torch.as_tensor(ya, dtype=torch.float64, device=dev)
                u = torch.as_tensor(ua, dtype=torch.float64, device=dev)
                opt = torch.optim.Adam(self.net.parameters(), lr=float(self.hparams.warm_lr))
                sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=int(self.hparams.warm_steps))
                for _ in range(int(self.hparams.warm_steps)):
                    opt.zero_grad()
                    mse = ((self.net(x) - u) ** 2).mean() / self.f_max**2
                    mse.backward()
                    opt.step()
                    sched.step()
                out["warm_mse"] = float(mse.detach())
        for q in self.reach.parameters():
            q.requires_grad_(False)
        self.warm_done.fill_(True)
        return out

    def family(self):
        """The switch family's outcome table on the model trained for (simulated once, then kept)."""
        if getattr(self, "_family", None) is None:
            fam = family_table(self.model, self.params, self.hparams.box, self.hparams.n_knots, self.hparams.knot_dt,
                               self.hparams.bounds[0], self.hparams.bounds[1], self.hparams.family_grid,
                               dt=self.hparams.dt, t_end=self.hparams.t_end)
            n = len(fam.targets(self.hparams.box))
            if n < 4:
                raise RuntimeError(f"InverseSystem: only {n} full-stroke launches of the switch family inside the "
                                   f"box {list(self.hparams.box)}: the box misses the reachable set")
            self._family = fam
        return self._family

    def on_fit_start(self) -> None:
        dm = self.trainer.datamodule
        for q in self.reach.parameters():
            q.requires_grad_(False)
        if not bool(self.warm_done) and dm is not None and getattr(dm, "table", None) is not None:
            info = self.warm_start(dm)
            for k, v in info.items():
                self.print(f"warm start: {k} = {v:.4g}") if self.trainer.is_global_zero else None
        if self.hparams.parametrisation == "switch" and dm is not None and hasattr(dm, "set_pool"):
            # the amortised epochs train on the family's exact outcomes: reachable targets only (a
            # jittered shooting pool puts some beyond the boundary, whose pull distorts the map inside)
            tg, s, a = self.family().pairs(self.hparams.box)
            hp = self.hparams
            dm.set_pool(tg, switch_knots(s, a, hp.n_knots, hp.knot_dt, hp.bounds[0], hp.bounds[1]))

    # ------------------------------------------------------------------ Lightning hooks
    def training_step(self, batch, batch_idx: int):
        targets, fallback = batch
        m = self._losses(targets, fallback)
        self._log_metrics("train", m, targets.shape[0])
        return m["loss"]

    def validation_step(self, batch, batch_idx: int) -> None:
        targets, fallback = batch
        m = self._losses(targets, fallback)
        self._log_metrics("val", m, targets.shape[0])

    def configure_optimizers(self) -> Any:
        opt = torch.optim.AdamW(self.net.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
        t_max = max(1, int(self.trainer.max_epochs or 1)) if self.trainer is not None else 1
        return {"optimizer": opt, "lr_scheduler": torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=t_max)}
