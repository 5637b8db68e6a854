"""``RUN_DIR/report.json`` and a self-contained ``RUN_DIR/report.html`` of a pipeline run.

The HTML embeds its figures as base64 PNG: dataset summary, fitted parameters with 95 %
intervals, model-error regimes, training curves (the CSV logs of ``residual/`` and ``inverse*/``),
the reachable set with the export grid, the table's coverage and the closed-loop results. Every
figure is drawn from the stage folders' files; a missing piece (a skipped stage) becomes a note.

When a run starts, :func:`retire_report` renames the previous run's top-level report (only files
this module wrote) to ``report.stale.json`` / ``report.stale.html``: a run whose stage fails then
leaves no report that looks current.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from sysid._cli import AtomicOutputs, json_ready

from learned.orchestration.adequacy import model_adequacy

__all__ = ["write_report", "build_report", "retire_report", "verdict", "REPORT_TITLE", "FIRMWARE_TABLE"]

#: The table the firmware stage builds into the board (its ``profiles.h``); the other is for comparison.
FIRMWARE_TABLE = "export"

#: The title every report.html of the pipeline carries (how :func:`retire_report` knows its own files).
REPORT_TITLE = "catapult pipeline report"
STALE_SUFFIX = ".stale"


def _read_json(p: Path) -> Optional[dict]:
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_dataset(summary: dict) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.2))
    prof = summary.get("profiles", [])
    ids = [p["profile_id"] for p in prof]
    w = [p["omega_launch_mean_rad_s"] if p["omega_launch_mean_rad_s"] is not None else 0.0 for p in prof]
    ax.bar(ids, w, color=["C0" if p["n_launched"] else "C3" for p in prof])
    ax.axhline(80.0, color="k", ls=":", lw=0.8)
    ax.set_ylabel("mean launch rate [rad/s]")
    ax.set_title(f"dataset: {summary.get('n_trials')} trials, {summary.get('n_profiles')} profiles "
                 f"(red: none launched)")
    ax.tick_params(axis="x", rotation=90)
    fig.tight_layout()
    return _png(fig)


def _fig_params(fit: dict) -> str:
    plt = _plt()
    est = fit.get("estimates") or {}
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.6 * max(1, len(est))))
    for i, (name, v) in enumerate(est.items()):
        val = v.get("value")
        lo, hi = (v.get("ci95") or [None, None])[:2] if isinstance(v.get("ci95"), (list, tuple)) else (None, None)
        start = v.get("start")
        if val is None:
            continue
        ref = start if start else val
        ax.plot([val / ref], [i], "o", color="C0")
        if lo is not None and hi is not None:
            ax.plot([lo / ref, hi / ref], [i, i], "-", color="C0")
    ax.set_yticks(range(len(est)))
    ax.set_yticklabels(list(est))
    ax.axvline(1.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("estimate / start value (95 % interval)")
    fig.tight_layout()
    return _png(fig)


def _fig_regimes(ev: dict) -> Optional[str]:
    rows = ev.get("profiles") if isinstance(ev, dict) else None
    if not rows:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, (metric, lab) in enumerate((("max_angle_error_rad", "angle error [rad]"),
                                       ("max_omega_error_rad_s", "rate error [rad/s]"))):
        for model, mk in (("physics", "o"), ("hybrid", "s")):
            xs, ys = [], []
            for r in rows:
                m = r.get(model) or {}
                x = r.get("omega_launch_rad_s", r.get("launch_omega_rad_s"))
                if isinstance(m, dict) and m.get(metric) is not None and x is not None:
                    xs.append(x)
                    ys.append(m[metric])
            axes[k].semilogy(xs, ys, mk, mfc="none", label=model)
        axes[k].axvline(80.0, color="k", ls=":", lw=0.8)
        axes[k].set_xlabel("recorded launch rate [rad/s]")
        axes[k].set_ylabel(lab)
        axes[k].legend()
    fig.tight_layout()
    return _png(fig)


def _fig_curves(run_dir: Path, stages: Sequence[str]) -> Optional[str]:
    import pandas as pd

    found = []
    for st in stages:
        for p in sorted((run_dir / st).rglob("metrics.csv")):
            try:
                found.append((st, pd.read_csv(p)))
            except (OSError, ValueError):
                pass
    if not found:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(found), figsize=(4.5 * len(found), 3.4), squeeze=False)
    for ax, (st, df) in zip(axes[0], found):
        for col in df.columns:
            if "loss" in col and "step" not in col:
                d = df[["epoch", col]].dropna() if "epoch" in df else df[[col]].dropna()
                if len(d):
                    ax.plot(d["epoch"] if "epoch" in d else range(len(d)), d[col], ".-", label=col)
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(st)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def _fig_reachable(run_dir: Path, tables: Mapping[str, dict]) -> Optional[str]:
    import pandas as pd

    p = run_dir / "reachable" / "reachable.csv"
    grid = _read_json(run_dir / "reachable" / "grid.json")
    if not p.is_file():
        return None
    df = pd.read_csv(p)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.fill_between(1e3 * df["t_s"], df["omega_min_rad_s"], df["omega_max_rad_s"], color="C0", alpha=0.2,
                    label="reachable (fitted model)")
    if grid:
        tg = grid.get("targets", [])
        ax.plot([1e3 * t["t_launch_s"] for t in tg], [t["omega_rad_s"] for t in tg], "k+", ms=4, label="grid")
    for (name, table), mk in zip(tables.items(), ("o", "s")):
        pr = table.get("profiles", [])
        ax.plot([1e3 * r["target_t_launch_s"] for r in pr], [r["target_omega_rad_s"] for r in pr], mk, mfc="none",
                label=f"table: {name} ({len(pr)})")
        lo = table.get("left_out", [])
        pts = [(x.get("target_t_launch_s"), x.get("target_omega_rad_s")) for x in lo if isinstance(x, dict)]
        pts = [(a, b) for a, b in pts if a is not None and b is not None]
        if pts:
            ax.plot([1e3 * a for a, _ in pts], [b for _, b in pts], "x", color="C3", label=f"left out: {name}")
    ax.set_xlabel("launch time [ms]")
    ax.set_ylabel("launch rate [rad/s]")
    ax.legend(fontsize=7)
    ax.set_title("reachable set and the table's coverage")
    fig.tight_layout()
    return _png(fig)


def _fig_closed_loop(cl: dict) -> Optional[str]:
    per = cl.get("targets") if isinstance(cl, dict) else None
    if not per:
        return None
    from learned.deploy.closed_loop import closed_loop_figure

    return _png(closed_loop_figure(per))


def build_report(run_dir: Path, results: Sequence[Any], *, settings: Mapping, dataset: Path | Sequence[Path],
                 config: Path, total_wall_s: float) -> dict:
    """``report.json``'s content from the stage folders (``dataset``: one folder, or a list of them)."""
    run_dir = Path(run_dir)
    names = str(dataset) if isinstance(dataset, (str, Path)) else [str(d) for d in dataset]
    rep: dict[str, Any] = {"dataset": names, "config": str(config), "settings": dict(settings),
                           "total_wall_s": total_wall_s,
                           "stages": [{"name": r.name, "status": r.status, "wall_time_s": r.wall_time_s,
                                       "cpu_time_s": (r.record or {}).get("cpu_time_s"),
                                       "input_hash": r.record.get("input_hash"), "summary": r.record.get("summary")}
                                      for r in results]}
    rep["data"] = _read_json(run_dir / "data" / "summary.json")
    if rep["data"]:
        rep["data"] = {k: v for k, v in rep["data"].items() if k != "trials"}
    # what came from where: per folder, its trials and its provenance (sysid.data.sources)
    rep["sources"] = list((rep["data"] or {}).get("sources") or [])
    recorded = _read_json(run_dir / "recorded" / "recorded.json") or {}
    if recorded.get("sources") and len(recorded["sources"]) > len(rep["sources"]):
        rep["sources"] = recorded["sources"]        # a round that kept its models lists the recordings here
    rep["repeatability"] = recorded.get("repeatability")
    rep["correction"] = {n: {k: v for k, v in c.items() if k not in ("targets", "table")}
                         for n, st in (("hybrid", "export"), ("physics", "export_physics"))
                         for c in [_read_json(run_dir / st / "correction.json")] if c} or None
    fit = _read_json(run_dir / "fit" / "report.json") or {}
    rep["fit"] = {k: fit.get(k) for k in ("converged", "cost", "estimates", "regime")} if fit else None
    ev = _read_json(run_dir / "residual" / "evaluate" / "report.json") or {}
    rep["residual"] = {"result": _read_json(run_dir / "residual" / "result.json"), "regimes": ev.get("regimes")}
    rep["inverse"] = {st: _read_json(run_dir / st / "result.json") for st in ("inverse", "inverse_physics")}
    rep["reachable"] = _read_json(run_dir / "reachable" / "summary.json")
    if rep["reachable"]:
        rep["reachable"] = {k: v for k, v in rep["reachable"].items() if k != "boundary"}
    tables = {}
    for name, st in (("hybrid", "export"), ("physics", "export_physics")):
        t = _read_json(run_dir / st / "profiles.json")
        if t:
            tables[name] = t
    rep["export"] = {n: {"n_profiles": len(t.get("profiles", [])), "n_left_out": len(t.get("left_out", [])),
                         "model_hash": t.get("model_hash")} for n, t in tables.items()}
    fw = next((r.record.get("summary") for r in results if r.name == "firmware"), None)
    rep["firmware"] = fw
    cl = _read_json(run_dir / "closed_loop" / "closed_loop.json") or {}
    rep["closed_loop"] = cl.get("closed_loop") if cl else None
    if cl.get("skipped"):
        rep["closed_loop_note"] = cl.get("note")
    rep["export_report"] = _read_text(run_dir / FIRMWARE_TABLE / "report.txt")
    rep["firmware_table"] = f"{FIRMWARE_TABLE}/profiles.h (the hybrid model's table)"
    tol = (tables.get("hybrid") or {}).get("tolerances")
    rep["run_dir"] = str(run_dir)
    rep["verdict"] = verdict(rep, tol)
    rep["model_adequacy"] = model_adequacy(fit, (rep["correction"] or {}).get("hybrid"), rep["repeatability"])
    rep["_figures_src"] = {"data": rep["data"], "fit": fit, "ev": ev, "tables": tables, "cl": cl}
    return rep


def _read_text(p: Path) -> Optional[str]:
    try:
        return p.read_text(encoding="utf-8") if p.is_file() else None
    except OSError:
        return None


def verdict(rep: Mapping[str, Any], tolerances: Optional[Mapping[str, Any]] = None) -> dict:
    """Is the table good to send to the board? ``{"ok": bool, "summary": str, "checks": [...]}``.

    Each check is ``{"name", "ok" (True, False, or None when it could not be made), "detail"}``:

    * **fit converged**: the physics fit's optimiser reached a minimum (``converged``);
    * **table exported**: the firmware's table holds at least one profile;
    * **firmware built**: the sketch was built with that table (None when the toolchain is missing);
    * **closed loop within tolerance**: on the dataset's virtual rig (when it has one) the firmware
      table's median |d omega| and |d t| are within the export's tolerances (default 1.5 rad/s, 3 ms).

    ``ok`` is True when no check failed (a check that could not be made does not fail the table,
    but the summary says so). A fit that did not converge fails the table unless the closed loop
    verified it; then it is a warning.
    """
    tol_w, tol_t = 1.5, 3e-3
    if tolerances:
        tol_w = float(tolerances.get("omega_rad_s", tolerances.get("omega", tol_w)))
        tol_t = float(tolerances.get("t_s", tolerances.get("t", tol_t)))
    checks = []
    fit = rep.get("fit") or {}
    conv = fit.get("converged") if fit else None
    checks.append({"name": "fit converged", "ok": None if conv is None else bool(conv),
                   "detail": "no fit" if conv is None else ("the optimiser converged" if conv else
                             "the optimiser did NOT converge: the fitted physics may not explain the recordings "
                             "(see the fit's report.json)")})
    ex = (rep.get("export") or {}).get("hybrid")
    n = ex.get("n_profiles") if ex else None
    checks.append({"name": "table exported", "ok": None if n is None else n > 0,
                   "detail": "no table" if n is None else f"{n} profiles, {ex.get('n_left_out')} targets left out"})
    fw = rep.get("firmware") or {}
    built = fw.get("built") if fw else None
    checks.append({"name": "firmware built", "ok": True if built else None,
                   "detail": (f"{fw.get('hex') or fw.get('elf') or 'built'}: {fw.get('flash_bytes')} B flash, "
                              f"{fw.get('ram_bytes')} B RAM") if built else (fw.get("note") or "not built")})
    cl = (rep.get("closed_loop") or {}).get("hybrid") if rep.get("closed_loop") else None
    allm = (cl or {}).get("all") or {}
    if allm.get("median_abs_domega_rad_s") is not None:
        w, t = float(allm["median_abs_domega_rad_s"]), float(allm["median_abs_dt_s"])
        ok = w <= tol_w and t <= tol_t
        checks.append({"name": "closed loop within tolerance", "ok": ok,
                       "detail": f"median |dω| {w:.2f} rad/s (tolerance {tol_w:g}), median |dt| {t * 1e3:.2f} ms "
                                 f"(tolerance {tol_t * 1e3:g} ms); p95 {float(allm.get('p95_abs_domega_rad_s', math.nan)):.2f} "
                                 f"rad/s, {float(allm.get('p95_abs_dt_s', math.nan)) * 1e3:.1f} ms"})
    else:
        checks.append({"name": "closed loop within tolerance", "ok": None,
                       "detail": "not verified: no rig truth (real recordings). Record the table (the next commands "
                                 "below) and run the pipeline again with the recordings"
                                 + (f" ({rep['closed_loop_note']})" if rep.get("closed_loop_note") else "")})
    # a table verified on the rig is good to send even when the physics fit did not converge: the
    # fit's failure is then a warning (the residual network corrects the physics it left)
    verified = checks[-1]["ok"] is True
    warnings_ = []
    if verified and checks[0]["ok"] is False:
        checks[0]["ok"] = None
        checks[0]["detail"] += "; the closed loop below verifies the table anyway"
        warnings_.append("the physics fit did not converge")
    failed = [c["name"] for c in checks if c["ok"] is False]
    unknown = [c["name"] for c in checks if c["ok"] is None and not (c["name"] == "fit converged" and warnings_)]
    ok = not failed
    summary = ("GOOD TO SEND: " if ok else "NOT READY: ") + (
        f"{', '.join(failed)} failed" if failed else "every check passed") + (
        f"; not checked: {', '.join(unknown)}" if unknown else "") + (
        f"; warning: {', '.join(warnings_)}" if warnings_ else "")
    run = rep.get("run_dir") or "RUN_DIR"
    nxt = [f"make -C {run}/firmware/firmware flash PROFILES={run}/firmware/profiles.h PORT=/dev/ttyACM0",
           f"python -m learned.play --port /dev/ttyACM0 --table {run}/{FIRMWARE_TABLE} --list",
           f"python -m learned.play --port /dev/ttyACM0 --table {run}/{FIRMWARE_TABLE} --profile 0   "
           "(film each profile, then import the films: python -m sysid.import_tracks)"]
    return {"ok": ok, "summary": summary, "checks": checks, "tolerances": {"omega_rad_s": tol_w, "t_s": tol_t},
            "next_commands": nxt}


def _table(rows: Sequence[Sequence[Any]], head: Sequence[str]) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}" if math.isfinite(v) else "—"
        return html.escape("—" if v is None else str(v))
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows]
    return "\n".join(out) + "</table>"


def _html(rep: dict, figs: Mapping[str, Optional[str]]) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>" + REPORT_TITLE + "</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}img{max-width:100%}</style></head><body>",
             f"<h1>Pipeline report</h1><p>dataset <code>{html.escape(_names(rep['dataset']))}</code>, config "
             f"<code>{html.escape(rep['config'])}</code>, total {rep['total_wall_s']:.1f} s</p>",
             _verdict_html(rep.get("verdict")),
             *([f"<h2>Model adequacy</h2><p>{html.escape(rep['model_adequacy']['summary'])}</p>"]
               if rep.get("model_adequacy") else []),
             "<h2>Stages</h2>",
             _table([(s["name"], s["status"], s["wall_time_s"], s.get("cpu_time_s"), (s["input_hash"] or "")[:12])
                     for s in rep["stages"]],
                    ["stage", "status", "wall time [s]", "CPU time of this process [s]", "input hash"])]

    def fig(key, title):
        parts.append(f"<h2>{html.escape(title)}</h2>")
        if figs.get(key):
            parts.append(f"<img alt='{key}' src='data:image/png;base64,{figs[key]}'>")
        else:
            parts.append("<p><i>not available (stage skipped or produced no data)</i></p>")

    fig("dataset", "Dataset")
    if rep.get("sources"):
        parts.append("<p>What came from where (trial ids are <code>FOLDER/ID</code> when there are several):</p>")
        parts.append(_table([(s.get("name") or "-", s.get("root"), "synthetic" if s.get("synthetic") else "real",
                              s.get("n_trials"), s.get("n_profiles"), s.get("n_rejected"), s.get("n_synchronised"),
                              "yes" if s.get("plan") else "no", s.get("readme")) for s in rep["sources"]],
                            ["folder", "path", "provenance", "trials", "profiles", "rejected", "synchronised trigger",
                             "records a table", "README"]))
    fit = rep.get("fit") or {}
    fig("params", "Fitted parameters (95 % intervals)")
    if fit:
        conv = fit.get("converged")
        parts.append(f"<p>fit: <b>{'converged' if conv else 'NOT converged'}</b>, cost {fit.get('cost')}</p>")
    if fit.get("estimates"):
        parts.append(_table([_estimate_row(n, v) for n, v in fit["estimates"].items()],
                            ["parameter", "estimate", "95 % lo", "95 % hi", "bounds", "note"]))
    if fit.get("regime"):
        parts.append(f"<p>regime: {html.escape(str((fit['regime'] or {}).get('summary', '')))}</p>")
    fig("regimes", "Model error by regime (residual evaluation)")
    fig("curves", "Training curves")
    fig("reachable", "Reachable set and table coverage")
    fig("closed_loop", "Closed loop on the virtual rig")
    cl = rep.get("closed_loop")
    if cl:
        rows = []
        for name, s in cl.items():
            for part in ("all", "low", "high"):
                m = s.get(part) or {}
                ms = lambda v: None if v is None else 1e3 * float(v)  # noqa: E731
                rows.append((name + (" (the firmware's table)" if name == "hybrid" else ""), part, m.get("n_targets"),
                             m.get("n_fizzled"), m.get("median_abs_domega_rad_s"), m.get("p95_abs_domega_rad_s"),
                             ms(m.get("median_abs_dt_s")), ms(m.get("p95_abs_dt_s"))))
        parts.append(_table(rows, ["table", "targets", "n", "fizzled (stuck mid-stroke)", "median |dω| [rad/s]",
                                   "p95 |dω| [rad/s]", "median |dt| [ms]", "p95 |dt| [ms]"]))
    elif rep.get("closed_loop_note"):
        parts.append(f"<p>{html.escape(rep['closed_loop_note'])}</p>")
    if rep.get("correction"):
        rp = rep.get("repeatability") or {}
        ms = lambda v: None if v is None else 1e3 * float(v)  # noqa: E731
        parts.append("<h2>Corrected from the recordings</h2><p>Each target re-aimed at model + learning gain "
                     "&times; (target - recorded) of its recorded profile (<code>export/correction.json</code>: "
                     "per target, and the gains); the rig's "
                     f"repeatability (median per-profile sd): {_fmt(rp.get('omega_sd_median_rad_s'))} rad/s, "
                     f"{_fmt(ms(rp.get('t_sd_median_s')))} ms.</p>")
        parts.append(_table([(n, c.get("n_recorded"), c.get("moved_omega_median_rad_s"), c.get("moved_omega_max_rad_s"),
                              ms(c.get("moved_t_median_s")), ms(c.get("moved_t_max_s"))) for n, c in rep["correction"].items()],
                            ["table", "recorded targets", "moved ω median [rad/s]", "max", "moved t median [ms]", "max"]))
    parts.append("<h2>The exported table</h2>")
    src = ((rep.get("settings") or {}).get("export") or {}).get("source")
    parts.append(f"<p>The firmware holds <code>{html.escape(rep.get('firmware_table') or FIRMWARE_TABLE)}</code>"
                 + (f" (knots from: {html.escape(str(src))})" if src else "")
                 + ("; <code>export_physics/</code> is the physics-only table, for comparison" if
                    (rep.get("export") or {}).get("physics") else "") + ".</p>")
    if rep.get("export_report"):
        parts.append("<pre>" + html.escape(rep["export_report"]) + "</pre>")
    fw = rep.get("firmware") or {}
    parts.append("<h2>Firmware</h2>")
    parts.append(_table([(k, v if not isinstance(v, (dict, list)) else json.dumps(json_ready(v))) for k, v in fw.items()],
                        ["item", "value"]) if fw else "<p><i>no firmware stage</i></p>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def _fmt(v) -> str:
    return "—" if v is None else f"{float(v):.3g}"


def _names(dataset) -> str:
    return dataset if isinstance(dataset, str) else " + ".join(map(str, dataset))


def _verdict_html(v: Optional[Mapping[str, Any]]) -> str:
    if not v:
        return ""
    colour = "#1a7f37" if v["ok"] else "#b42318"
    rows = [(c["name"], {True: "pass", False: "FAIL", None: "not checked"}[c["ok"]], c["detail"]) for c in v["checks"]]
    nxt = "".join(f"<li><code>{html.escape(c)}</code></li>" for c in v.get("next_commands", []))
    return (f"<h2>Verdict</h2><p style='font-size:18px;color:{colour}'><b>{html.escape(v['summary'])}</b></p>"
            + _table(rows, ["check", "result", "detail"]) + (f"<p>Next:</p><ol>{nxt}</ol>" if nxt else ""))


def _estimate_row(name: str, v: Mapping[str, Any]) -> tuple:
    """A fitted parameter's row: its 95 % interval clipped to the fit's bounds (and said so)."""
    lo, hi = (list(v.get("ci95") or [None, None]) + [None, None])[:2]
    b = v.get("bounds") or [None, None]
    note = []
    if lo is not None and b[0] is not None and lo < b[0]:
        lo, _ = b[0], note.append("interval clipped at the lower bound")
    if hi is not None and b[1] is not None and hi > b[1]:
        hi, _ = b[1], note.append("interval clipped at the upper bound")
    val = v.get("value")
    if val is not None and b[0] is not None and b[1] is not None and (
            abs(val - b[0]) <= 1e-6 * abs(b[0]) or abs(val - b[1]) <= 1e-6 * abs(b[1])):
        note.append("estimate at a bound: not identified")
    bounds = f"{b[0]:.4g} .. {b[1]:.4g}" if b[0] is not None and b[1] is not None else None
    return (name, val, lo, hi, bounds, "; ".join(note) or None)


def _ours(path: Path) -> bool:
    """Whether ``path`` is a top-level report this module wrote (a ``report.json`` with its keys, or
    a ``report.html`` with its title); anything else is not the pipeline's to move."""
    from sysid._io import read_text

    try:
        text = read_text(path, "report", max_bytes=256 * 2**20)
    except ValueError:
        return False
    if path.suffix == ".json":
        try:
            doc = json.loads(text)
        except ValueError:
            return False
        return isinstance(doc, dict) and {"dataset", "config", "settings", "stages"} <= doc.keys()
    return f"<title>{REPORT_TITLE}</title>" in text


def retire_report(run_dir) -> list[Path]:
    """Move an earlier run's ``report.json`` / ``report.html`` out of the way (``report.stale.*``).

    Called when a run starts: should a stage then fail, no report of an earlier run stays in place
    looking current (a successful run writes new ones). Only files this module wrote are moved
    (:func:`_ours`); returns the new paths.
    """
    run_dir = Path(run_dir)
    moved = []
    for name in ("report.json", "report.html"):
        p = run_dir / name
        if p.is_file() and not p.is_symlink() and _ours(p):
            q = p.with_name(p.stem + STALE_SUFFIX + p.suffix)
            os.replace(p, q)
            moved.append(q)
    return moved


def write_report(run_dir, results, *, settings, dataset, config, total_wall_s) -> None:
    """Write ``report.json`` and ``report.html`` into ``run_dir`` (atomically)."""
    run_dir = Path(run_dir)
    rep = build_report(run_dir, results, settings=settings, dataset=dataset, config=config, total_wall_s=total_wall_s)
    src = rep.pop("_figures_src")
    figs: dict[str, Optional[str]] = {}

    def safe(key, fn, *a):
        try:
            figs[key] = fn(*a)
        except Exception as exc:  # a figure must never sink the report; say why instead
            figs[key] = None
            rep.setdefault("figure_errors", {})[key] = f"{type(exc).__name__}: {exc}"
    if src["data"]:
        safe("dataset", _fig_dataset, src["data"])
    if src["fit"]:
        safe("params", _fig_params, src["fit"])
    safe("regimes", _fig_regimes, src["ev"])
    safe("curves", _fig_curves, run_dir, ["residual", "inverse", "inverse_physics"])
    safe("reachable", _fig_reachable, run_dir, src["tables"])
    safe("closed_loop", _fig_closed_loop, src["cl"])
    text = json.dumps(json_ready(rep), indent=1, allow_nan=False) + "\n"
    page = _html(rep, figs)
    with AtomicOutputs() as ao:
        ao.stage(run_dir / "report.json", lambda p: p.write_text(text), "report.json")
        ao.stage(run_dir / "report.html", lambda p: p.write_text(page), "report.html")
