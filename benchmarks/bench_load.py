"""Benchmark: load and preprocess 500 trials (target < 10 s on the project's 2-core machine).

Builds a 500-trial dataset in a temporary folder from the bundled ``datasets/virtual-rig-v1``
(its 100 ``.csv.gz`` tables, copied 5 times under new trial ids), then times

* ``pandas.read_csv`` of the same 500 files (the floor: parsing alone),
* :func:`sysid.data.dataset.load_dataset` (parsing + validation + gap interpolation),
* :func:`sysid.data.preprocess.process_trials` (theta, Savitzky-Golay rate, onset, launch),
* :func:`sysid.data.alignment.align_trials` per profile (alignment, envelope, spread),

best of ``--repeat`` runs each, and prints trials/s. Run: ``python benchmarks/bench_load.py``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sysid.data.dataset import load_dataset  # noqa: E402
from sysid.data.alignment import align_trials  # noqa: E402
from sysid.data.preprocess import process_trials  # noqa: E402

BUNDLE = REPO / "datasets" / "virtual-rig-v1"


def build(root: Path, copies: int) -> int:
    man = pd.read_csv(BUNDLE / "manifest.csv", dtype=str, keep_default_na=False)
    rows = []
    for c in range(copies):                       # one file per trial: the loader refuses a file listed twice
        shutil.copytree(BUNDLE / "trials", root / f"trials_c{c}")
        m = man.copy()
        m["trial_id"] = m["trial_id"] + f"_c{c}"
        m["profile_id"] = m["profile_id"] + f"_c{c}"
        m["file"] = m["file"].str.replace("trials/", f"trials_c{c}/", n=1, regex=False)
        rows.append(m)
    pd.concat(rows).to_csv(root / "manifest.csv", index=False)
    return len(man) * copies


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=5, help="copies of the bundled 100 trials (default 5: 500 trials)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        n = build(root, args.copies)
        files = [root / f for f in pd.read_csv(root / "manifest.csv", dtype=str)["file"]]
        t_pandas = best(lambda: [pd.read_csv(f) for f in files], args.repeat)
        state = {}

        def load():
            state["ds"] = load_dataset(root)

        def process():
            state["kin"], _ = process_trials(state["ds"].trials)

        def align():
            by = {}
            for k in state["kin"]:
                by.setdefault(k.profile_id, []).append(k)
            for ks in by.values():
                a = align_trials(ks)
                a.envelope()
                a.spread()

        t_load = best(load, args.repeat)
        t_proc = best(process, args.repeat)
        t_align = best(align, args.repeat)
    total = t_load + t_proc + t_align
    print(f"{n} trials ({len(state['ds'])} usable, {len(state['ds'].rejected)} rejected)")
    print(f"pandas.read_csv only       : {t_pandas:6.2f} s  {n / t_pandas:8.0f} trials/s")
    print(f"load_dataset (validate)    : {t_load:6.2f} s  {n / t_load:8.0f} trials/s")
    print(f"process_trials             : {t_proc:6.2f} s  {n / t_proc:8.0f} trials/s")
    print(f"align + envelope + spread  : {t_align:6.2f} s  {n / t_align:8.0f} trials/s")
    print(f"load + preprocess, total   : {total:6.2f} s  {n / total:8.0f} trials/s  (target < 10 s)")


if __name__ == "__main__":
    main()
