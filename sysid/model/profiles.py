"""Commanded flexor-force profiles ``f_fc(t)`` [N], batched and differentiable in torch.

Time zero is the command start. Every profile holds ``batch`` rows and evaluates
``value(t)`` for ``t`` of shape ``(batch,)``. Besides values, a profile tells the
simulator where its kinks are (``next_breakpoint``), so that integration steps end on them,
and solves exactly for the first time its value drops below a level (``first_time_below``),
which is the release event of the ``pre`` state.

Profiles are *raw* commands; the models clip them (``[-f_max, f_max]`` for the
rotordynamics model, ``>= 0`` for the simple model) and report the clipping.

* :class:`PolyDecay` (eq. 7): ``f0 (1 - (t / t_d)^n)`` for ``0 <= t < t_d``, else 0.
* :class:`Knots`: values every ``knot_dt`` (default 5 ms) from ``t = 0``, linearly
  interpolated, held at the last knot after the horizon ``(K - 1) knot_dt``.
* :class:`Constant`: ``f`` for all ``t``.
* :class:`MixedProfile`: rows of polynomial decays and rows of knots in one batch.

:func:`batch_profile` builds the one profile object of a list of manifest profile specs
(:class:`sysid.data.dataset.ProfileSpec`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Sequence, Union

import torch

from sysid._defaults import DEFAULT_KNOT_DT
from sysid._errors import InputError

__all__ = ["AbstractProfile", "PolyDecay", "Knots", "Constant", "MixedProfile", "DEFAULT_KNOT_DT", "batch_profile",
           "require_float64"]

Num = Union[float, Sequence[float], torch.Tensor]
_INF = math.inf
FLOAT64_REASON = ("the event tolerances (knot breakpoints to 1e-12 relative, crossings to 1e-9 of a step) "
                  "are below float32 resolution, so steps shrink to zero and the simulation stalls")


def require_float64(dtype, what: str) -> None:
    """Raise :class:`InputError` unless ``dtype`` is ``torch.float64``.

    Parameters
    ----------
    dtype
        The tensor dtype asked for or found.
    what
        Names the argument or field in the one-line message.
    """
    if dtype != torch.float64:
        raise InputError(f"{what}: dtype must be torch.float64, got {dtype} ({FLOAT64_REASON})")


def _as_batch(v: Num, dtype, device, name: str) -> torch.Tensor:
    try:
        t = v if isinstance(v, torch.Tensor) else torch.as_tensor(v, dtype=dtype, device=device)
    except (TypeError, ValueError) as exc:
        raise InputError(f"profile: '{name}' must be a number or a 1-d batch of numbers ({exc})") from None
    t = t.to(dtype=dtype, device=device)
    if t.dim() == 0:
        t = t.reshape(1)
    if t.dim() != 1:
        raise InputError(f"profile: '{name}' must be a scalar or a 1-d batch, got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t.detach()).all()):
        raise InputError(f"profile: '{name}' must be finite")
    return t


class AbstractProfile(ABC):
    """A batch of raw command profiles. Subclasses are immutable."""

    batch: int

    @abstractmethod
    def value(self, t: torch.Tensor) -> torch.Tensor:
        """Raw command [N] at times ``t`` [s], shape ``(batch,)`` -> ``(batch,)``."""

    @abstractmethod
    def next_breakpoint(self, t: torch.Tensor) -> torch.Tensor:
        """First kink strictly after ``t`` [s] (``inf`` if none), shape ``(batch,)``."""

    @abstractmethod
    def next_crossing(self, level: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """First time strictly after ``t`` (before the next breakpoint) where the raw value crosses
        ``level`` (``inf`` if none): a kink of the clipped command, where steps must end."""

    @abstractmethod
    def first_time_below(self, level: torch.Tensor, t_from: torch.Tensor) -> torch.Tensor:
        """Earliest ``t >= t_from`` with ``value(t) < level`` (``inf`` if never), shape ``(batch,)``.

        Differentiable with respect to the profile's tensors and ``level`` where the
        crossing is transversal.
        """

    @abstractmethod
    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Minimum and maximum raw value over ``t >= 0``, each of shape ``(batch,)``."""

    @abstractmethod
    def index(self, idx: torch.Tensor) -> "AbstractProfile":
        """The rows ``idx`` as a new profile."""

    def __call__(self, t: torch.Tensor) -> torch.Tensor:
        return self.value(t)


class PolyDecay(AbstractProfile):
    """Polynomial decay ``f0 (1 - (t/t_d)^n)`` for ``t < t_d``, else 0 (eq. 7).

    Parameters
    ----------
    f0
        Initial force [N], scalar or ``(batch,)``.
    t_d
        Decay time [s] > 0, scalar or ``(batch,)``.
    n
        Exponent > 0, scalar or ``(batch,)``.
    dtype, device
        Tensor dtype (``torch.float64`` only: the simulator's event tolerances need it) and
        device of the rows; tensors of other dtypes are cast.
    """

    def __init__(self, f0: Num, t_d: Num, n: Num, *, dtype=torch.float64, device=None):
        require_float64(dtype, "profile")
        f0 = _as_batch(f0, dtype, device, "f0")
        t_d = _as_batch(t_d, dtype, device, "t_d")
        n = _as_batch(n, dtype, device, "n")
        if bool((t_d.detach() <= 0).any()):
            raise InputError("profile: 't_d' must be > 0")
        if bool((n.detach() <= 0).any()):
            raise InputError("profile: 'n' must be > 0")
        self.f0, self.t_d, self.n = torch.broadcast_tensors(f0, t_d, n)
        self.batch = self.f0.shape[0]

    def value(self, t: torch.Tensor) -> torch.Tensor:
        ratio = (t / self.t_d).clamp(min=1e-300, max=1.0)  # clamp keeps pow's gradient finite at t = 0
        f = self.f0 * (1.0 - ratio**self.n)
        return torch.where(t < self.t_d, f, torch.zeros_like(f))

    def next_breakpoint(self, t: torch.Tensor) -> torch.Tensor:
        return torch.where(t < self.t_d, self.t_d, torch.full_like(t, _INF))

    def next_crossing(self, level: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        level = torch.as_tensor(level, dtype=self.f0.dtype, device=self.f0.device).expand_as(self.f0)
        f0 = torch.where(self.f0 != 0, self.f0, torch.ones_like(self.f0))
        q = 1.0 - level / f0                                         # (t/t_d)^n at the crossing
        ok = (self.f0 != 0) & (q > 0) & (q < 1)
        tc = self.t_d * torch.where(ok, q, torch.full_like(q, 0.5)) ** (1.0 / self.n)
        return torch.where(ok & (tc > t), tc, torch.full_like(tc, _INF)).detach()

    def first_time_below(self, level: torch.Tensor, t_from: torch.Tensor) -> torch.Tensor:
        level = torch.as_tensor(level, dtype=self.f0.dtype, device=self.f0.device).expand_as(self.f0)
        f0 = self.f0
        now = self.value(t_from) < level
        # f0 >= 0: non-increasing from f0 to 0; crossing of a level in (0, f0] at t*.
        frac = (1.0 - level / torch.where(f0 > 0, f0, torch.ones_like(f0))).clamp(min=0.0, max=1.0)
        pos = frac > 0
        t_star = torch.where(pos, self.t_d * torch.where(pos, frac, torch.ones_like(frac)) ** (1.0 / self.n),
                             torch.zeros_like(frac))
        cross = (f0 > 0) & (level > 0) & (level <= f0)
        t_cross = torch.where(cross, torch.maximum(t_star, t_from), torch.full_like(t_star, _INF))
        return torch.where(now, t_from, t_cross)

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros_like(self.f0)
        return torch.minimum(self.f0, z), torch.maximum(self.f0, z)

    def index(self, idx: torch.Tensor) -> "PolyDecay":
        out = PolyDecay.__new__(PolyDecay)
        out.f0, out.t_d, out.n = self.f0[idx], self.t_d[idx], self.n[idx]
        out.batch = out.f0.shape[0]
        return out


class Knots(AbstractProfile):
    """Force knots every ``knot_dt`` seconds, linearly interpolated.

    Parameters
    ----------
    values
        Knot forces [N], shape ``(batch, K)`` or ``(K,)``; knot ``i`` sits at ``t = i knot_dt``.
    knot_dt
        Knot interval [s] > 0 (default 5 ms).
    dtype, device
        Tensor dtype (``torch.float64`` only: the simulator's event tolerances need it) and
        device of the knots; tensors of other dtypes are cast.

    Notes
    -----
    Before ``t = 0`` the first knot holds; after the horizon ``(K - 1) knot_dt`` the last knot
    holds. A single knot is a constant command.
    """

    def __init__(self, values: Num, knot_dt: float = DEFAULT_KNOT_DT, *, dtype=torch.float64, device=None):
        require_float64(dtype, "profile")
        try:
            v = values if isinstance(values, torch.Tensor) else torch.as_tensor(values, dtype=dtype, device=device)
        except (TypeError, ValueError) as exc:
            raise InputError(f"profile: knots must be a (batch, K) array of numbers ({exc})") from None
        v = v.to(dtype=dtype, device=device)
        if v.dim() == 1:
            v = v.unsqueeze(0)
        if v.dim() != 2 or v.shape[1] < 1:
            raise InputError(f"profile: knots must have shape (batch, K) with K >= 1, got {tuple(v.shape)}")
        if not bool(torch.isfinite(v.detach()).all()):
            raise InputError("profile: knot values must be finite")
        if not (isinstance(knot_dt, (int, float)) and math.isfinite(knot_dt) and knot_dt > 0):
            raise InputError(f"profile: 'knot_dt' must be a positive number, got {knot_dt!r}")
        self.values = v
        self.knot_dt = float(knot_dt)
        self.batch, self.n_knots = v.shape
        self.horizon = (self.n_knots - 1) * self.knot_dt

    def value(self, t: torch.Tensor) -> torch.Tensor:
        K = self.n_knots
        if K == 1:
            return self.values[:, 0] + 0.0 * t
        u = (t / self.knot_dt).clamp(min=0.0, max=float(K - 1))
        i = torch.floor(u.detach()).long().clamp(max=K - 2)
        w = u - i.to(u.dtype)
        a = self.values.gather(1, i.unsqueeze(1)).squeeze(1)
        b = self.values.gather(1, (i + 1).unsqueeze(1)).squeeze(1)
        return a + w * (b - a)

    def next_breakpoint(self, t: torch.Tensor) -> torch.Tensor:
        # next knot time strictly after t (with a relative tolerance against round-off)
        k = torch.floor(t.detach() / self.knot_dt * (1 + 1e-12) + 1e-9) + 1.0
        nxt = k * self.knot_dt
        return torch.where(nxt <= self.horizon * (1 + 1e-12), nxt, torch.full_like(nxt, _INF))

    def next_crossing(self, level: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        level = torch.as_tensor(level, dtype=self.values.dtype, device=self.values.device).expand(self.batch)
        inf = torch.full_like(t, _INF)
        if self.n_knots == 1:
            return inf
        t = t.detach()
        tb = torch.minimum(self.next_breakpoint(t), torch.full_like(t, self.horizon))
        a, b = self.value(t).detach(), self.value(tb).detach()
        cross = ((a - level) * (b - level) < 0) & (tb > t)
        frac = (level - a) / torch.where(cross, b - a, torch.ones_like(a))
        tc = t + frac * (tb - t)
        return torch.where(cross & (tc > t), tc, inf)

    def first_time_below(self, level: torch.Tensor, t_from: torch.Tensor) -> torch.Tensor:
        level = torch.as_tensor(level, dtype=self.values.dtype, device=self.values.device).expand(self.batch)
        now = self.value(t_from) < level
        K = self.n_knots
        if K == 1:
            return torch.where(now, t_from, torch.full_like(t_from, _INF))
        times = torch.arange(K, dtype=self.values.dtype, device=self.values.device) * self.knot_dt  # (K,)
        t0, t1 = times[:-1], times[1:]
        seg_start = torch.maximum(t0.unsqueeze(0), t_from.unsqueeze(1))  # (B, K-1)
        a = self.value_matrix(seg_start)
        b = self.values[:, 1:]
        valid = (t1.unsqueeze(0) > t_from.unsqueeze(1)) & (b < level.unsqueeze(1))
        anyv = valid.any(dim=1)
        j = torch.argmax(valid.to(torch.int8), dim=1, keepdim=True)
        ts, aj, bj = seg_start.gather(1, j).squeeze(1), a.gather(1, j).squeeze(1), b.gather(1, j).squeeze(1)
        t_end = t1[j.squeeze(1)]
        denom = torch.where(anyv, aj - bj, torch.ones_like(aj))
        frac = ((aj - level) / denom).clamp(min=0.0, max=1.0)
        t_cross = torch.where(anyv, ts + frac * (t_end - ts), torch.full_like(ts, _INF))
        return torch.where(now, t_from, t_cross)

    def value_matrix(self, t: torch.Tensor) -> torch.Tensor:
        """Values at a matrix of times ``t`` of shape ``(batch, M)``."""
        K = self.n_knots
        if K == 1:
            return self.values[:, :1] + 0.0 * t
        u = (t / self.knot_dt).clamp(min=0.0, max=float(K - 1))
        i = torch.floor(u.detach()).long().clamp(max=K - 2)
        w = u - i.to(u.dtype)
        a = self.values.gather(1, i)
        b = self.values.gather(1, i + 1)
        return a + w * (b - a)

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.values.min(dim=1).values, self.values.max(dim=1).values

    def index(self, idx: torch.Tensor) -> "Knots":
        out = Knots.__new__(Knots)  # rows of a validated profile: no re-validation
        out.values, out.knot_dt, out.n_knots, out.horizon = self.values[idx], self.knot_dt, self.n_knots, self.horizon
        out.batch = out.values.shape[0]
        return out


class Constant(AbstractProfile):
    """Constant command ``f`` [N], scalar or ``(batch,)``."""

    def __init__(self, f: Num, *, dtype=torch.float64, device=None):
        require_float64(dtype, "profile")
        self.f = _as_batch(f, dtype, device, "f")
        self.batch = self.f.shape[0]

    def value(self, t: torch.Tensor) -> torch.Tensor:
        return self.f + 0.0 * t

    def next_breakpoint(self, t: torch.Tensor) -> torch.Tensor:
        return torch.full_like(t, _INF)

    def next_crossing(self, level: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return torch.full_like(t, _INF)

    def first_time_below(self, level: torch.Tensor, t_from: torch.Tensor) -> torch.Tensor:
        return torch.where(self.f < level, t_from, torch.full_like(t_from, _INF))

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.f, self.f

    def index(self, idx: torch.Tensor) -> "Constant":
        out = Constant.__new__(Constant)
        out.f = self.f[idx]
        out.batch = out.f.shape[0]
        return out


class MixedProfile(AbstractProfile):
    """Rows of polynomial decays and rows of knots in one batch (for one batched ``simulate``).

    Parameters
    ----------
    poly : PolyDecay
        ``B`` rows (rows where ``is_poly`` is False are ignored).
    knots : Knots
        ``B`` rows (rows where ``is_poly`` is True are ignored).
    is_poly : torch.Tensor of bool, shape (B,)
        Which rows are polynomial decays.
    """

    def __init__(self, poly: PolyDecay, knots: Knots, is_poly: torch.Tensor):
        if not (poly.batch == knots.batch == is_poly.shape[0]):
            raise InputError("MixedProfile: poly, knots and is_poly must have the same batch")
        self.poly, self.knots, self.is_poly = poly, knots, is_poly.to(torch.bool)
        self.values = knots.values          # dtype/device reference for the simulator
        self.batch = poly.batch

    def _pick(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return torch.where(self.is_poly, a, b)

    def value(self, t):
        return self._pick(self.poly.value(t), self.knots.value(t))

    def next_breakpoint(self, t):
        return self._pick(self.poly.next_breakpoint(t), self.knots.next_breakpoint(t))

    def next_crossing(self, level, t):
        return self._pick(self.poly.next_crossing(level, t), self.knots.next_crossing(level, t))

    def first_time_below(self, level, t_from):
        return self._pick(self.poly.first_time_below(level, t_from), self.knots.first_time_below(level, t_from))

    def bounds(self):
        (pl, ph), (kl, kh) = self.poly.bounds(), self.knots.bounds()
        return self._pick(pl, kl), self._pick(ph, kh)

    def index(self, idx):
        return MixedProfile(self.poly.index(idx), self.knots.index(idx), self.is_poly[idx])


def batch_profile(specs: Sequence, dtype=torch.float64) -> AbstractProfile:
    """One profile object with a row per spec: ``PolyDecay``, ``Knots`` or a :class:`MixedProfile`.

    Parameters
    ----------
    specs
        Profile specs with the fields of :class:`sysid.data.dataset.ProfileSpec`: ``kind``
        (``"poly"`` or ``"knots"``), ``f0_N, t_d_s, n`` (poly) or ``knot_dt_s, knots_N`` (knots).
    dtype
        Tensor dtype of the profile; only ``torch.float64`` is accepted (see
        :func:`require_float64`).

    Knot rows of different lengths are padded with their last value (held anyway); all knot
    rows must share one ``knot_dt_s``.

    Raises
    ------
    InputError
        No specs, knot rows with different ``knot_dt_s``, or a dtype other than float64.
    """
    require_float64(dtype, "batch_profile")
    if not specs:
        raise InputError("batch_profile: no profiles")
    is_poly = torch.tensor([s.kind == "poly" for s in specs])
    knot_dts = {s.knot_dt_s for s in specs if s.kind == "knots"}
    if len(knot_dts) > 1:
        raise InputError(f"profiles: all knot profiles of one run must share knot_dt_s (got {sorted(knot_dts)})")
    f0 = [s.f0_N if s.kind == "poly" else 0.0 for s in specs]
    td = [s.t_d_s if s.kind == "poly" else 1.0 for s in specs]
    n = [s.n if s.kind == "poly" else 1.0 for s in specs]
    poly = PolyDecay(f0, td, n, dtype=dtype)
    if bool(is_poly.all()):
        return poly
    K = max(len(s.knots_N) for s in specs if s.kind == "knots")
    rows = []
    for s in specs:
        v = list(s.knots_N) if s.kind == "knots" else [0.0]
        rows.append(v + [v[-1]] * (K - len(v)))
    knots = Knots(torch.tensor(rows, dtype=dtype), knot_dt=knot_dts.pop(), dtype=dtype)
    if not bool(is_poly.any()):
        return knots
    return MixedProfile(poly, knots, is_poly)
