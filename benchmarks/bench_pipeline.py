"""The main job's time per stage (target: <= 6 min on the 2-core CPU), beside the settings it replaced.

    .venv/bin/python benchmarks/bench_pipeline.py [--dataset datasets/virtual-rig-v1] [--out out/bench_pipeline]
        [--no-baseline]

Runs ``python -m learned.pipeline`` twice in fresh interpreters on the same dataset, one after the
other: with ``configs/pipeline.yaml`` as it is (the main job, ``make demo``), and with the baseline
settings the main job used before (the inverse models trained for both tables, refined by shooting;
the physics-only table; residual 30 epochs; the reachable set's continuation pass). Prints, per
stage, the wall time and the pipeline process's CPU time of both runs (``stage.json``), the totals,
their ratio and the closed loop of each run's hybrid table on the rig (median and p95 of abs(dω),
abs(dt)); last, one JSON line. Each run writes into its own fresh folder under ``--out`` (refused
when it exists: this script deletes nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

#: What the main job's settings were before the tables came from the shooting solver (2026-12-17).
BASELINE = {"residual": {"max_epochs": 30}, "inverse": {"max_epochs": 25},
            "reachable": {"continuation_rounds": 1},
            "export": {"source": "inverse", "physics_table": True, "extra_args": ["--refine"]}}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out.get(k) or {}, v) if isinstance(v, dict) else v
    return out


def run(dataset: Path, out: Path, settings: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "learned.pipeline", "--dataset", str(dataset), "--out", str(out),
                           "--settings", str(settings), "--no-progress"], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"error: the pipeline failed on {settings}: {proc.stderr.strip().splitlines()[-1:]}")
    rep = json.loads((out / "report.json").read_text())
    cl = json.loads((out / "closed_loop" / "closed_loop.json").read_text())["closed_loop"]["hybrid"]["all"]
    return {"wall_s": wall, "stages": {s["name"]: (s["wall_time_s"], s.get("cpu_time_s")) for s in rep["stages"]},
            "closed_loop": {k: cl[k] for k in ("median_abs_domega_rad_s", "median_abs_dt_s", "p95_abs_domega_rad_s",
                                               "p95_abs_dt_s", "n_targets")}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=str(ROOT / "datasets" / "virtual-rig-v1"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_pipeline"))
    ap.add_argument("--no-baseline", action="store_true", help="time the main job alone")
    args = ap.parse_args()
    out = Path(args.out)
    if out.exists():
        sys.exit(f"error: --out: {out} exists (this script writes fresh runs only)")
    out.mkdir(parents=True)
    main_settings = ROOT / "configs" / "pipeline.yaml"
    base_settings = out / "baseline.yaml"
    base_settings.write_text(yaml.safe_dump(_merge(yaml.safe_load(main_settings.read_text()), BASELINE)))
    runs = {"main job": run(Path(args.dataset), out / "main", main_settings)}
    if not args.no_baseline:
        runs["baseline"] = run(Path(args.dataset), out / "baseline", base_settings)
    names = list(dict.fromkeys(n for r in runs.values() for n in r["stages"]))
    print(f"{'stage':<16}" + "".join(f"{k + ' wall [s]':>22}{k + ' CPU [s]':>22}" for k in runs))
    for n in names:
        cells = []
        for r in runs.values():
            w, c = r["stages"].get(n, (None, None))
            cells += [f"{w:22.1f}" if w is not None else f"{'-':>22}", f"{c:22.1f}" if c is not None else f"{'-':>22}"]
        print(f"{n:<16}" + "".join(cells))
    print(f"{'total':<16}" + "".join(f"{r['wall_s']:22.1f}{sum((c or 0) for _, c in r['stages'].values()):22.1f}"
                                     for r in runs.values()))
    for k, r in runs.items():
        c = r["closed_loop"]
        print(f"{k}: closed loop median {c['median_abs_domega_rad_s']:.3f} rad/s, {c['median_abs_dt_s'] * 1e3:.2f} ms; "
              f"p95 {c['p95_abs_domega_rad_s']:.3f} rad/s, {c['p95_abs_dt_s'] * 1e3:.2f} ms ({c['n_targets']} targets)")
    if "baseline" in runs:
        print(f"speed-up (wall): {runs['baseline']['wall_s'] / runs['main job']['wall_s']:.2f}x")
    print(json.dumps(runs))


if __name__ == "__main__":
    main()
