"""The residual network's training system.

:class:`ResidualSystem` wraps a :class:`learned.residual.network.ResidualNet` (a plain ``nn.Module``) in
a LightningModule. Every step simulates the batch's trials from their command start with the
hybrid model (one batched :func:`sysid.solver.simulator.simulate` call, dense output), interpolates the
simulated leg angle (cubic Hermite in theta and theta_dot) and rate (linear) at the recorded
camera times shifted by the trials' trigger offsets, and minimises::

    loss = sum_b w_b sum(mask_th rho((theta - theta_sim) / angle_scale) + mask_om rho((omega - omega_sim) / rate_scale))
           / sum_b w_b sum(mask_th + mask_om)
         + output_penalty mean(r_nn^2) / (1 N)^2          (over the simulated moving states)
         + launch_weight mean_trials rho((omega_launch - omega_launch_sim) / rate_scale)

(``w_b`` the trial's weight: :class:`learned.residual.data.TrialDataModule`'s ``weights``, 1 by default)
with the robust ``rho = soft_l1`` (:func:`learned.losses.soft_l1`, as in :mod:`sysid.identify.trial_fit`: a trial
whose simulated launch comes far too early must not dominate the gradient), or ``rho(z) = z^2``.
The last term (off by default) scores each trial's recorded launch rate (the hinge fit of
:mod:`sysid.data.preprocess`) against the simulated launch event's (differentiable through the event
time); the rate mask stops ``rate_guard_s`` before the launch, so without it the launch speed is
constrained only through the angle. A row that does not launch in the window adds nothing there.

Trigger offsets (the camera time of each command start) are nuisance parameters: the data module
gives an initial estimate, and every step re-aligns each trial within ``+-offset_search_s`` of it
(a grid search of the loss over shifts of the camera times on the step's dense trajectory, no
extra simulation; the chosen shift is not differentiated through: variable projection), as
:mod:`sysid.identify.trial_fit` fits offsets jointly with the parameters. The network never sees time or the trial.

The physical parameters stay fixed (those of ``physics``: a ``sysid.fit`` ``params.yaml``, the
project's config, or a parameter set's content); the network is float64, like the simulator.

Checkpoints are self-contained: :meth:`ResidualSystem.on_save_checkpoint` stores the parameter set's
content (``CatapultParams.to_dict()``, after the ``friction_law`` override) under
:data:`PHYSICS_KEY`, and :func:`learned.residual.checkpoint.load_checkpoint` rebuilds the system from
it, never from the file whose path the hyper-parameters keep as provenance.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import lightning as L
import torch

from sysid.model.profiles import batch_profile
from sysid.solver.dense import sample_trajectory
from sysid.solver.simulator import simulate

from learned.losses import soft_l1
from learned.physics import load_physics
from learned.residual.network import HybridRotorModel, ResidualNet

__all__ = ["PHYSICS_KEY", "ResidualSystem", "profile_to"]

#: checkpoint key of the parameter set's content (a plain ``{group: {key: value}}`` dict)
PHYSICS_KEY = "physics_params"


def profile_to(profile, device: torch.device):
    """Copy of a profile (:func:`sysid.model.profiles.batch_profile`) with its tensors on ``device``."""
    if device.type == "cpu":
        return profile
    out = copy.copy(profile)
    for k, v in vars(profile).items():
        if isinstance(v, torch.Tensor):
            setattr(out, k, v.to(device))
        elif hasattr(v, "value") and hasattr(v, "index"):   # a nested profile (MixedProfile)
            setattr(out, k, profile_to(v, device))
    return out


class ResidualSystem(L.LightningModule):
    """Trains a residual rotor force on recorded trials (module notes).

    Parameters
    ----------
    physics : str, dict or None
        Parameter file of the physics the network corrects (a ``sysid.fit`` ``params.yaml`` or
        ``configs/catapult.yaml``), or the parameter set's content (``CatapultParams.to_dict()``,
        what a checkpoint stores); None: the project's config.
    friction_law : str or None
        Replace the parameter file's ``friction.law`` (``coulomb`` or ``stribeck``, with the file's
        own ``static`` and ``stribeck_velocity``); None: keep it. Linked to ``--data.friction_law``.
    hidden : list of int
        Hidden widths of the :class:`ResidualNet`.
    f_scale, v_gate, v_rest : float
        Output bound [N], high-speed gate [m/s], rest gate [m/s] of the network.
    lr, weight_decay : float
        AdamW learning rate and weight decay.
    lr_schedule : str
        ``"constant"`` (default) or ``"cosine"``: cosine annealing from ``lr`` to ``lr / 20`` over
        the trainer's ``max_epochs`` (stepped per epoch).
    output_penalty : float
        Weight of ``mean(r_nn^2)`` [1/N^2] over the simulated moving states.
    angle_scale, rate_scale : float
        Error scales [rad], [rad/s] of the trajectory loss.
    dt : float
        Simulator step [s].
    max_events : int
        Per-trial limit on hybrid transitions (a row that chatters is frozen and scored as it is).
    loss : str
        ``"soft_l1"`` (default) or ``"linear"`` (squared errors).
    offset_search_s, offset_step_s : float
        Half-width and resolution [s] of the per-step offset alignment (0: keep the data module's).
    launch_weight : float
        Weight of the launch-rate term (0: off, the default), relative to the mean per-frame loss.
    """

    def __init__(self, physics: str | dict | None = None, hidden: list[int] = [32, 32], f_scale: float = 3.0,  # noqa: B006
                 v_gate: float = 1.0, v_rest: float = 0.01, lr: float = 3e-3, weight_decay: float = 1e-4,
                 output_penalty: float = 1e-3, angle_scale: float = 0.05, rate_scale: float = 5.0,
                 dt: float = 1e-3, max_events: int = 32, loss: str = "soft_l1",
                 offset_search_s: float = 0.008, offset_step_s: float = 0.0002, lr_schedule: str = "constant",
                 friction_law: str | None = None, launch_weight: float = 0.0):
        super().__init__()
        for name, v in (("lr", lr), ("angle_scale", angle_scale), ("rate_scale", rate_scale), ("dt", dt),
                        ("offset_step_s", offset_step_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ResidualSystem: {name} must be > 0, got {v!r}")
        for name, v in (("weight_decay", weight_decay), ("output_penalty", output_penalty),
                        ("offset_search_s", offset_search_s), ("launch_weight", launch_weight)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ResidualSystem: {name} must be >= 0, got {v!r}")
        if loss not in ("soft_l1", "linear"):
            raise ValueError(f"ResidualSystem: loss must be soft_l1 or linear, got {loss!r}")
        if lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"ResidualSystem: lr_schedule must be constant or cosine, got {lr_schedule!r}")
        self.save_hyperparameters()
        self.params = load_physics(physics, friction_law)
        self.theta0 = float(self.params.leg.theta0)
        self.net = ResidualNet(tuple(hidden), f_scale=f_scale, v_gate=v_gate, v_rest=v_rest,
                               theta_ref=0.5 * (self.theta0 + float(self.params.leg.theta_max))).double()
        self.hybrid = HybridRotorModel(self.net)
        self._p_cache: dict[Any, Any] = {}

    def _params_on(self, device: torch.device):
        if torch.is_inference_mode_enabled():   # inference tensors must not reach a training graph
            return self.params.as_tensors(dtype=torch.float64, device=device)
        key = str(device)
        if key not in self._p_cache:
            self._p_cache[key] = self.params.as_tensors(dtype=torch.float64, device=device)
        return self._p_cache[key]

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        """Store the parameter set's content (plain types, readable with ``weights_only=True``)."""
        checkpoint[PHYSICS_KEY] = self.params.to_dict()

    # ------------------------------------------------------------------ forward
    def simulate_batch(self, batch: dict, *, dense: bool = True):
        """Hybrid simulation of the batch's trials: ``(SimResult, tq)`` with ``tq = t - offset`` ``(B, M)``."""
        dev = batch["t"].device
        tq = batch["t"] - batch["offset"][:, None]
        t_end = float((tq * batch["mask_theta"]).max()) + 0.005
        prof = profile_to(batch_profile(batch["specs"].specs), dev)
        res = simulate(self.hybrid, self._params_on(dev), prof, dt=self.hparams.dt, t_end=t_end, dense=dense,
                       max_events=self.hparams.max_events, throw=False)
        return res, tq

    def _rho(self, z: torch.Tensor) -> torch.Tensor:
        if self.hparams.loss == "linear":
            return z * z
        return soft_l1(z)

    def _errors(self, tr, tq, batch):
        th_sim, om_sim = sample_trajectory(tr, tq, self.theta0)
        finite = torch.isfinite(th_sim) & torch.isfinite(om_sim)
        e_th = torch.where(finite, batch["theta"] - th_sim, torch.zeros_like(th_sim))
        e_om = torch.where(finite, batch["omega"] - om_sim, torch.zeros_like(om_sim))
        return e_th, e_om

    def _row_loss(self, e_th, e_om, mt, mo):
        rho = self._rho
        return (mt * rho(e_th / self.hparams.angle_scale)).sum(1) + (mo * rho(e_om / self.hparams.rate_scale)).sum(1)

    @staticmethod
    def launch_rate_error(res, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Recorded minus simulated launch rate ``(B,)`` [rad/s] (0 where the row did not launch) and the mask."""
        hit = res.launched & torch.isfinite(res.omega_launch)
        e = torch.where(hit, batch["omega_launch"] - res.omega_launch, torch.zeros_like(res.omega_launch))
        return e, hit

    def align_offsets(self, tr, tq: torch.Tensor, batch: dict) -> torch.Tensor:
        """Per-trial time shift ``(B,)`` [s] (added to the offset) minimising the trial's loss (no grad)."""
        w, step = self.hparams.offset_search_s, self.hparams.offset_step_s
        B = tq.shape[0]
        if w <= 0:
            return torch.zeros(B, dtype=tq.dtype, device=tq.device)
        shifts = torch.arange(-w, w + 0.5 * step, step, dtype=tq.dtype, device=tq.device)
        best = torch.full((B,), math.inf, dtype=tq.dtype, device=tq.device)
        arg = torch.zeros(B, dtype=tq.dtype, device=tq.device)
        x_det = type(tr)(**{**vars(tr), "t": tr.t.detach(), "x": tr.x.detach()})
        with torch.no_grad():
            for s in shifts:
                e_th, e_om = self._errors(x_det, tq - s, batch)
                val = self._row_loss(e_th, e_om, batch["mask_theta"], batch["mask_omega"])
                better = val < best
                best = torch.where(better, val, best)
                arg = torch.where(better, s.expand(B), arg)
        return arg

    def _common_step(self, batch: dict, stage: str) -> torch.Tensor:
        res, tq = self.simulate_batch(batch)
        tr = res.trajectory
        shift = self.align_offsets(tr, tq, batch)
        tq = tq - shift[:, None]
        mt, mo = batch["mask_theta"], batch["mask_omega"]
        e_th, e_om = self._errors(tr, tq, batch)
        # a trial's weight (its folder's, TrialDataModule.weights; 1 without) scales its points' share
        w = batch["weight"] if "weight" in batch else torch.ones_like(batch["offset"])
        n = (w * (mt.sum(1) + mo.sum(1))).sum().clamp(min=1.0)
        traj_loss = (w * self._row_loss(e_th, e_om, mt, mo)).sum() / n
        # residual magnitude over the simulated moving states
        x = tr.x.reshape(-1, tr.x.shape[-1])
        u = tr.command.reshape(-1)
        moving = (tr.valid & (tr.mode > 0) & (tr.mode < self.hybrid.POST)).reshape(-1)
        moving = moving & torch.isfinite(x).all(dim=1)
        if bool(moving.any()):
            r = self.hybrid.residual_force(x[moving], u[moving])
            pen = (r**2).mean()
            r_rms = pen.detach().sqrt()
        else:
            pen = torch.zeros((), dtype=x.dtype, device=x.device)
            r_rms = pen.detach()
        loss = traj_loss + self.hparams.output_penalty * pen
        B = int(tq.shape[0])
        e_l, hit = self.launch_rate_error(res, batch)
        w_l = float(self.hparams.get("launch_weight", 0.0))
        if w_l > 0:
            loss = loss + w_l * self._rho(e_l / self.hparams.rate_scale).sum() / B
        if bool(hit.any()):
            self.log(f"{stage}/mean_abs_launch_rate_error_rad_s", e_l.abs()[hit].mean().detach(), batch_size=B,
                     on_step=False, on_epoch=True)
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=B, on_step=False, on_epoch=True)
        self.log(f"{stage}/traj_loss", traj_loss, batch_size=B, on_step=False, on_epoch=True)
        self.log(f"{stage}/rms_residual_N", r_rms, batch_size=B, on_step=False, on_epoch=True)
        self.log(f"{stage}/mean_abs_shift_ms", shift.abs().mean() * 1e3, batch_size=B, on_step=False, on_epoch=True)
        self.log(f"{stage}/max_angle_error_rad", (mt * e_th.abs()).max().detach(), batch_size=B,
                 on_step=False, on_epoch=True, reduce_fx="max")
        self.log(f"{stage}/max_omega_error_rad_s", (mo * e_om.abs()).max().detach(), batch_size=B,
                 on_step=False, on_epoch=True, reduce_fx="max")
        return loss

    def training_step(self, batch: dict, batch_idx: int):
        # a row whose simulation fails (non-finite, chattering, step limit) is frozen by the
        # simulator outside the other rows' graph: it scores its points up to the failure and the
        # step's loss and gradients stay finite, so no step is skipped
        return self._common_step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._common_step(batch, "val")

    def configure_optimizers(self):
        opt = torch.optim.AdamW(self.net.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
        if self.hparams.get("lr_schedule", "constant") == "constant":
            return opt
        epochs = self.trainer.max_epochs if self._trainer is not None and self.trainer.max_epochs else 100
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, int(epochs)), eta_min=self.hparams.lr / 20)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
