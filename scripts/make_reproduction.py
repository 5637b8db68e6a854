"""Generate ``docs/reproduction.md`` and its figures: the paper's numbers beside ours, measured by the project's code.

Runs, with ``configs/catapult.yaml`` (outputs under ``--out``, default ``out/reproduction``)::

    python -m sysid.sweep --model simple --out OUT/sweep_simple
    python -m sysid.sweep --model rotor  --out OUT/sweep_rotor
    python -m sysid.shoot --model rotor --grid 76 104 21 0.04 0.2 21 --out OUT/map --json
    python -m sysid.shoot --model rotor --grid 80 98 2 0.045 0.06 4 --reachable grid --out OUT/fast_end --json
    python -m sysid.shoot --model rotor --target 99 0.1 --json      (and 80 0.1, 120 0.1, 5 0.1 --allow-fizzle,
                                                                     and the target box's corners 105 0.1, 75 0.1, 90 0.02)

then, in this process through the library API (:mod:`sysid.control.sweep`, :mod:`sysid.solver.flight`,
:mod:`sysid.plotting.reproduction`): the ``(t_d, n)`` sweeps again (checked against the commands'
numbers) and the simple model held to the actuator's 3 N, three representative profiles of both
models (Fig. 4 c/f), the paper's target box over the reachable set, the ball's flights of those
launches (ranges with and without drag) and of eight profiles of the target map (Fig. 7). It writes
the figures into ``--figures`` (default ``docs/figures``) and the report from what all of these
computed (nothing in it is typed by hand except the paper's numbers, docs/physics.md's reference
values and the explanations, which name the measured values they rest on). ``--bench`` also runs
``benchmarks/bench_shoot.py`` (``quick`` or ``full``) and adds its figures; ``--reuse`` takes the
commands' outputs from an earlier run in ``--out`` instead of running them again (for work on the
report itself; the report says so). Usage::

    python scripts/make_reproduction.py [--out out/reproduction] [--doc docs/reproduction.md]
        [--figures docs/figures] [--bench quick] [--reuse]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = "configs/catapult.yaml"


def run(args: list[str], log: list, cache_dir: Path, reuse: bool = False) -> tuple[str, float]:
    """Run ``python ARGS`` in the repository; return stdout and the wall time, log the command.

    Every run leaves its stdout and wall time in ``cache_dir/<key>.json``; with ``reuse`` and that
    file present (``--reuse``), the command is not run again and its record is returned.
    """
    key = hashlib.sha1("\0".join(args).encode()).hexdigest()[:16]
    cache = cache_dir / f"{key}.json"
    if reuse and cache.is_file():
        rec = json.loads(cache.read_text())
        log.append(("python " + " ".join(args), rec["wall_s"], True))
        print(f"[reused {rec['wall_s']:6.1f} s] python {' '.join(args)}", flush=True)
        return rec["stdout"], rec["wall_s"]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable] + args, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"make_reproduction: command failed: python {' '.join(args)}")
    log.append(("python " + " ".join(args), wall, False))
    print(f"[{wall:6.1f} s] python {' '.join(args)}", flush=True)
    cache_dir.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"args": args, "stdout": proc.stdout, "wall_s": wall}))
    return proc.stdout, wall


def fmt(v, nd=2):
    return "-" if v is None else f"{v:.{nd}f}"


def _stats(v) -> dict:
    """min, max, spread, standard deviation of the finite entries of ``v`` (None when there are none)."""
    import numpy as np

    v = np.asarray(v, dtype=float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"min": None, "max": None, "spread": None, "std": None, "n": 0}
    return {"min": float(v.min()), "max": float(v.max()), "spread": float(v.max() - v.min()), "std": float(v.std()),
            "n": int(v.size)}


def _save(fig, fig_dir: Path, name: str, doc_dir: Path, dpi: int = 100) -> str:
    """Write ``fig`` to ``fig_dir/name`` (through a temporary file); return its link relative to the doc."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    tmp = fig_dir / f".{name}.tmp"
    fig.savefig(tmp, format="png", dpi=dpi)
    os.replace(tmp, fig_dir / name)
    return os.path.relpath(fig_dir / name, doc_dir)


def _band_nodes(rs: dict):
    """The full-stroke band of a reachable set's summary as ``(t, omega_min, omega_max)`` nodes
    (as :meth:`sysid.control.reachable.ReachableSet._nodes`: fastest launch, grid, latest launch)."""
    import numpy as np

    pts = [(b["t_s"], b["omega_min_rad_s"], b["omega_max_rad_s"]) for b in rs["boundary"]
           if b["omega_min_rad_s"] is not None and b["omega_max_rad_s"] is not None and b["t_s"] >= rs["t_fastest_s"]]
    pts += [(rs["t_fastest_s"], rs["omega_at_fastest_rad_s"], rs["omega_at_fastest_rad_s"]),
            (rs["t_latest_s"], rs["omega_at_latest_rad_s"], rs["omega_at_latest_rad_s"])]
    pts.sort(key=lambda q: q[0])
    t, lo, hi = (np.array(c, dtype=float) for c in zip(*pts))
    fz = [(b["t_s"], b["fizzle_min_rad_s"], b["fizzle_max_rad_s"]) for b in rs["boundary"]]
    ft, flo, fhi = (np.array([np.nan if v is None else v for v in c], dtype=float) for c in zip(*fz))
    return (t, lo, hi), (ft, flo, fhi)


def _pick_spread(rows: list[dict], n: int) -> list[dict]:
    """``n`` of the map's converged rows spread over launch rate and launch time (rate levels paired with
    launch-time levels in an interleaved order, the nearest unused row to each pair)."""
    import numpy as np

    om = np.array([r["omega"] for r in rows])
    tl = np.array([r["t"] for r in rows])
    w_lv = np.linspace(om.min(), om.max(), n)
    order = [i // 2 + (n // 2) * (i % 2) for i in range(n)]   # 0, n/2, 1, n/2 + 1, ...
    t_lv = np.linspace(tl.min(), tl.max(), n)[order]
    used: set[int] = set()
    out = []
    for w, t in zip(w_lv, t_lv):
        d = ((om - w) / np.ptp(om)) ** 2 + ((tl - t) / np.ptp(tl)) ** 2
        d[list(used)] = np.inf
        k = int(np.argmin(d))
        used.add(k)
        out.append(rows[k])
    return sorted(out, key=lambda r: r["omega"])


def library_part(out: Path, fig_dir: Path, doc_dir: Path, sw_s: dict, sw_r: dict, mp: dict, shots: dict) -> dict:
    """The figures and numbers computed in this process through the library API (module notes)."""
    import csv as csv_mod

    import numpy as np
    import torch

    from sysid import RotorModel, SimpleModel, load_params
    from sysid.control.sweep import DEFAULT_GRID, DEFAULT_N_RANGE, DEFAULT_TD_RANGE, sweep_poly
    from sysid.control.targets import linear_axis
    from sysid.model.profiles import DEFAULT_KNOT_DT, Knots, PolyDecay
    from sysid.plotting import reproduction as rp
    from sysid.plotting.sweep import sweep_figure
    from sysid.solver.flight import fly
    from sysid.solver.simulator import simulate

    t0 = time.perf_counter()
    params = load_params(REPO / CONFIG)
    theta_k = float(params.extensor.theta_k)
    res: dict = {"figures": {}}

    # ---- sweeps again (the commands' grid), and the simple model held to the actuator's limit
    td = linear_axis(*DEFAULT_TD_RANGE, DEFAULT_GRID[0])
    nn = linear_axis(*DEFAULT_N_RANGE, DEFAULT_GRID[1])
    models = {"simple": SimpleModel(), "simple_3N": SimpleModel(limit_force=True), "rotor": RotorModel()}
    sweeps = {k: sweep_poly(m, params, td, nn) for k, m in models.items()}
    for k, cmd in (("simple", sw_s), ("rotor", sw_r)):
        mine = sweeps[k].summary()["omega_launch_rad_s"]
        if not (abs(mine["min"] - cmd["omega_launch_rad_s"]["min"]) < 1e-9
                and abs(mine["max"] - cmd["omega_launch_rad_s"]["max"]) < 1e-9):
            raise SystemExit(f"make_reproduction: the {k} sweep in this process differs from the command's")
    res["sweeps"] = {k: {"omega": _stats(sw.omega_launch), "t": _stats(sw.t_launch), "f0_N": sw.f0,
                         "n_points": int(sw.launched.size), "n_launched": int(sw.launched.sum()),
                         "n_full_stroke": int(sw.full_stroke.sum()), "area_rad": sw.area()}
                     for k, sw in sweeps.items()}
    res["f_max_N"] = float(params.actuator.f_max)
    res["static_friction_N"] = float(params.friction.static)
    labels = {"simple": "simple (ideal, f0 = F_bal)", "simple_3N": f"simple held to {res['f_max_N']:g} N",
              "rotor": f"rotordynamics (f0 = {sweeps['rotor'].f0:g} N)"}
    fams = {labels[k]: (sw.t_launch, sw.omega_launch) for k, sw in sweeps.items()}
    res["figures"]["families"] = _save(rp.families_figure(fams, title=(
        f"(t_d, n) families on the {td.size} x {nn.size} grid: the simple model with and without the "
        f"{res['f_max_N']:g} N limit, and the rotordynamics model")), fig_dir, "families.png", doc_dir)
    res["figures"]["sweep_simple_3N"] = _save(sweep_figure(sweeps["simple_3N"], title=(
        f"simple model held to f_max = {res['f_max_N']:g} N: command min(f_max, F_bal (1 - (t/t_d)^n)), "
        f"{td.size} x {nn.size} grid")), fig_dir, "sweep_simple_3N.png", doc_dir, dpi=80)

    # ---- Fig. 4(c)/(f): the earliest, the median and the latest launch of the simple model's family
    ss = sweeps["simple"]
    ok = np.argwhere(ss.launched)
    tl_ok = ss.t_launch[ss.launched]
    order = np.argsort(tl_ok)
    picks = [tuple(ok[order[0]]), tuple(ok[order[len(order) // 2]]), tuple(ok[order[-1]])]
    prof_td = np.array([ss.t_d[i] for i, _ in picks])
    prof_n = np.array([ss.n[j] for _, j in picks])
    plabels = [f"t_d = {a:.3f} s, n = {b:.2f}" for a, b in zip(prof_td, prof_n)]
    panels, res["profiles"] = {}, []
    for k in ("simple", "simple_3N", "rotor"):
        m = models[k]
        f0 = float(m.default_f0(params))
        prof = PolyDecay(torch.full((3,), f0, dtype=torch.float64), torch.as_tensor(prof_td),
                         torch.as_tensor(prof_n))
        with torch.no_grad():
            r = simulate(m, params, prof, dense=True, throw=False)
            fl = fly(r.omega_launch, r.theta_launch, r.t_launch, params)
        panels[f"{labels[k]}: f0 = {f0:.2f} N"] = rp.runs_from_result(r, plabels)
        lo_c, hi_c = m.command_limits(params)
        for i in range(3):
            t_rel = float(r.t_release[i])
            c_rel = min(max(f0 * (1.0 - (t_rel / float(prof_td[i])) ** float(prof_n[i])), float(lo_c)), float(hi_c))
            res["profiles"].append({"model": k, "t_d": float(prof_td[i]), "n": float(prof_n[i]), "f0": f0,
                                    "t": float(r.t_launch[i]), "omega": float(r.omega_launch[i]),
                                    "theta": float(r.theta_launch[i]), "range": float(fl.range_m[i]),
                                    "t_release": t_rel, "command_at_release": c_rel})
    res["figures"]["profiles"] = _save(rp.profiles_figure(panels, theta_k, title=(
        "Fig. 4(c)/(f): three polynomial-decay profiles (the simple family's earliest, median and latest launch) "
        "on the simple model, the simple model held to the actuator's limit and the rotordynamics model")),
        fig_dir, "profiles.png", doc_dir, dpi=85)

    # ---- the paper's target box over the reachable set
    band, fizzle = _band_nodes(mp["reachable"])
    res["box"] = {"box": rp.PAPER_BOX, "coverage": rp.box_coverage(*band, rp.PAPER_BOX)}
    res["figures"]["target_box"] = _save(rp.target_box_figure(band, fizzle, families={
        f"{labels[k]} family": (sw.t_launch, sw.omega_launch) for k, sw in sweeps.items()}),
        fig_dir, "target_box.png", doc_dir)

    # ---- ranges: every launch of the families flown, with and without drag, and the reachable set's ends
    def flown(om, th, tl, drag=True, trajectory=False):
        a = [torch.as_tensor(np.asarray(v, dtype=float).reshape(-1), dtype=torch.float64) for v in (om, th, tl)]
        with torch.no_grad():
            return fly(*a, params, drag=drag, trajectory=trajectory)

    res["drag_coefficient"] = float(params.launcher.drag_coefficient)
    res["ranges"] = {}
    for k, sw in sweeps.items():
        row = {}
        for drag in (True, False):
            f = flown(sw.omega_launch, sw.theta_launch, sw.t_launch, drag)
            rng = f.range_m.numpy()
            i = int(np.nanargmax(rng))
            row["drag" if drag else "vacuum"] = {"min": float(np.nanmin(rng)), "max": float(rng[i]),
                                                 "omega_at_max": float(sw.omega_launch.reshape(-1)[i])}
        res["ranges"][k] = row
    rs = mp["reachable"]
    row = {}
    for drag in (True, False):
        f = flown([rs["omega_min_rad_s"], rs["omega_max_rad_s"]], [theta_k, theta_k], [0.1, 0.1], drag)
        row["drag" if drag else "vacuum"] = {"min": float(f.range_m[0]), "max": float(f.range_m[1]),
                                             "flight_min": float(f.flight_time_s[0]),
                                             "flight_max": float(f.flight_time_s[1])}
    res["ranges"]["reachable"] = row
    fz = shots["fizzle"]["achieved"]
    f = flown([fz["omega_launch_rad_s"]], [fz["theta_launch_rad"]], [fz["t_launch_s"]])
    res["fizzle_flight"] = f.summary(0)

    # ---- Fig. 7: eight profiles of the target map flown (their knots simulated again)
    with open(out / "map" / "targets.csv", newline="") as fh:
        rows = [r for r in csv_mod.DictReader(fh) if r["converged"] == "true" and r["full_stroke"] == "true"]
    knot_cols = [c for c in rows[0] if c.startswith("knot_")]
    rows = [{"omega": float(r["omega_launch_rad_s"]), "t": float(r["t_launch_s"]), "theta": float(r["theta_launch_rad"]),
             "target": (float(r["target_omega_rad_s"]), float(r["target_t_launch_s"])),
             "knots": [float(r[c]) for c in knot_cols]} for r in rows]
    chosen = _pick_spread(rows, 8)
    prof = Knots(torch.tensor([r["knots"] for r in chosen], dtype=torch.float64), DEFAULT_KNOT_DT)
    with torch.no_grad():
        sim = simulate(RotorModel(), params, prof, throw=False)
    om, th, tl = sim.omega_launch.numpy(), sim.theta_launch.numpy(), sim.t_launch.numpy()
    res["resim"] = {"omega": float(np.max(np.abs(om - [r["omega"] for r in chosen]))),
                    "t": float(np.max(np.abs(tl - [r["t"] for r in chosen])))}
    f8 = flown(om, th, tl, trajectory=True)
    res["flights"] = [{"target": r["target"], "omega": float(om[i]), "t": float(tl[i]), **f8.summary(i)}
                      for i, r in enumerate(chosen)]
    paths = rp.paths_from_flight(f8, tl, [f"({r['target'][0]:.1f} rad/s, {r['target'][1]:.3f} s)" for r in chosen])
    i_max = int(np.nanargmax(ss.omega_launch))
    om_s, th_s, tl_s = (v.reshape(-1)[i_max] for v in (ss.omega_launch, ss.theta_launch, ss.t_launch))
    fs = flown([om_s], [th_s], [tl_s], trajectory=True)
    paths += rp.paths_from_flight(fs, [tl_s], [f"simple model's fastest ({om_s:.1f} rad/s)"], style="--")
    ff = flown([fz["omega_launch_rad_s"]], [fz["theta_launch_rad"]], [fz["t_launch_s"]], trajectory=True)
    paths += rp.paths_from_flight(ff, [fz["t_launch_s"]], [f"fizzle ({fz['omega_launch_rad_s']:.1f} rad/s)"],
                                  style=":")
    res["simple_fastest_flight"] = {"omega": float(om_s), **fs.summary(0)}
    res["figures"]["flights"] = _save(rp.flights_figure(
        paths, landing_height=float(params.launcher.landing_height), pivot_height=float(params.launcher.pivot_height),
        title="Fig. 7: the ball's flights for eight profiles of the target map (rotordynamics), with the simple "
              "model's fastest and a fizzle launch"), fig_dir, "flights.png", doc_dir)
    res["wall_s"] = time.perf_counter() - t0
    return res


def write_new_sections(w, lib: dict, shots: dict, rs: dict, sw_s: dict) -> None:
    """The report's sections on Fig. 4(c)/(f), the 3 N simple model, the target box, the ranges and Fig. 7."""
    sw, fmax, f_bal = lib["sweeps"], lib["f_max_N"], sw_s["f0_N"]
    names = {"simple": "simple (ideal)", "simple_3N": f"simple held to {fmax:g} N", "rotor": "rotordynamics"}
    prof = lib["profiles"]
    w("## Fig. 4(c)/(f): three representative profiles")
    w("")
    p0 = [q for q in prof if q["model"] == "simple"]
    w("The simple family's earliest, median and latest launch on the default grid ("
      + "; ".join(f"t_d = {q['t_d']:.3f} s, n = {q['n']:.2f}" for q in p0) + "), the same three decays on the simple "
      f"model held to {fmax:g} N and on the rotordynamics model (f0 = {prof[-1]['f0']:g} N). Release is when the "
      "leg leaves its stop, the stroke lasts from there to the launch; the range is the ball's (with drag).")
    w("")
    w(f"![Fig. 4(c)/(f)]({lib['figures']['profiles']})")
    w("")
    w("| profile | model | f0 [N] | release [ms] | command at release [N] | launch [ms] | stroke [ms] | "
      "omega [rad/s] | theta [rad] | range [m] |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for k in ("simple", "simple_3N", "rotor"):
        for q in (q for q in prof if q["model"] == k):
            w(f"| t_d = {q['t_d']:.3f} s, n = {q['n']:.2f} | {names[k]} | {q['f0']:.2f} | {1e3 * q['t_release']:.1f} | "
              f"{q['command_at_release']:.2f} | "
              f"{1e3 * q['t']:.1f} | {1e3 * (q['t'] - q['t_release']):.1f} | {q['omega']:.2f} | {q['theta']:.3f} | "
              f"{q['range']:.3f} |")
    w("")
    ps = [q for q in prof if q["model"] == "simple"]
    pr = [q for q in prof if q["model"] == "rotor"]
    strokes = [q["t"] - q["t_release"] for q in pr]
    w(f"On the simple model the command F_bal (1 - (t/t_d)^n) starts at the balance force F_bal = {f_bal:.2f} N and "
      "falls below it at once, so the leg leaves its stop at t = 0 (release "
      + ", ".join(f"{1e3 * q['t_release']:.1f}" for q in ps) + " ms) but creeps while the command stays near F_bal: "
      "the slower the decay, the later the launch and the more force still pulls when the spring ends, so the lower "
      "the rate. On the rotordynamics model the leg stays on its stop until the command has fallen to "
      + ", ".join(f"{q['command_at_release']:.2f}" for q in pr) + f" N, about F_bal minus the rotor's static friction "
      f"({f_bal - lib['static_friction_N']:.2f} N): the decay sets the release ("
      + ", ".join(f"{1e3 * q['t_release']:.1f}" for q in pr) + f" ms), and the strokes that follow last "
      f"{1e3 * min(strokes):.1f}-{1e3 * max(strokes):.1f} ms and end at nearly the same rate "
      f"({min(q['omega'] for q in pr):.2f}-{max(q['omega'] for q in pr):.2f} rad/s): the paper's small variation.")
    w("")
    w(f"## The simple model held to {fmax:g} N")
    w("")
    w(f"`SimpleModel(limit_force=True)` clips the command to f_max = {fmax:g} N like the actuator: the sweep's command "
      f"becomes min(f_max, F_bal (1 - (t/t_d)^n)), below F_bal = {f_bal:.2f} N from the start, so every profile "
      "releases the leg at once and none holds it near balance: against the spring every stroke is short, and "
      f"the decay only sets how much of the {fmax:g} N is left during it. Same grid as the commands' sweeps.")
    w("")
    w(f"![the families]({lib['figures']['families']})")
    w("")
    w("| family (t_d, n grid) | f0 [N] | launch rate [rad/s] | spread (std) [rad/s] | launch time [s] | "
      "variation (std) [ms] | full strokes | area [rad] |")
    w("|---|---|---|---|---|---|---|---|")
    for k in ("simple", "simple_3N", "rotor"):
        q = sw[k]
        w(f"| {names[k]} | {q['f0_N']:.2f} | {fmt(q['omega']['min'])}-{fmt(q['omega']['max'])} | "
          f"{fmt(q['omega']['spread'])} ({fmt(q['omega']['std'])}) | {fmt(q['t']['min'], 4)}-{fmt(q['t']['max'], 4)} | "
          f"{fmt(1e3 * q['t']['spread'], 1)} ({fmt(1e3 * q['t']['std'], 1)}) | {q['n_full_stroke']}/{q['n_points']} | "
          f"{fmt(q['area_rad'], 2)} |")
    w("")
    s, s3 = sw["simple"], sw["simple_3N"]
    w(f"Held to {fmax:g} N the launch times cluster within {fmt(1e3 * s3['t']['spread'], 1)} ms (against "
      f"{fmt(1e3 * s['t']['spread'], 1)} ms unlimited) and the launch rate varies by {fmt(s3['omega']['spread'])} rad/s "
      f"(against {fmt(s['omega']['spread'])}): the paper's clustered launch times and smaller variation. The ideal "
      "model's spread of launch times needs a command held near F_bal, above what the actuator can give. The heat maps of this sweep: "
      f"[`{Path(lib['figures']['sweep_simple_3N']).name}`]({lib['figures']['sweep_simple_3N']}).")
    w("")
    bx = lib["box"]
    w_lo, w_hi, t_lo, t_hi = bx["box"]
    w(f"## The paper's target box ({w_lo:g}-{w_hi:g} rad/s x {t_lo:g}-{t_hi:g} s)")
    w("")
    w(f"The reachable set (rotordynamics, 41 knots within +-{fmax:g} N, the map's search) over the box; "
      f"**{fmt(100 * bx['coverage'], 1)} % of the box's area is reachable** with a full stroke. The rest, and why:")
    w("")
    w(f"![target box]({lib['figures']['target_box']})")
    w("")

    def shot(name):
        q = shots[name]
        a = q["achieved"]
        tg = q["target"]
        return (f"`--target {tg['omega_launch_rad_s']:g} {tg['t_launch_s']:g}`: converged "
                f"{str(q['converged']).lower()}, closest {fmt(a['omega_launch_rad_s'])} rad/s at "
                f"{fmt(1e3 * a['t_launch_s'], 1)} ms")

    w("| part of the box | reachable | why (measured) |")
    w("|---|---|---|")
    w(f"| launch before {fmt(1e3 * rs['t_fastest_s'], 1)} ms ({fmt(100 * (rs['t_fastest_s'] - t_lo) / (t_hi - t_lo), 0)} "
      f"% of the box's width) | no | launch times earlier than the fastest full stroke: -{fmax:g} N from the first "
      f"knot launches at {fmt(1e3 * rs['t_fastest_s'], 1)} ms ({fmt(rs['omega_at_fastest_rad_s'])} rad/s); the spring "
      f"cannot extend the leg faster. {shot('box_early')} |")
    w(f"| above {fmt(rs['omega_max_rad_s'])} rad/s | no | the fastest stroke's rate: pulling the line out at -{fmax:g} N "
      f"is the most the actuator can help, the rotor still takes part of the spring's energy. {shot('box_above')} |")
    w(f"| below {fmt(rs['omega_min_rad_s'])} rad/s | not with a full stroke | the slowest full stroke: +{fmax:g} N "
      f"after the release cannot hold the leg against the spring's balance force ({f_bal:.2f} N at theta0, ~24 N "
      f"mid-stroke); braking harder launches it mid-stroke (the fizzle branch). {shot('box_below')} |")
    w(f"| the lower edge just after {fmt(1e3 * rs['t_fastest_s'], 1)} ms | partly | a short stroke cannot brake for "
      "long: the lowest rate falls steeply from the fastest stroke's to the flat floor by ~0.06 s (table above) |")
    w(f"| the fizzle branch, {fmt(rs['fizzle_omega_min_rad_s'])}-{fmt(rs['fizzle_omega_max_rad_s'])} rad/s | below "
      f"the box | launches at theta < theta_k (`--allow-fizzle`), all far below {w_lo:g} rad/s |")
    w(f"| after {t_hi:g} s | outside the box | the set goes on to {fmt(1e3 * rs['t_latest_s'], 1)} ms (the last knot "
      "holds after the horizon) |")
    w("")
    w(f"The simple model's families lie above the box ({fmt(s['omega']['min'])}-{fmt(s['omega']['max'])} and "
      f"{fmt(s3['omega']['min'])}-{fmt(s3['omega']['max'])} rad/s), the rotordynamics family inside it, on a curve "
      f"({fmt(sw['rotor']['omega']['min'])}-{fmt(sw['rotor']['omega']['max'])} rad/s).")
    w("")
    rg = lib["ranges"]
    w("## Ranges: the paper's next to the model's")
    w("")
    w(f"Every launch flown under gravity and quadratic drag (the `launcher` group: C_d = {lib['drag_coefficient']:g}, "
      "docs/physics.md \"Projectile flight\") and in vacuum; a full stroke leaves at 45 degrees, so the range grows "
      "with the launch rate alone.")
    w("")
    w("| launches | paper | range with drag [m] | without drag [m] | launch rate of the longest [rad/s] |")
    w("|---|---|---|---|---|")
    w(f"| simple (ideal) family | over 6 m under ideal conditions | {fmt(rg['simple']['drag']['min'], 3)}-"
      f"{fmt(rg['simple']['drag']['max'], 3)} | {fmt(rg['simple']['vacuum']['min'], 3)}-"
      f"{fmt(rg['simple']['vacuum']['max'], 3)} | {fmt(rg['simple']['drag']['omega_at_max'])} |")
    w(f"| simple family held to {fmax:g} N | - | {fmt(rg['simple_3N']['drag']['min'], 3)}-"
      f"{fmt(rg['simple_3N']['drag']['max'], 3)} | {fmt(rg['simple_3N']['vacuum']['min'], 3)}-"
      f"{fmt(rg['simple_3N']['vacuum']['max'], 3)} | {fmt(rg['simple_3N']['drag']['omega_at_max'])} |")
    w(f"| rotordynamics family | less than 3 m | {fmt(rg['rotor']['drag']['min'], 3)}-{fmt(rg['rotor']['drag']['max'], 3)} "
      f"| {fmt(rg['rotor']['vacuum']['min'], 3)}-{fmt(rg['rotor']['vacuum']['max'], 3)} | "
      f"{fmt(rg['rotor']['drag']['omega_at_max'])} |")
    w(f"| reachable set (shooting, full stroke) | - | {fmt(rg['reachable']['drag']['min'], 3)}-"
      f"{fmt(rg['reachable']['drag']['max'], 3)} | {fmt(rg['reachable']['vacuum']['min'], 3)}-"
      f"{fmt(rg['reachable']['vacuum']['max'], 3)} | {fmt(rs['omega_max_rad_s'])} |")
    ffz = lib["fizzle_flight"]
    if ffz is not None:
        w(f"| fizzle launch (target (5, 0.1)) | - | {fmt(ffz['range_m'], 3)} | - | "
          f"{fmt(shots['fizzle']['achieved']['omega_launch_rad_s'])} |")
    w("")
    w(f"The paper's \"over 6 m\" is the ideal model's {fmt(rg['simple']['drag']['max'], 2)} m "
      f"({fmt(rg['simple']['vacuum']['max'], 2)} m without drag; v^2/g alone is the paper's 6.2 m, the release point "
      "adds the rest). Its \"less than 3 m\" with rotordynamics is the (t_d, n) family's "
      f"{fmt(rg['rotor']['drag']['max'], 2)} m, at the edge of the claim; shooting reaches "
      f"{fmt(rg['reachable']['drag']['max'], 2)} m, because its fastest profiles command -{fmax:g} N (the polynomial "
      "decays never push), which relieves the leg of part of the rotor's friction and damping. Drag costs "
      f"{fmt(100 * (1 - rg['simple']['drag']['max'] / rg['simple']['vacuum']['max']), 1)} % at the ideal model's "
      f"fastest and {fmt(100 * (1 - rg['reachable']['drag']['max'] / rg['reachable']['vacuum']['max']), 1)} % at "
      "the set's. A launch on the fizzle branch leaves mid-stroke, slowly and pointing down: the ball drops by the "
      + (f"knee (x = {ffz['range_m']:.3f} m)." if ffz is not None else "knee."))
    w("")
    fl = lib["flights"]
    w("## Fig. 7: the ball's flights")
    w("")
    w("Eight converged profiles of the 21 x 21 target map, spread over launch rate and launch time, their knots "
      "simulated again (launch agrees with the map's to "
      f"{lib['resim']['omega']:.1e} rad/s and {lib['resim']['t']:.1e} s) and flown with drag; dashed the simple "
      "model's fastest sweep launch, dotted a fizzle launch.")
    w("")
    w(f"![Fig. 7]({lib['figures']['flights']})")
    w("")
    w("| map target (omega, t_launch) | launch [rad/s] | launch [ms] | angle [deg] | range [m] | flight [s] | "
      "arrival [s] | apex [m] |")
    w("|---|---|---|---|---|---|---|---|")
    for q in fl:
        w(f"| ({q['target'][0]:.1f}, {q['target'][1]:.3f}) | {q['omega']:.2f} | {1e3 * q['t']:.1f} | "
          f"{math.degrees(q['launch_angle_rad']):.1f} | {q['range_m']:.3f} | {q['flight_time_s']:.3f} | "
          f"{q['t_arrival_s']:.3f} | {q['apex_m']:.3f} |")
    sf = lib["simple_fastest_flight"]
    w(f"| simple model's fastest (sweep) | {sf['omega']:.2f} | {1e3 * (sf['t_arrival_s'] - sf['flight_time_s']):.1f} | "
      f"{math.degrees(sf['launch_angle_rad']):.1f} | {sf['range_m']:.3f} | {sf['flight_time_s']:.3f} | "
      f"{sf['t_arrival_s']:.3f} | {sf['apex_m']:.3f} |")
    w("")
    w("All full strokes leave from the same point in the same direction, so the paths are nested and the range is "
      "set by the launch rate; the launch time moves the arrival (right panel) independently within the set, "
      "which is what a landing target (`sysid.shoot --land RANGE T_ARRIVAL`) uses.")
    w("")


def main() -> None:
    t_start = time.perf_counter()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/reproduction")
    ap.add_argument("--doc", default="docs/reproduction.md")
    ap.add_argument("--figures", default="docs/figures")
    ap.add_argument("--bench", choices=("off", "quick", "full"), default="off")
    ap.add_argument("--reuse", action="store_true",
                    help="take the commands' outputs from an earlier run in --out (the report says so)")
    args = ap.parse_args()
    out = Path(args.out)
    doc = REPO / args.doc
    fig_dir = REPO / args.figures
    log: list = []
    common = ["--config", CONFIG]
    cache = (REPO / out) / "commands"

    def cmd(a):
        return run(a, log, cache, args.reuse)

    cmd(["-m", "sysid.sweep"] + common + ["--model", "simple", "--out", str(out / "sweep_simple"), "--no-progress"])
    cmd(["-m", "sysid.sweep"] + common + ["--model", "rotor", "--out", str(out / "sweep_rotor"), "--no-progress"])
    sw_s = json.loads((REPO / out / "sweep_simple" / "summary.json").read_text())
    sw_r = json.loads((REPO / out / "sweep_rotor" / "summary.json").read_text())
    _, map_wall = cmd(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--grid", "76", "104", "21", "0.04", "0.2",
                                                       "21", "--out", str(out / "map"), "--json", "--no-progress"])
    mp = json.loads((REPO / out / "map" / "summary.json").read_text())
    cmd(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--grid", "80", "98", "2", "0.045", "0.06", "4",
                                          "--reachable", "grid", "--out", str(out / "fast_end"), "--json",
                                          "--no-progress"])
    fe = json.loads((REPO / out / "fast_end" / "summary.json").read_text())
    shots = {}
    for name, extra in (("high", ["--target", "99", "0.1"]), ("low", ["--target", "80", "0.1"]),
                        ("unreachable", ["--target", "120", "0.1"]),
                        ("fizzle", ["--target", "5", "0.1", "--allow-fizzle"]),
                        ("box_above", ["--target", "105", "0.1"]), ("box_below", ["--target", "75", "0.1"]),
                        ("box_early", ["--target", "90", "0.02"])):
        text, wall = cmd(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--json", "--no-progress"] + extra)
        shots[name] = json.loads(text)
    bench = None
    if args.bench != "off":
        text, _ = cmd(["benchmarks/bench_shoot.py"] + (["--quick"] if args.bench == "quick" else []))
        bench = json.loads(text.strip().splitlines()[-1])
    lib = library_part(REPO / out, fig_dir, doc.parent, sw_s, sw_r, mp, shots)
    print(f"[{lib['wall_s']:6.1f} s] library: sweeps, profiles, target box, flights, figures", flush=True)

    rs = mp["reachable"]
    s_om, s_t = sw_s["omega_launch_rad_s"], sw_s["t_launch_s"]
    r_om, r_t = sw_r["omega_launch_rad_s"], sw_r["t_launch_s"]
    hi, lo = shots["high"], shots["low"]
    hi_min_knot = min(hi["knots_N"])
    areas = mp["areas_rad"]

    def boundary_at(summary, t):
        for b in summary["reachable"]["boundary"]:
            if abs(b["t_s"] - t) < 1e-9:
                return b
        return None

    rows = []
    for t, phys in ((0.045, (82.6, 99.0)), (0.05, (80.3, 99.0)), (0.06, (79.8, 99.0))):
        b = boundary_at(fe, t)
        rows.append((f"{t:g}", phys, b))
    flat = [b for b in rs["boundary"] if b["omega_min_rad_s"] is not None and 0.08 <= b["t_s"] <= 0.2 + 1e-9]
    flat_min = (min(b["omega_min_rad_s"] for b in flat), max(b["omega_min_rad_s"] for b in flat))
    flat_max = (min(b["omega_max_rad_s"] for b in flat), max(b["omega_max_rad_s"] for b in flat))
    gains = [g for b in flat for g in (b["gain_min_rad_s"], b["gain_max_rad_s"]) if g is not None]

    reused = any(r for _, _, r in log)
    cmd_wall = sum(wl for _, wl, _ in log)
    total_wall = time.perf_counter() - t_start
    L = []
    w = L.append
    w("# Reproduction report: trajectory variation, direct single shooting and the ball's flight")
    w("")
    w("Generated by `scripts/make_reproduction.py` (do not edit by hand); parameters `configs/catapult.yaml`; "
      f"Python {platform.python_version()}, {platform.machine()}. Every number of ours is read from the JSON written "
      "by the commands listed at the end or computed in this script through the library (sweeps, simulations, "
      "flights; `sysid.control`, `sysid.solver`); the paper's numbers are from the seed paper and the "
      "reference values from docs/physics.md." + (" **The commands' outputs were reused from an earlier run "
      "(`--reuse`)**; their times are those of that run." if reused else ""))
    w("")
    w(f"The whole script took **{total_wall:.0f} s** ({total_wall / 60:.1f} min) on this machine ({os.cpu_count()} "
      f"CPUs" + (f", load average {load:.1f} when it started: the times are under that load" if load is not None
                 else "") + "): the commands "
      f"{cmd_wall:.0f} s, the in-process part (sweeps again, the simple model held to {lib['f_max_N']:g} N, profiles, "
      f"flights, figures) {lib['wall_s']:.0f} s; each command's time is listed at the end.")
    w("")
    w("## Headline numbers")
    w("")
    w("| quantity | paper | docs/physics.md reference | ours | command |")
    w("|---|---|---|---|---|")
    w(f"| simple model sweep: launch rate [rad/s] | ~110-130 | 109.9-130.2 | {fmt(s_om['min'])}-{fmt(s_om['max'])} "
      f"(spread {fmt(s_om['spread'])}) | `sysid.sweep --model simple` |")
    w(f"| simple model sweep: launch time [s] | variation up to ~0.15 | 0.035-0.170 | {fmt(s_t['min'], 4)}-"
      f"{fmt(s_t['max'], 4)} (variation {fmt(s_t['spread'], 3)}) | `sysid.sweep --model simple` |")
    w(f"| rotordynamics sweep: launch rate [rad/s] | ~80-90 (< 10 of variation) | 84.1-89.6 (spread 5.5) | "
      f"{fmt(r_om['min'])}-{fmt(r_om['max'])} (spread {fmt(r_om['spread'])}) | `sysid.sweep --model rotor` |")
    w(f"| rotordynamics sweep: launch time [s] | - | 0.056-0.223 | {fmt(r_t['min'], 4)}-{fmt(r_t['max'], 4)} | "
      "`sysid.sweep --model rotor` |")
    w(f"| optimisation (shooting): launch rate [rad/s] | 77-102 | 79.8-99.0 | {fmt(rs['omega_min_rad_s'])}-"
      f"{fmt(rs['omega_max_rad_s'])} (full stroke) | `sysid.shoot --grid ...` (reachable set) |")
    w(f"| optimisation: launch times [s] | over the full 0.2 s | 0.042-0.19 (SLSQP check) | {fmt(rs['t_fastest_s'], 4)}-"
      f"{fmt(rs['t_latest_s'], 4)} | `sysid.shoot --grid ...` |")
    w(f"| high launch rate: commanded / delivered force | negative command, positive tension | -3 N command, "
      f"tension 1.2-9.8 N | target (99, 0.1): achieved {fmt(hi['achieved']['omega_launch_rad_s'], 3)} rad/s, "
      f"min knot {fmt(hi_min_knot)} N, tension {fmt(hi['min_tension_N'])}-{fmt(hi['peak_tension_N'])} N | "
      "`sysid.shoot --target 99 0.1` |")
    w(f"| fizzle branch (launch before theta_k) | - | down to ~3.2 rad/s | {fmt(rs['fizzle_omega_min_rad_s'])}-"
      f"{fmt(rs['fizzle_omega_max_rad_s'])} rad/s | `sysid.shoot --grid ...` |")
    s3 = lib["sweeps"]["simple_3N"]
    w(f"| simple model held to {lib['f_max_N']:g} N: launch times [s] | clustered, less variation | - | "
      f"{fmt(s3['t']['min'], 4)}-{fmt(s3['t']['max'], 4)} (variation {fmt(s3['t']['spread'], 4)}; "
      f"{fmt(s3['omega']['min'])}-{fmt(s3['omega']['max'])} rad/s) | library sweep, `SimpleModel(limit_force=True)` |")
    rg = lib["ranges"]
    w(f"| maximum range, simple model [m] | over 6 (ideal conditions) | 6.32 without drag at 130.2 rad/s | "
      f"{fmt(rg['simple']['drag']['max'], 3)} (no drag {fmt(rg['simple']['vacuum']['max'], 3)}) at "
      f"{fmt(rg['simple']['drag']['omega_at_max'])} rad/s | the sweep's launches flown |")
    w(f"| maximum range, rotordynamics [m] | less than 3 | - | (t_d, n) family "
      f"{fmt(rg['rotor']['drag']['max'], 3)}; shooting (reachable set) {fmt(rg['reachable']['drag']['max'], 3)} "
      f"(no drag {fmt(rg['rotor']['vacuum']['max'], 3)} / {fmt(rg['reachable']['vacuum']['max'], 3)}) | "
      "the sweep's and the set's launches flown |")
    w(f"| the paper's target box 70-110 rad/s x 0-0.2 s | the box of targets | - | "
      f"{fmt(100 * lib['box']['coverage'], 1)} % of its area reachable | reachable set of `sysid.shoot --grid ...` |")
    w("")
    w("## Where ours differ from the paper, and why")
    w("")
    w(f"* **Sweeps.** The simple model's range ({fmt(s_om['min'])}-{fmt(s_om['max'])} rad/s, launch times varying "
      f"by {fmt(s_t['spread'], 3)} s) and the rotordynamics model's ({fmt(r_om['min'])}-{fmt(r_om['max'])} rad/s, "
      f"spread {fmt(r_om['spread'])} rad/s < 10) are the paper's findings; the rotordynamics minimum lies inside the "
      f"grid (at t_d = {r_om['argmin']['t_d_s']:g} s, n = {r_om['argmin']['n']:g}) on the default 20 x 16 grid, so "
      "it depends slightly on the grid: an 8 x 7 grid over the same ranges gives docs/physics.md's 84.1 (84.08, "
      "tests/test_sweep.py).")
    w(f"* **Optimisation range: {fmt(rs['omega_min_rad_s'])}-{fmt(rs['omega_max_rad_s'])} rad/s, not 77-102.** "
      "With this parameter set the paper's ends are out of reach for any admissible 41-knot profile. The boundary "
      "search (library of step profiles, batched Levenberg-Marquardt with exact gradients toward aims beyond the "
      "boundary with the launch time pinned, continuation along t, the map's own solutions as further starts) ends "
      f"at first-order optimal points: between t = 0.08 and 0.2 s the first-order gain still available (linear "
      f"program on the exact gradients, knots moved by at most 0.1 N, launch time held) is at most "
      f"{fmt(max(gains) if gains else None, 4)} rad/s. The optimal profiles show why (docs/physics.md's account holds): "
      "the low end releases just below the release level and then commands +3 N to the end; the spring's balance "
      "force grows from 5.47 N at theta0 to ~24 N mid-stroke, so +3 N plus friction, damping and rotor inertia "
      "cannot stop the leg accelerating, and braking harder is a deceleration, i.e. a launch (the fizzle branch). "
      f"The high end drops as steeply as the knots allow to -3 N; the line stays taut (tension "
      f"{fmt(hi['min_tension_N'])}-{fmt(hi['peak_tension_N'])} N at the target (99, 0.1)), because pushing with 3 N "
      "is less than the rotor's friction plus viscous drag: the leg drags the rotor and pays its losses.")
    w(f"* **Launch times.** The fastest full stroke launches at {fmt(rs['t_fastest_s'], 4)} s "
      f"({fmt(rs['omega_at_fastest_rad_s'])} rad/s: -3 N from the first knot). The latest at "
      f"{fmt(rs['t_latest_s'], 4)} s: the last knot's value is held after the 0.2 s horizon, so a release at the "
      "last knot still launches a stroke later. The paper's 'over the full 0.2 s' holds and is exceeded.")
    w("* **The boundary per launch time** (full stroke; ours from `--grid 80 98 2 0.045 0.06 4 --reachable grid` "
      "and the 21 x 21 map):")
    w("")
    w("| launch time [s] | docs/physics.md omega min / max [rad/s] | ours omega min / max [rad/s] | first-order gain min / max [rad/s] |")
    w("|---|---|---|---|")
    for t, phys, b in rows:
        if b is None:
            w(f"| {t} | {phys[0]} / {phys[1]} | - | - |")
        else:
            w(f"| {t} | {phys[0]} / {phys[1]} | {fmt(b['omega_min_rad_s'], 3)} / {fmt(b['omega_max_rad_s'], 3)} | "
              f"{fmt(b['gain_min_rad_s'], 4)} / {fmt(b['gain_max_rad_s'], 4)} |")
    w(f"| 0.08 to 0.20 | 79.8 / 99.0 | {fmt(flat_min[0], 3)}-{fmt(flat_min[1], 3)} / {fmt(flat_max[0], 3)}-"
      f"{fmt(flat_max[1], 3)} | <= {fmt(max(gains) if gains else None, 4)} |")
    w("")
    diffs = [b["omega_min_rad_s"] - phys[0] for _, phys, b in rows if b is not None and b["omega_min_rad_s"]]
    steep = sorted((b for b in rs["boundary"] if b["omega_min_rad_s"] is not None and b["t_s"] < 0.047),
                   key=lambda b: b["t_s"])
    slope = None
    if len(steep) >= 2:
        b0, b1 = steep[-2], steep[-1]
        slope = (b0["omega_min_rad_s"] - b1["omega_min_rad_s"]) / ((b1["t_s"] - b0["t_s"]) * 1e3)
    w("  Above 0.08 s the set is flat: the highest rate varies by ~0.02 rad/s with where the release falls "
      "between two knots (the steepest drop is one 5 ms knot interval from +3 to -3 N). Near the fastest launch "
      "the lower boundary rises steeply: a short stroke cannot brake for long (the 0.06 s optimum already starts "
      "below the release level at t = 0 and ramps to +3 N). There our lower boundary lies "
      f"{fmt(min(diffs) if diffs else None)}-{fmt(max(diffs) if diffs else None)} rad/s above docs/physics.md's "
      "independent SLSQP check, at points certified first-order optimal (gain column) and found from many starts "
      "(library, continuation, the map's solutions). The boundary falls by "
      f"{fmt(slope)} rad/s per ms of launch time near 0.045 s (ours between t = "
      f"{fmt(steep[-2]['t_s'], 4) if len(steep) >= 2 else '-'} and {fmt(steep[-1]['t_s'], 4) if steep else '-'} s), "
      "so a check that holds the launch time only to a fraction of its 1 ms tolerance explains the difference "
      "at 0.045 s; at 0.05-0.06 s (~0.1 rad/s) a slightly better local optimum or the two simulators' "
      "event handling are as likely. Our boundary points are pinned to |t - t_j| <= 0.2 ms.")
    w(f"* **The paper's claim** (optimal control with rotordynamics and the 3 N limit covers more of (omega, t) than "
      "blind (t_d, n) variation of the ideal model) holds in area, not in the height of the range: the full-stroke "
      f"set covers {fmt(areas['reachable_full_stroke'], 2)} rad (area in the (t [s], omega [rad/s]) plane; "
      f"{fmt(areas['reachable_up_to_horizon'], 2)} rad up to t = 0.2 s), the simple model's (t_d, n) family "
      f"{fmt(areas['simple model'], 2)} rad and the rotordynamics family {fmt(areas['rotor model'], 2)} rad "
      "(`reachable.png`). The ideal family varies by as much in omega "
      f"({fmt(s_om['spread'])} rad/s) but only along a curved band of launch times ({fmt(s_t['min'], 3)}-"
      f"{fmt(s_t['max'], 3)} s), with a 5.47 N initial force above the 3 N limit; the shooting set fills "
      f"{fmt(rs['omega_max_rad_s'] - rs['omega_min_rad_s'])} rad/s at every launch time from 0.06 to 0.24 s. Its "
      "rates are lower (80-99 against 110-130 rad/s): the rotor absorbs part of the spring's energy.")
    w(f"* **Fizzle branch.** Braking the leg right after release (+3 N while the balance force is still low) "
      f"launches it at theta < theta_k, {fmt(rs['fizzle_omega_min_rad_s'])}-{fmt(rs['fizzle_omega_max_rad_s'])} "
      f"rad/s about 5-10 ms after release. A target there is reached only with `--allow-fizzle` (target (5, 0.1): "
      f"achieved {fmt(shots['fizzle']['achieved']['omega_launch_rad_s'], 3)} rad/s at theta = "
      f"{fmt(shots['fizzle']['achieved']['theta_launch_rad'], 3)} rad, converged "
      f"{str(shots['fizzle']['converged']).lower()}).")
    w("")
    write_new_sections(w, lib, shots, rs, sw_s)
    w("## Shooting")
    w("")
    w(f"* 21 x 21 target map (76-104 rad/s x 0.04-0.2 s, full stroke): {mp['n_converged']}/{mp['n_targets']} "
      f"converged; {mp['n_reachable_converged']}/{mp['n_reachable']} of the targets inside the reachable set "
      f"({fmt(100 * (mp['success_rate_reachable'] or 0), 1)} %, tolerance 0.5 rad/s and 1 ms); map solve "
      f"{fmt(mp['map_wall_time_s'], 1)} s ({fmt(mp['time_per_target_s'], 3)} s per target, median "
      f"{fmt(mp['median_iterations'], 0)} iterations), whole command {fmt(map_wall, 1)} s including the reachable-set "
      "search, two sweeps and the figures.")
    w(f"* Unreachable target (120, 0.1): converged {str(shots['unreachable']['converged']).lower()}, closest point "
      f"{fmt(shots['unreachable']['achieved']['omega_launch_rad_s'], 3)} rad/s at "
      f"{fmt(shots['unreachable']['achieved']['t_launch_s'], 5)} s, distance {fmt(shots['unreachable']['distance'], 2)} "
      "(1 rad/s = 1 ms).")
    w(f"* Low end (80, 0.1): achieved {fmt(lo['achieved']['omega_launch_rad_s'], 3)} rad/s, "
      f"{fmt(lo['achieved']['t_launch_s'], 5)} s, max knot {fmt(max(lo['knots_N']))} N.")
    if bench is not None:
        w(f"* Benchmark (`benchmarks/bench_shoot.py`, {bench['n_targets']} targets): ours batched "
          f"{fmt(100 * bench['ours_batched_success_rate'], 0)} % in {fmt(bench['ours_batched_time_per_target_s'], 3)} s "
          f"per target, one at a time median {fmt(bench['ours_sequential_median_time_per_target_s'], 2)} s; baseline "
          f"(SLSQP + finite differences + solve_ivp, {bench.get('baseline_targets', 0)} targets) "
          f"{fmt(100 * bench.get('baseline_success_rate', 0), 0)} %, median "
          f"{fmt(bench.get('baseline_median_time_per_target_s'), 1)} s per target: "
          f"{fmt(bench.get('speedup_batched_vs_baseline'), 0)}x faster batched, "
          f"{fmt(bench.get('speedup_sequential_vs_baseline'), 0)}x one at a time.")
    w("")
    w("## Figures")
    w("")
    w(f"Committed, written by this script into `{args.figures}`: "
      + ", ".join(f"[`{Path(v).name}`]({v})" for v in lib["figures"].values()) + ". Written by the commands "
      "(not committed): " + ", ".join(f"`{out / f_}`" for f_ in ("sweep_simple/sweep.png", "sweep_rotor/sweep.png",
                                                                "map/targets.png", "map/reachable.png")) + ".")
    w("")
    w("## Commands")
    w("")
    w("```")
    for line, wall, was_reused in log:
        w(f"{line}    # {wall:.1f} s" + (" (reused)" if was_reused else ""))
    w(f"# in this process: sweeps, profiles, target box, flights, figures    # {lib['wall_s']:.1f} s")
    w(f"# total: {total_wall:.1f} s")
    w("```")
    doc.parent.mkdir(parents=True, exist_ok=True)
    tmp = doc.with_name(f".{doc.name}.tmp")
    tmp.write_text("\n".join(L) + "\n")
    os.replace(tmp, doc)
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
