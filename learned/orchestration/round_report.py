"""The loop's ``RUN/report.json`` and ``RUN/report.html``: the closed loop of every round, side by side.

Per round (``RUN/round<k>``, a whole pipeline run with its own report) and per table (``hybrid``,
the firmware's, and ``physics``): median and p95 of ``|d omega|`` [rad/s] and ``|d t|`` [s] of the
table replayed on the rig's base truth (:mod:`learned.deploy.closed_loop`), over all targets and
split at ``split_rad_s`` (80 rad/s); the rig's repeatability, the median over the profiles of the
standard deviation of their recorded trials (``RUN/recordings/round<k>``, the round's table as the
rig recorded it; :func:`learned.orchestration.rounds.repeatability`); how far the round's
correction moved the targets (``export/correction.json``), which targets lie below the rig's recorded
reach (``below_rig_floor``: the closed loop again without them, ``closed_loop_within_reach``; the
statistics above count them); whether a round is worse than the one
before (``worse_than_previous``, per table: its median ``|d omega|`` or ``|d t|`` grew by more than
the repeatability's standard error, or a 95th percentile by more than that or 10 %); whether the round's
fit absorbs model error and how far the model misses the recorded table
(:func:`learned.orchestration.adequacy.model_adequacy`). The figure shows every target's errors per round.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from sysid._cli import AtomicOutputs, json_ready

from learned.orchestration.adequacy import model_adequacy

__all__ = ["build_round_report", "write_round_report", "round_figure"]

TITLE = "catapult recording loop report"


def _read(p: Path) -> Optional[dict]:
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError):
        return None


def build_round_report(out: Path, rounds: Sequence[Mapping[str, Any]], *, settings: Mapping, total_wall_s: float) -> dict:
    """``report.json``'s content (module notes) from the round folders and the recordings."""
    from learned.orchestration.rounds import recorded_outcomes, repeatability

    per: list[dict] = []
    for r in rounds:
        run = Path(r["run_dir"])
        cl = _read(run / "closed_loop" / "closed_loop.json") or {}
        item: dict[str, Any] = {"round": r["round"], "run_dir": str(run), "datasets": r.get("datasets"),
                                "wall_s": r.get("wall_s"), "closed_loop": cl.get("closed_loop"),
                                "errors": {name: [{"target_omega_rad_s": t["target_omega_rad_s"],
                                                   "domega_rad_s": t["domega_rad_s"], "dt_s": t["dt_s"]}
                                                  for t in rows] for name, rows in (cl.get("targets") or {}).items()}}
        corr, reach = {}, {}
        for name, st in (("hybrid", "export"), ("physics", "export_physics")):
            c = _read(run / st / "correction.json")
            if c:
                corr[name] = {k: v for k, v in c.items() if k not in ("targets", "table")}
                reach[name] = _within_reach(c, (cl.get("targets") or {}).get(name), float(settings["closed_loop"]["split_rad_s"]))
        item["correction"] = corr or None
        item["below_rig_floor"] = {k: v for k, v in reach.items() if v} or None
        rec_json = _read(run / "recorded" / "recorded.json") or {}
        adequacy = model_adequacy(_read(run / "fit" / "report.json"), corr.get("hybrid"), rec_json.get("repeatability"))
        item["model_adequacy"] = adequacy["summary"] if adequacy else None
        item["fit_absorbs_model_error"] = adequacy["absorbs"] if adequacy else None
        rec = r.get("recordings")
        if rec and Path(rec).is_dir():
            item["recordings"] = rec
            item["repeatability"] = repeatability(recorded_outcomes([Path(rec)]))
        per.append(item)
    for prev, cur in zip(per, per[1:]):
        worse = {}
        rep = prev.get("repeatability") or {}
        n = max(1, int(rep.get("n_profiles") or 1))
        se_w = (rep.get("omega_sd_median_rad_s") or 0.0) / math.sqrt(n)
        se_t = (rep.get("t_sd_median_s") or 0.0) / math.sqrt(n)
        for name in ("hybrid", "physics"):
            a = ((prev.get("closed_loop") or {}).get(name) or {}).get("all") or {}
            b = ((cur.get("closed_loop") or {}).get(name) or {}).get("all") or {}
            if a.get("median_abs_domega_rad_s") is None or b.get("median_abs_domega_rad_s") is None:
                continue
            worse[name] = bool(b["median_abs_domega_rad_s"] > a["median_abs_domega_rad_s"] + se_w
                               or (b.get("median_abs_dt_s") or 0) > (a.get("median_abs_dt_s") or 0) + se_t
                               or (b.get("p95_abs_domega_rad_s") or 0) > (a.get("p95_abs_domega_rad_s") or 0)
                               + max(se_w, 0.1 * (a.get("p95_abs_domega_rad_s") or 0))
                               or (b.get("p95_abs_dt_s") or 0) > (a.get("p95_abs_dt_s") or 0)
                               + max(se_t, 0.1 * (a.get("p95_abs_dt_s") or 0)))
        cur["worse_than_previous"] = worse
    return {"kind": "rounds", "n_rounds": len(per), "settings": dict(settings), "total_wall_s": total_wall_s,
            "split_rad_s": float(settings["closed_loop"]["split_rad_s"]), "rounds": per}


def _within_reach(correction: Mapping, rows: Optional[Sequence[Mapping]], split_rad_s: float) -> Optional[dict]:
    """The round's targets below the rig's recorded reach (``correction.json``'s ``below_rig_floor``,
    :func:`learned.orchestration.correction.below_rig_floor`) and the closed loop over the others; None
    when no target is below it or there is no closed loop."""
    from learned.deploy.closed_loop import summarize
    from learned.orchestration.correction import target_key

    low = {target_key(t["target_omega_rad_s"], t["target_t_launch_s"])
           for t in correction.get("targets") or [] if t.get("below_rig_floor")}
    if not low or not rows:
        return None
    inside = [r for r in rows if target_key(r["target_omega_rad_s"], r["target_t_launch_s"]) not in low]
    info = correction.get("below_rig_floor") or {}
    return {"n_targets": len(rows) - len(inside), "rig_floor_rad_s": info.get("rig_floor_rad_s"),
            "spread_rad_s": info.get("spread_rad_s"),
            "closed_loop_within_reach": summarize(inside, split_rad_s) if inside else None}


def round_figure(rep: Mapping[str, Any]):
    """|d omega| and |d t| of every target, per round and table (a matplotlib Figure)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for off, (name, mk) in zip((-0.12, 0.12), (("hybrid", "o"), ("physics", "s"))):
        for r in rep["rounds"]:
            rows = (r.get("errors") or {}).get(name) or []
            k = r["round"] + off
            w = [abs(x["domega_rad_s"]) for x in rows]
            t = [1e3 * abs(x["dt_s"]) for x in rows if x["dt_s"] is not None and math.isfinite(x["dt_s"])]
            axes[0].plot([k] * len(w), w, mk, mfc="none", alpha=0.5, color="C0" if name == "hybrid" else "C1",
                         label=name if r["round"] == 1 else None)
            axes[1].plot([k] * len(t), t, mk, mfc="none", alpha=0.5, color="C0" if name == "hybrid" else "C1",
                         label=name if r["round"] == 1 else None)
            if w:
                axes[0].plot([k - 0.08, k + 0.08], [np.median(w)] * 2, "k-", lw=2)
            if t:
                axes[1].plot([k - 0.08, k + 0.08], [np.median(t)] * 2, "k-", lw=2)
    for r in rep["rounds"]:
        rp = r.get("repeatability") or {}
        if rp.get("omega_sd_median_rad_s") is not None:
            axes[0].plot([r["round"] - 0.3, r["round"] + 0.3], [rp["omega_sd_median_rad_s"]] * 2, "g:", lw=1.5)
            axes[1].plot([r["round"] - 0.3, r["round"] + 0.3], [1e3 * rp["t_sd_median_s"]] * 2, "g:", lw=1.5)
    for ax, lab in ((axes[0], "|d omega| [rad/s]"), (axes[1], "|d t| [ms]")):
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_xlabel("round")
        ax.set_ylabel(lab + " on the rig")
        ax.set_xticks([r["round"] for r in rep["rounds"]])
        ax.legend()
    fig.suptitle("closed loop per round (bar: median; green dotted: the rig's repeatability)")
    fig.tight_layout()
    return fig


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if math.isfinite(v) else "—"
    return html.escape("—" if v is None else str(v))


def _html(rep: Mapping[str, Any], png: Optional[str]) -> str:
    rows = []
    for r in rep["rounds"]:
        rp = r.get("repeatability") or {}
        for name, s in (r.get("closed_loop") or {}).items():
            for part in ("all", "low", "high"):
                m = s.get(part) or {}
                ms = lambda v: None if v is None else 1e3 * float(v)  # noqa: E731
                c = ((r.get("correction") or {}).get(name) or {})
                rows.append([r["round"], name, part, m.get("n_targets"), m.get("n_fizzled"), m.get("median_abs_domega_rad_s"),
                             m.get("p95_abs_domega_rad_s"), ms(m.get("median_abs_dt_s")), ms(m.get("p95_abs_dt_s")),
                             rp.get("omega_sd_median_rad_s"), ms(rp.get("t_sd_median_s")),
                             c.get("moved_omega_median_rad_s") if part == "all" else None,
                             ms(c.get("moved_t_median_s")) if part == "all" else None,
                             (r.get("worse_than_previous") or {}).get(name) if part == "all" else None])
            b = (r.get("below_rig_floor") or {}).get(name) or {}
            m = (b.get("closed_loop_within_reach") or {}).get("all") or {}
            if m:
                rows.append([r["round"], name, f"within reach (without {b['n_targets']} below the rig's floor "
                             f"{_cell(b.get('rig_floor_rad_s'))} rad/s)", m.get("n_targets"), m.get("n_fizzled"),
                             m.get("median_abs_domega_rad_s"), m.get("p95_abs_domega_rad_s"),
                             ms(m.get("median_abs_dt_s")), ms(m.get("p95_abs_dt_s")), None, None, None, None, None])
    head = ["round", "table", "targets", "n", "fizzled", "median |dω| [rad/s]", "p95 |dω|", "median |dt| [ms]", "p95 |dt|",
            "rig sd ω [rad/s]", "rig sd t [ms]", "moved ω (median)", "moved t [ms] (median)", "worse than before"]
    table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
             + "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows) + "</table>")
    links = "".join(f"<li><a href='{html.escape(Path(r['run_dir']).name)}/report.html'>round {r['round']}</a>: "
                    f"{html.escape(' + '.join(r.get('datasets') or []))}"
                    + (f"<br><i>model:</i> {html.escape(r['model_adequacy'])}" if r.get("model_adequacy") else "")
                    + "</li>" for r in rep["rounds"])
    img = f"<img alt='rounds' src='data:image/png;base64,{png}'>" if png else "<p><i>figure not available</i></p>"
    return ("<!doctype html><html><head><meta charset='utf-8'><title>" + TITLE + "</title><style>body{font-family:"
            "sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
            "padding:2px 6px;font-size:13px}img{max-width:100%}</style></head><body>"
            f"<h1>Recording loop: {rep['n_rounds']} rounds</h1><p>total {rep['total_wall_s']:.0f} s. Each round's "
            "table is replayed on the rig's base truth (closed loop) and recorded on the rig for the next round; "
            f"split at {rep['split_rad_s']:g} rad/s. A target more than the rig's repeatability below its slowest "
            "reliable recorded launch (its floor) is aimed at the floor: its miss is the rig's reach, not the "
            "model's; the rows 'within reach' leave those out (all rows count them).</p>"
            "<h2>Closed loop per round</h2>" + table
            + "<h2>Errors per round</h2>" + img + f"<h2>Rounds</h2><ol>{links}</ol></body></html>\n")


def write_round_report(out: Path, rounds: Sequence[Mapping[str, Any]], *, settings: Mapping, total_wall_s: float) -> dict:
    """Write ``out/report.json`` and ``out/report.html`` (atomically); returns the report."""
    rep = build_round_report(Path(out), rounds, settings=settings, total_wall_s=total_wall_s)
    png = None
    try:
        buf = io.BytesIO()
        round_figure(rep).savefig(buf, format="png", dpi=80)
        png = base64.b64encode(buf.getvalue()).decode("ascii")
    except Exception as exc:  # a figure must never sink the report; say why instead
        rep["figure_error"] = f"{type(exc).__name__}: {exc}"
    text = json.dumps(json_ready(rep), indent=1, allow_nan=False) + "\n"
    page = _html(rep, png)
    with AtomicOutputs() as ao:
        ao.stage(Path(out) / "report.json", lambda p: p.write_text(text), "report.json")
        ao.stage(Path(out) / "report.html", lambda p: p.write_text(page), "report.html")
    return rep
