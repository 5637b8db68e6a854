"""The inverse model: a launch target ``(omega*, t*)`` straight to force knots.

Two small networks act on the normalised target ``z = 2 (y - y_lo) / (y_hi - y_lo) - 1`` over the
box ``omega in [omega_lo, omega_hi]`` [rad/s], ``t in [t_lo, t_hi]`` [s] (inputs outside the box
extrapolate; the reachability head then says no):

* :class:`InverseNet`: ``K`` knots (5 ms apart, the shooting solver's horizon: 41 knots over 0.2 s)
  within the actuator box ``[lo, hi]`` (``[-f_max, f_max]`` for the rotordynamics model) by
  construction, for any weights and any input, in one of two parametrisations:

  - ``"switch"`` (the default of training): the MLP gives two numbers, a switch time ``s`` [s]
    and a ramp parameter ``a = tanh(.) in [-1, 1]``, rendered by :func:`switch_knots`: hold ``hi``
    until ``s``, drop to ``lo`` over one knot interval, return towards ``hi`` exponentially at the
    initial rate ``r(a)`` [N/s] (the "switch family", :mod:`learned.inversion.family`). The knots are convex
    combinations of ``hi`` and ``lo``, and the map target -> ``(s, a)`` is smooth: a delayed
    switch delays the launch by the same time (the leg is held at rest before release), and the
    ramp rate sets the launch rate monotonically;
  - ``"knots"``: ``u = m + h tanh(MLP(z))`` per knot with ``m, h`` the midpoint and half-width of
    ``[lo, hi]`` (``|tanh| <= 1`` in floating point). The shooting solutions it is fitted to are
    step-like in the target (a knot jumps when the switch passes it), which a smooth network
    only averages; kept so that checkpoints trained this way still load.
* :class:`ReachNet`: the logit of "the shooting solver reaches this target" (full stroke, within
  its tolerances), trained on the solver's own verdicts (:mod:`learned.inversion.data`).

:class:`InversePolicy` is the trained pair with the model it was trained for (the rotordynamics
physics, or the hybrid physics + residual network), read from a checkpoint by
:func:`load_inverse` (``torch.load(weights_only=True)``; the checkpoint is self-contained: the
parameter set and the residual network's weights are stored in it, not referenced by path).
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sysid import InputError
from sysid.model.hybrid import AbstractHybridModel
from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

from learned.residual.checkpoint import read_checkpoint
from learned.residual.network import HybridRotorModel, ResidualNet

__all__ = ["InverseNet", "ReachNet", "InversePolicy", "load_inverse", "hybrid_model", "normalise_targets",
           "switch_knots", "switch_rates", "DEFAULT_BOX", "PARAMETRISATIONS"]

#: default target box ``(omega_lo, omega_hi, t_lo, t_hi)`` [rad/s, s]: around the rotordynamics
#: model's full-stroke reachable set (79.8-99.0 rad/s) up to the 0.2 s knot horizon
DEFAULT_BOX = (76.0, 104.0, 0.04, 0.2)
#: the knot parametrisations of :class:`InverseNet`
PARAMETRISATIONS = ("switch", "knots")
#: fastest initial return of the switch family: from ``lo`` to ``hi`` in this many knot intervals at that rate
SWITCH_RAMP_INTERVALS = 1.0
#: the slowest ramp rate as a fraction of the fastest, negative: ``a`` near -1 already holds ``lo``
SWITCH_RATE_LO_FRACTION = -1.0 / 12.0


def normalise_targets(targets: torch.Tensor, box: Sequence[float]) -> torch.Tensor:
    """``(B, 2)`` targets ``(omega [rad/s], t [s])`` mapped to ``[-1, 1]^2`` over ``box``."""
    w_lo, w_hi, t_lo, t_hi = (float(v) for v in box)
    lo = torch.tensor([w_lo, t_lo], dtype=targets.dtype, device=targets.device)
    span = torch.tensor([w_hi - w_lo, t_hi - t_lo], dtype=targets.dtype, device=targets.device)
    return 2.0 * (targets - lo) / span - 1.0


def switch_rates(lo: float, hi: float, knot_dt: float) -> tuple[float, float]:
    """Initial ramp rates ``(r_lo, r_hi)`` [N/s] of the switch family for ``a = -1, +1``.

    ``r_hi = (hi - lo) / knot_dt`` (1200 N/s for +-3 N at 5 ms: the launch rate then sits 0.1 rad/s
    above its floor, 79.9 rad/s for ``configs/catapult.yaml``); ``r_lo = -r_hi / 12 < 0`` is clipped
    to no ramp at all (``lo`` held: the fastest launch, 98.97 rad/s), so that the end of the
    reachable set is reached at ``a ~ -0.85``, before ``tanh`` saturates.
    """
    r_hi = (hi - lo) / (SWITCH_RAMP_INTERVALS * knot_dt)
    return SWITCH_RATE_LO_FRACTION * r_hi, r_hi


def switch_knots(s: torch.Tensor, a: torch.Tensor, n_knots: int, knot_dt: float, lo: float, hi: float) -> torch.Tensor:
    """Knots ``(B, K)`` [N] of the switch family at switch times ``s`` ``(B,)`` [s] and ramps ``a`` ``(B,)`` in ``[-1, 1]``.

    At the knot times ``t_k = k knot_dt``, with ``D = hi - lo``::

        u_k = hi - D clip((t_k - s) / knot_dt, 0, 1) + D (1 - exp(-max(r, 0) max(t_k - s - knot_dt, 0) / D))
        r(a) = r_lo + (r_hi - r_lo) (1 + a) / 2                   (switch_rates)

    i.e. ``hi`` (the leg held) until ``s``, a linear drop to ``lo`` over one knot interval (the
    release: the command crosses the release level), then an exponential return towards ``hi``
    with initial rate ``r`` [N/s]. The second term is non-zero only once the first is complete, so
    every knot is a convex combination of ``hi`` and ``lo``: ``lo <= u_k <= hi`` for any finite ``s``
    and any ``a`` in ``[-1, 1]``. The knots are continuous in ``s`` and ``a`` and smooth in ``r > 0``
    (an exponential, not a ramp clipped at ``hi``: a clip would put a kink into the launch rate as a
    function of ``a`` wherever a knot reaches ``hi``), so the simulated launch is differentiable in
    both (event times by the implicit function theorem) and its inverse is easy to fit.
    """
    tk = torch.arange(int(n_knots), dtype=s.dtype, device=s.device) * float(knot_dt)
    r_lo, r_hi = switch_rates(lo, hi, knot_dt)
    r = torch.clamp(r_lo + (r_hi - r_lo) * 0.5 * (1.0 + a), min=0.0)
    span = hi - lo
    # a finite switch time (an infinite one would turn the return into 0 * inf)
    s = torch.clamp(s, -2.0 * knot_dt, (int(n_knots) + 1) * float(knot_dt))
    drop = torch.clamp((tk - s[:, None]) / float(knot_dt), 0.0, 1.0)
    back = span * (1.0 - torch.exp(-r[:, None] * torch.clamp(tk - s[:, None] - float(knot_dt), min=0.0) / span))
    return torch.clamp(hi - span * drop + back, lo, hi)     # the clamp only absorbs round-off


def _mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, int(h)), nn.SiLU()]
        width = int(h)
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


def _check_box(box: Sequence[float]) -> tuple[float, float, float, float]:
    b = tuple(float(v) for v in box)
    if len(b) != 4 or not all(math.isfinite(v) for v in b) or not (b[0] < b[1] and 0 <= b[2] < b[3]):
        raise ValueError(f"target box must be (omega_lo < omega_hi, 0 <= t_lo < t_hi), got {box!r}")
    return b   # type: ignore[return-value]


class InverseNet(nn.Module):
    """Target ``(omega*, t*)`` → ``K`` force knots [N] within ``[lo, hi]`` by construction.

    Parameters
    ----------
    n_knots : int
        ``K`` (41: 0.2 s at 5 ms).
    lo, hi : float
        Actuator box [N] (``-f_max, f_max``).
    box : 4 floats
        Target normalisation box ``(omega_lo, omega_hi, t_lo, t_hi)`` [rad/s, s].
    hidden : sequence of int
        Hidden widths (SiLU).
    parametrisation : str
        ``"knots"`` (one output per knot) or ``"switch"`` (switch time and ramp,
        :func:`switch_knots`); see the module notes.
    knot_dt : float
        Knot interval [s] (the switch family's time grid).
    """

    def __init__(self, n_knots: int = 41, lo: float = -3.0, hi: float = 3.0, box: Sequence[float] = DEFAULT_BOX,
                 hidden: Sequence[int] = (64, 64, 64), parametrisation: str = "knots", knot_dt: float = 0.005):
        super().__init__()
        if int(n_knots) < 2:
            raise ValueError(f"InverseNet: n_knots must be >= 2, got {n_knots!r}")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"InverseNet: need lo < hi, got [{lo}, {hi}]")
        if parametrisation not in PARAMETRISATIONS:
            raise ValueError(f"InverseNet: parametrisation must be one of {list(PARAMETRISATIONS)}, got {parametrisation!r}")
        if not (math.isfinite(knot_dt) and knot_dt > 0):
            raise ValueError(f"InverseNet: knot_dt must be > 0, got {knot_dt!r}")
        self.box = _check_box(box)
        self.n_knots, self.lo, self.hi = int(n_knots), float(lo), float(hi)
        self.parametrisation, self.knot_dt = parametrisation, float(knot_dt)
        self.mlp = _mlp(2, hidden, self.n_knots if parametrisation == "knots" else 2)

    def switch_params(self, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(s [s], a in [-1, 1])``, each ``(B,)``, of the switch family for targets ``(B, 2)`` (``"switch"`` only).

        ``s = t_mid - 0.05 s + (t_hi - t_lo) / 2 * o_0`` (at initialisation the switch comes about
        one stroke, ~50 ms, before the target time), ``a = tanh(o_1)``.
        """
        if self.parametrisation != "switch":
            raise ValueError("InverseNet.switch_params: the network predicts knots, not the switch family")
        z = normalise_targets(targets, self.box).to(self.mlp[0].weight.dtype)
        o = self.mlp(z)
        _, _, t_lo, t_hi = self.box
        s = 0.5 * (t_lo + t_hi) - 0.05 + 0.5 * (t_hi - t_lo) * o[:, 0]
        return s, torch.tanh(o[:, 1])

    def forward(self, targets: torch.Tensor) -> torch.Tensor:
        if self.parametrisation == "switch":
            s, a = self.switch_params(targets)
            return switch_knots(s, a, self.n_knots, self.knot_dt, self.lo, self.hi).to(targets.dtype)
        z = normalise_targets(targets, self.box).to(self.mlp[0].weight.dtype)
        mid, half = 0.5 * (self.hi + self.lo), 0.5 * (self.hi - self.lo)
        return (mid + half * torch.tanh(self.mlp(z))).to(targets.dtype)


class ReachNet(nn.Module):
    """Target ``(omega*, t*)`` → logit of "reachable by the shooting solver" (full stroke)."""

    def __init__(self, box: Sequence[float] = DEFAULT_BOX, hidden: Sequence[int] = (32, 32)):
        super().__init__()
        self.box = _check_box(box)
        self.mlp = _mlp(2, hidden, 1)

    def forward(self, targets: torch.Tensor) -> torch.Tensor:
        z = normalise_targets(targets, self.box).to(self.mlp[0].weight.dtype)
        return self.mlp(z).squeeze(-1).to(targets.dtype)


def hybrid_model(residual: ResidualNet | None) -> AbstractHybridModel:
    """The model the inverse is trained for: rotordynamics physics, or physics + the (frozen) residual network."""
    if residual is None:
        return RotorModel()
    for q in residual.parameters():
        q.requires_grad_(False)
    return HybridRotorModel(residual)


class InversePolicy:
    """A trained inverse model and the model it was trained for (what :func:`load_inverse` returns).

    Attributes
    ----------
    net : InverseNet
    reach : ReachNet
    model : AbstractHybridModel
        :class:`~sysid.model.rotor.RotorModel` or :class:`~learned.residual.network.HybridRotorModel`.
    params : CatapultParams
    knot_dt : float
        Knot interval [s].
    n_knots : int
    f_max : float
        Actuator force limit [N].
    kind : str
        ``"physics"`` or ``"hybrid"``.
    info : dict
        Training metadata of the checkpoint (box, physics source, epoch).
    """

    def __init__(self, net: InverseNet, reach: ReachNet, model: AbstractHybridModel, params: CatapultParams,
                 knot_dt: float, info: dict | None = None, digest: str = ""):
        self.net, self.reach, self.model, self.params = net.eval(), reach.eval(), model, params
        self.knot_dt = float(knot_dt)
        self.n_knots = net.n_knots
        self.f_max = float(params.actuator.f_max)
        self.kind = "hybrid" if isinstance(model, HybridRotorModel) and model.net is not None else "physics"
        self.info = dict(info or {})
        self._digest = digest

    def model_hash(self) -> str:
        """16 hex digits identifying the weights and the parameter set."""
        return self._digest[:16]

    @torch.no_grad()
    def predict(self, targets: Any) -> dict[str, np.ndarray]:
        """Knots and reachability for targets ``(N, 2)`` = ``(omega [rad/s], t_launch [s])``.

        Returns ``{"knots_N": (N, K), "p_reachable": (N,)}`` (numpy, float64); the knots lie in
        ``[-f_max, f_max]`` by construction. ``p_reachable`` is 0 outside the training box (the
        reachability head has seen no label there).
        """
        tg = torch.as_tensor(np.asarray(targets, dtype=float), dtype=torch.float64).reshape(-1, 2)
        if not torch.isfinite(tg).all():
            raise InputError("inverse: targets must be finite numbers")
        knots = self.net(tg).clamp(-self.f_max, self.f_max)     # a no-op by construction; kept as a guard
        # outside the target box the head was never trained: no claim of reachability there
        w_lo, w_hi, t_lo, t_hi = self.reach.box
        inside = (tg[:, 0] >= w_lo) & (tg[:, 0] <= w_hi) & (tg[:, 1] >= t_lo) & (tg[:, 1] <= t_hi)
        p = torch.sigmoid(self.reach(tg)) * inside
        return {"knots_N": knots.numpy(), "p_reachable": p.numpy()}

    @torch.no_grad()
    def simulate(self, knots: Any, *, dt: float = 1e-3, t_end: float = 0.5) -> dict[str, np.ndarray]:
        """Launch outcome of knot vectors ``(N, K)`` with the model this policy was trained for."""
        k = torch.as_tensor(np.asarray(knots, dtype=float), dtype=torch.float64).reshape(-1, self.n_knots)
        r = simulate(self.model, self.params, Knots(k, self.knot_dt), dt=dt, t_end=t_end, throw=False)
        return {"launched": r.launched.numpy(), "omega_launch_rad_s": r.omega_launch.numpy(),
                "t_launch_s": r.t_launch.numpy(), "theta_launch_rad": r.theta_launch.numpy(),
                "min_tension_N": r.min_tension.numpy(), "peak_tension_N": r.peak_tension.numpy()}

    def query(self, omega: float, t_launch: float) -> dict[str, Any]:
        """Knots, reachability and simulated outcome for one target (the ``python -m learned.inverse`` JSON object).

        ``omega`` [rad/s], ``t_launch`` [s] from the command start; ``inference_time_s`` is the
        forward pass's wall time [s].
        """
        t0 = time.perf_counter()
        pred = self.predict(np.array([[omega, t_launch]]))
        t_inf = time.perf_counter() - t0
        knots = pred["knots_N"][0]
        out = self.simulate(knots[None, :])
        launched = bool(out["launched"][0])
        w, t = float(out["omega_launch_rad_s"][0]), float(out["t_launch_s"][0])
        return {
            "target": {"omega_rad_s": omega, "t_launch_s": t_launch},
            "knots_N": [float(v) for v in knots], "knot_dt_s": self.knot_dt,
            "predicted_reachable": bool(pred["p_reachable"][0] >= 0.5), "p_reachable": float(pred["p_reachable"][0]),
            "outcome": {"launched": launched, "omega_launch_rad_s": w if launched else None,
                        "t_launch_s": t if launched else None,
                        "theta_launch_rad": float(out["theta_launch_rad"][0]) if launched else None,
                        "error_omega_rad_s": w - omega if launched else None,
                        "error_t_s": t - t_launch if launched else None},
            "model": self.kind, "f_max_N": self.f_max, "inference_time_s": t_inf,
            "model_hash": self.model_hash(),
        }


def _sub_state(state: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def load_inverse(path: str | Path) -> InversePolicy:
    """Read a checkpoint of :class:`learned.inversion.system.InverseSystem` (``weights_only=True``).

    The parameter set and the residual network's weights come from the checkpoint itself (it names
    no file it depends on). Raises :class:`~sysid.InputError` (one line naming the file) when it is
    missing, unreadable, or not an inverse-model checkpoint.
    """
    p = Path(path)
    ck = read_checkpoint(p)
    hp, state = ck["hyper_parameters"], ck["state_dict"]
    if "physics_params" not in hp or "n_knots" not in hp:
        raise InputError(f"{path} is not a checkpoint of the inverse model (learned.train_inverse)")
    try:
        params = CatapultParams.from_dict(hp["physics_params"], source=str(path))
        box = tuple(hp["box"])
        lo, hi = (float(v) for v in hp["bounds"])
        # a checkpoint from before the switch family has no "parametrisation": one output per knot
        net = InverseNet(int(hp["n_knots"]), lo, hi, box, tuple(hp["hidden"]), hp.get("parametrisation", "knots"),
                         float(hp["knot_dt"])).double()
        net.load_state_dict(_sub_state(state, "net."))
        reach = ReachNet(box, tuple(hp["reach_hidden"])).double()
        reach.load_state_dict(_sub_state(state, "reach."))
        residual = None
        if hp.get("residual_config"):
            residual = ResidualNet(**hp["residual_config"]).double()
            residual.load_state_dict(_sub_state(state, "residual."))
            residual.eval()
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: does not match an inverse model ({first[:200]})") from None
    h = hashlib.sha256(p.read_bytes())
    info = {"box": list(box), "physics": hp.get("physics"), "hybrid": hp.get("hybrid"),
            "epoch": ck.get("epoch"), "global_step": ck.get("global_step")}
    return InversePolicy(net, reach, hybrid_model(residual), params, float(hp["knot_dt"]), info, h.hexdigest())
