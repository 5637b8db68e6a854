"""Generate ``docs/reproduction.md``: the paper's numbers beside ours, measured by the project's commands.

Runs, with ``configs/catapult.yaml`` (outputs under ``--out``, default ``out/reproduction``)::

    python -m sysid.sweep --model simple --out OUT/sweep_simple
    python -m sysid.sweep --model rotor  --out OUT/sweep_rotor
    python -m sysid.shoot --model rotor --grid 76 104 21 0.04 0.2 21 --out OUT/map --json
    python -m sysid.shoot --model rotor --grid 80 98 2 0.045 0.06 4 --reachable grid --out OUT/fast_end --json
    python -m sysid.shoot --model rotor --target 99 0.1 --json      (and 80 0.1, 120 0.1, and 5 0.1 --allow-fizzle)

then writes the report from their JSON outputs (nothing in it is typed by hand except the paper's
numbers, docs/physics.md's reference values and the explanations, which name the measured values they
rest on). ``--bench`` also runs ``benchmarks/bench_shoot.py`` (``quick`` or ``full``) and adds its
figures. Usage::

    python scripts/make_reproduction.py [--out out/reproduction] [--doc docs/reproduction.md] [--bench quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = "configs/catapult.yaml"


def run(args: list[str], log: list) -> tuple[str, float]:
    """Run ``python ARGS`` in the repository; return stdout and the wall time, log the command."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable] + args, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"make_reproduction: command failed: python {' '.join(args)}")
    log.append(("python " + " ".join(args), wall))
    print(f"[{wall:6.1f} s] python {' '.join(args)}", flush=True)
    return proc.stdout, wall


def fmt(v, nd=2):
    return "-" if v is None else f"{v:.{nd}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/reproduction")
    ap.add_argument("--doc", default="docs/reproduction.md")
    ap.add_argument("--bench", choices=("off", "quick", "full"), default="off")
    args = ap.parse_args()
    out = Path(args.out)
    log: list = []
    common = ["--config", CONFIG]

    run(["-m", "sysid.sweep"] + common + ["--model", "simple", "--out", str(out / "sweep_simple"), "--no-progress"], log)
    run(["-m", "sysid.sweep"] + common + ["--model", "rotor", "--out", str(out / "sweep_rotor"), "--no-progress"], log)
    sw_s = json.loads((out / "sweep_simple" / "summary.json").read_text())
    sw_r = json.loads((out / "sweep_rotor" / "summary.json").read_text())
    _, map_wall = run(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--grid", "76", "104", "21", "0.04", "0.2",
                                                         "21", "--out", str(out / "map"), "--json", "--no-progress"], log)
    mp = json.loads((out / "map" / "summary.json").read_text())
    run(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--grid", "80", "98", "2", "0.045", "0.06", "4",
                                          "--reachable", "grid", "--out", str(out / "fast_end"), "--json",
                                          "--no-progress"], log)
    fe = json.loads((out / "fast_end" / "summary.json").read_text())
    shots = {}
    for name, extra in (("high", ["--target", "99", "0.1"]), ("low", ["--target", "80", "0.1"]),
                        ("unreachable", ["--target", "120", "0.1"]),
                        ("fizzle", ["--target", "5", "0.1", "--allow-fizzle"])):
        text, wall = run(["-m", "sysid.shoot"] + common + ["--model", "rotor", "--json", "--no-progress"] + extra, log)
        shots[name] = json.loads(text)
    bench = None
    if args.bench != "off":
        text, _ = run(["benchmarks/bench_shoot.py"] + (["--quick"] if args.bench == "quick" else []), log)
        bench = json.loads(text.strip().splitlines()[-1])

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

    L = []
    w = L.append
    w("# Reproduction report: trajectory variation and direct single shooting (issue 3)")
    w("")
    w("Generated by `scripts/make_reproduction.py` (do not edit by hand); parameters `configs/catapult.yaml`; "
      f"Python {platform.python_version()}, {platform.machine()}. Every number in the *ours* column is read from the "
      "JSON written by the commands listed at the end; the paper's numbers are from the seed paper and the "
      "reference values from docs/physics.md.")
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
    w("## Figures (written by the commands, not committed)")
    w("")
    for f_ in ("sweep_simple/sweep.png", "sweep_rotor/sweep.png", "map/targets.png", "map/reachable.png"):
        w(f"* `{out / f_}`")
    w("")
    w("## Commands")
    w("")
    w("```")
    for cmd, wall in log:
        w(f"{cmd}    # {wall:.1f} s")
    w("```")
    doc = REPO / args.doc
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text("\n".join(L) + "\n")
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
