"""Closed-loop check: replay exported profile tables on the virtual rig that made the dataset.

This is the only module of the project that reads a dataset's ``truth.json`` (the rig's true
parameters and friction law, :mod:`sysid.synth`); the fit and the training stages never do.

What is replayed
----------------
The firmware plays a profile's ``knots_counts`` (signed PWM duty counts, one per ``knot_dt_s``)
by linear interpolation in fixed point, one duty per 20 us tick
(:func:`learned.deploy.firmware_model.play`); the delivered force is ``duty * newtons_per_count``. The
simulator is driven by the piecewise-linear profile through ``knots_counts * newtons_per_count``
at the 5 ms knots (:class:`sysid.model.profiles.Knots`), and :func:`play_check` verifies, per profile,
that the firmware's tick-by-tick duty stays within 1 LSB (one count) of that profile; the
largest deviation (in counts) is reported as ``play_check``. (Simulating the 10 250 ticks of a
profile as knots instead would force a step per tick for no change beyond one LSB.)

The rig
-------
:func:`load_truth` builds the rig's base parameter set (``truth.json: base_parameters``) with its
friction law object as ``friction.law`` (``friction_law``: ``rig_low_speed`` with its ``kappa, lam``
becomes :class:`sysid.model.friction.LowSpeedFriction` ``(kappa, lam)``, as the rig simulates it; a
parameter-file law name, e.g. ``coulomb``, becomes its object). Every profile is simulated on the base
truth (no trial variation); ``variations > 0`` adds that many log-normal draws per profile of the
rig's trial-to-trial variation (``settings.variation``), reported separately.

Metrics (per table, ``physics`` and ``hybrid``): ``median_abs_domega_rad_s, median_abs_dt_s,
p95_abs_domega_rad_s, p95_abs_dt_s, n_targets, n_launched, n_full_stroke, n_fizzled``, over all targets and
split at ``split_rad_s`` (80 rad/s) of the target launch rate (``low`` below, ``high`` at or above).
A profile that does not launch counts with achieved omega 0 (its ``|domega|`` is the target) and is
left out of the launch-time errors (``n_launched`` says how many did launch). A profile whose leg
sticks mid-stroke on the rig (a fizzle: it "launches" at a crawl, ``theta_launch < theta_k``;
``full_stroke`` False in its row) counts with what it achieved, in both errors;
``n_fizzled = n_targets - n_full_stroke`` counts the fizzles.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from sysid._cli import AtomicOutputs, json_ready
from sysid._errors import InputError
from sysid.model.friction import LAW_NAMES, LowSpeedFriction
from sysid.model.hybrid import full_stroke
from sysid.model.params import CatapultParams
from sysid.model.profiles import Knots
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import DEFAULT_T_END, simulate

__all__ = ["Truth", "load_truth", "load_table", "play_check", "replay", "summarize", "run_closed_loop", "closed_loop_figure",
           "TICK_S", "SPLIT_RAD_S"]

TICK_S = 20e-6          # s: the firmware's update interval (50 kHz)
SPLIT_RAD_S = 80.0


@dataclass(frozen=True)
class Truth:
    """The rig's truth: base parameters, whose ``friction.law`` is the truth's law object.

    Attributes
    ----------
    params : CatapultParams
        Base parameters, ``friction.law`` the truth's law (e.g. ``LowSpeedFriction(kappa, lam)``).
    variation : dict
        ``{dotted name: relative std}`` of the rig's trial-to-trial variation.
    source : str
        The ``truth.json`` read.
    """

    params: CatapultParams
    variation: dict
    source: str

    @property
    def law(self):
        """The truth's friction law object (``params.friction.law``)."""
        return self.params.friction.law


def load_truth(path: str | Path) -> Truth:
    """Read a rig's ``truth.json`` (module notes). One-line :class:`~sysid.InputError` on problems."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"truth: {p} does not exist") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"truth: cannot read {p} ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("base_parameters"), dict):
        raise InputError(f"truth: {p}: no 'base_parameters' mapping")
    law_doc = data.get("friction_law") or {"name": data["base_parameters"].get("friction", {}).get("law", "coulomb")}
    name = law_doc.get("name") if isinstance(law_doc, dict) else None
    rig_law = LowSpeedFriction.name
    if name == rig_law:
        try:
            law = LowSpeedFriction(kappa=float(law_doc["kappa"]), lam=float(law_doc["lam"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"truth: {p}: friction_law: {rig_law} needs numbers kappa and lam ({exc})") from None
    elif name in LAW_NAMES:
        law = name
    else:
        raise InputError(f"truth: {p}: friction_law.name {name!r} is unknown (known: {', '.join(LAW_NAMES)}, "
                         f"{rig_law})")
    base = json.loads(json.dumps(data["base_parameters"]))
    base.setdefault("friction", {})["law"] = law
    params = CatapultParams.from_dict(base, source=f"{p}: base_parameters")
    variation = (data.get("settings") or {}).get("variation") or {}
    return Truth(params=params, variation=dict(variation), source=str(p))


def load_table(path: str | Path) -> dict:
    """An exported ``profiles.json`` (``learned.export``), checked for the fields used here."""
    p = Path(path)
    try:
        table = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"table: cannot read {p} ({exc})") from None
    for key in ("knot_dt_s", "newtons_per_count", "profiles"):
        if key not in table:
            raise InputError(f"table: {p}: missing field {key!r}")
    for i, pr in enumerate(table["profiles"]):
        for key in ("target_omega_rad_s", "target_t_launch_s", "knots_counts"):
            if key not in pr:
                raise InputError(f"table: {p}: profiles[{i}]: missing field {key!r}")
    return table


def ticks_per_knot(table: Mapping) -> int:
    n = float(table["knot_dt_s"]) / TICK_S
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"table: knot_dt_s {table['knot_dt_s']} is not a whole number of {TICK_S * 1e6:g} us ticks")
    return int(round(n))


def play_check(table: Mapping) -> dict:
    """Largest |firmware duty - linear interpolation of the knots| over every tick, in counts.

    Uses :func:`learned.deploy.firmware_model.play` (the signed duty per tick) against
    :func:`learned.deploy.firmware_model.exact` (the exact interpolation at the same ticks). Returns ``{max_dev_counts, within_1_lsb, n_profiles}``.
    """
    from learned.deploy.firmware_model import exact, play

    tpk = ticks_per_knot(table)
    worst = 0.0
    for pr in table["profiles"]:
        counts = np.asarray(pr["knots_counts"], dtype=np.int64)
        # the last write is the player's brake (0) after the final knot: not part of the profile
        dev = np.abs(play(counts, tpk).astype(float) - exact(counts, tpk))[:-1]
        worst = max(worst, float(dev.max()) if dev.size else 0.0)
    return {"max_dev_counts": worst, "within_1_lsb": bool(worst <= 1.0 + 1e-9), "n_profiles": len(table["profiles"]),
            "ticks_per_knot": tpk}


def _forces(table: Mapping) -> np.ndarray:
    """``(B, K)`` knot forces [N] the firmware delivers: ``knots_counts * newtons_per_count``."""
    rows = [list(map(float, pr["knots_counts"])) for pr in table["profiles"]]
    K = max(len(r) for r in rows)
    rows = [r + [r[-1]] * (K - len(r)) for r in rows]
    return np.asarray(rows) * float(table["newtons_per_count"])


def _simulate(truth: Truth, knots_N: np.ndarray, knot_dt: float, overrides: Optional[dict] = None,
              t_end: float = DEFAULT_T_END):
    p = truth.params if not overrides else truth.params.replace(
        **{k: torch.as_tensor(v, dtype=torch.float64) for k, v in overrides.items()})
    res = simulate(RotorModel(), p, Knots(torch.as_tensor(knots_N, dtype=torch.float64), knot_dt=knot_dt,
                                          dtype=torch.float64), t_end=t_end, throw=False)
    launched = res.launched.cpu().numpy().astype(bool)
    full = np.asarray(full_stroke(launched, res.theta_launch.detach().cpu().numpy(),
                                  float(truth.params.extensor.theta_k)), dtype=bool)
    return launched, res.omega_launch.detach().cpu().numpy(), res.t_launch.detach().cpu().numpy(), full


def replay(table: Mapping, truth: Truth, *, variations: int = 0, seed: int = 0) -> list[dict]:
    """Per-target rows: target, the table's prediction, achieved on the base truth (and draws).

    Each row: ``index, target_omega_rad_s, target_t_launch_s, predicted_omega_rad_s,
    predicted_t_launch_s, launched, achieved_omega_rad_s, achieved_t_launch_s, domega_rad_s,
    dt_s, full_stroke`` and, with ``variations``, ``varied_abs_domega_median_rad_s, varied_abs_dt_median_s``.
    """
    profs = table["profiles"]
    if not profs:
        return []
    knots = _forces(table)
    dt = float(table["knot_dt_s"])
    launched, om, tl, full = _simulate(truth, knots, dt)
    rows = []
    for i, pr in enumerate(profs):
        pred = pr.get("predicted") or {}
        w_t, t_t = float(pr["target_omega_rad_s"]), float(pr["target_t_launch_s"])
        a_w = float(om[i]) if launched[i] else 0.0
        a_t = float(tl[i]) if launched[i] else math.nan
        rows.append({"index": pr.get("index", i), "target_omega_rad_s": w_t, "target_t_launch_s": t_t,
                     "predicted_omega_rad_s": pred.get("omega_launch_rad_s"),
                     "predicted_t_launch_s": pred.get("t_launch_s"), "launched": bool(launched[i]),
                     "achieved_omega_rad_s": a_w, "achieved_t_launch_s": a_t,
                     "domega_rad_s": a_w - w_t, "dt_s": a_t - t_t, "full_stroke": bool(full[i])})
    if variations > 0 and truth.variation:
        rng = np.random.default_rng(seed)
        B = len(profs)
        base = truth.params.to_dict()
        ov = {}
        for key in sorted(truth.variation):
            g, _, name = key.partition(".")
            ov[key] = base[g][name] * np.exp(float(truth.variation[key]) * rng.standard_normal(B * variations))
        l2, o2, t2, _ = _simulate(truth, np.repeat(knots, variations, axis=0), dt, ov)
        for i, r in enumerate(rows):
            sl = slice(i * variations, (i + 1) * variations)
            dw = np.where(l2[sl], o2[sl], 0.0) - r["target_omega_rad_s"]
            dtt = np.where(l2[sl], t2[sl], np.nan) - r["target_t_launch_s"]
            r["varied_abs_domega_median_rad_s"] = float(np.median(np.abs(dw)))
            r["varied_abs_dt_median_s"] = float(np.nanmedian(np.abs(dtt))) if np.isfinite(dtt).any() else None
            r["varied_n_launched"] = int(l2[sl].sum())
    return rows


def _stats(rows: Sequence[dict]) -> dict:
    dw = np.array([abs(r["domega_rad_s"]) for r in rows], dtype=float)
    dt = np.array([abs(r["dt_s"]) for r in rows if r["launched"]], dtype=float)

    def q(v, p):
        return float(np.percentile(v, p)) if v.size else None
    out = {"median_abs_domega_rad_s": q(dw, 50), "median_abs_dt_s": q(dt, 50),
           "p95_abs_domega_rad_s": q(dw, 95), "p95_abs_dt_s": q(dt, 95), "n_targets": len(rows),
           "n_launched": int(sum(r["launched"] for r in rows)),
           "n_full_stroke": int(sum(bool(r.get("full_stroke", r["launched"])) for r in rows))}
    out["n_fizzled"] = out["n_targets"] - out["n_full_stroke"]
    if rows and "varied_abs_domega_median_rad_s" in rows[0]:
        v = np.array([r["varied_abs_domega_median_rad_s"] for r in rows], dtype=float)
        out["varied_median_abs_domega_rad_s"] = q(v, 50)
    return out


def summarize(rows: Sequence[dict], split_rad_s: float = SPLIT_RAD_S) -> dict:
    """Metrics over all targets (top level, as the report's ``closed_loop.{physics,hybrid}`` names them),
    and again as ``all``, ``low`` (target omega below ``split_rad_s``) and ``high``."""
    overall = _stats(rows)
    return {**overall, "all": overall,
            "low": _stats([r for r in rows if r["target_omega_rad_s"] < split_rad_s]),
            "high": _stats([r for r in rows if r["target_omega_rad_s"] >= split_rad_s]),
            "split_rad_s": float(split_rad_s)}


def _rows_csv(per: Mapping[str, list[dict]]) -> str:
    cols = ["pipeline", "index", "target_omega_rad_s", "target_t_launch_s", "predicted_omega_rad_s",
            "predicted_t_launch_s", "launched", "achieved_omega_rad_s", "achieved_t_launch_s", "domega_rad_s", "dt_s",
            "full_stroke"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for name, rows in per.items():
        for r in rows:
            w.writerow([name] + ["" if r.get(c) is None or (isinstance(r.get(c), float) and not math.isfinite(r[c]))
                                 else (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols[1:]])
    return buf.getvalue()


def closed_loop_figure(per: Mapping[str, list[dict]]):
    """Achieved against target launch rate and time, both pipelines side by side (a matplotlib Figure)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    nan = float("nan")
    for name, rows, mk in ((n, r, m) for (n, r), m in zip(per.items(), ("o", "s", "^"))):
        if not rows:
            continue
        axes[0].plot([r["target_omega_rad_s"] for r in rows],
                     [nan if r["achieved_omega_rad_s"] is None else r["achieved_omega_rad_s"] for r in rows],
                     mk, mfc="none", label=name)
        axes[1].plot([1e3 * r["target_t_launch_s"] for r in rows],
                     [nan if r["achieved_t_launch_s"] is None else 1e3 * r["achieved_t_launch_s"] for r in rows],
                     mk, mfc="none", label=name)
    for ax, lab in ((axes[0], "launch rate [rad/s]"), (axes[1], "launch time [ms]")):
        lo, hi = ax.get_xlim()
        ax.plot([lo, hi], [lo, hi], "k:", lw=0.8)
        ax.set_xlabel(f"target {lab}")
        ax.set_ylabel(f"achieved {lab} (rig)")
        ax.legend()
    fig.suptitle("closed loop: exported tables replayed on the virtual rig")
    fig.tight_layout()
    return fig


def figure(per: Mapping[str, list[dict]], path) -> None:
    """:func:`closed_loop_figure` written to ``path`` (PNG)."""
    closed_loop_figure(per).savefig(path, format="png", dpi=90)


def run_closed_loop(tables: Mapping[str, str | Path], truth_path: str | Path, out_dir: str | Path, *,
                    variations: int = 0, seed: int = 0, split_rad_s: float = SPLIT_RAD_S,
                    progress: bool = False) -> dict:
    """Replay each table (``{pipeline name: profiles.json}``) on the truth; writes ``closed_loop.json``,
    ``targets.csv`` and ``closed_loop.png`` into ``out_dir`` (atomically). Returns the report."""
    truth = load_truth(truth_path)
    per, checks, summary = {}, {}, {}
    items = list(tables.items())
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="closed loop", unit="table", file=sys.stderr, leave=False)
    for name, path in items:
        table = load_table(path)
        try:
            checks[name] = play_check(table)
        except ImportError as exc:
            checks[name] = {"note": f"learned.firmware_model not available ({exc}); firmware playback not checked"}
        rows = replay(table, truth, variations=variations, seed=seed)
        per[name] = rows
        summary[name] = summarize(rows, split_rad_s)
    rep = {"truth": str(truth_path), "replay": "piecewise-linear knots_counts * newtons_per_count at knot_dt_s "
                                              "(firmware playback checked within 1 LSB: play_check)",
           "variations_per_target": int(variations), "seed": int(seed),
           "closed_loop": summary, "play_check": checks, "targets": per}
    text = json.dumps(json_ready(rep), indent=1, allow_nan=False) + "\n"
    out = Path(out_dir)
    with AtomicOutputs() as ao:
        ao.stage(out / "closed_loop.json", lambda p: p.write_text(text), "closed_loop.json")
        ao.stage(out / "targets.csv", lambda p: p.write_text(_rows_csv(per)), "targets.csv")
        ao.stage(out / "closed_loop.png", lambda p: figure(per, p), "closed_loop.png")
    return json.loads(text)
