"""How long each tool's ``--help`` takes (target: under 1 s), beside the interpreter's own start.

    .venv/bin/python benchmarks/bench_help.py [--repeat 3]

Runs ``python -m <module> --help`` and ``catapult <tool> --help`` (as ``python -m learned.console
<tool> --help``) for every tool of the ``catapult`` console command (:data:`learned.console.TOOLS`)
in a fresh interpreter, best of ``--repeat`` runs, and the baseline ``python -c pass`` the same way;
prints a table and, last, one JSON line. The time a ``--help`` spends beyond the baseline is what
the tool imports before it parses its arguments (``tests/test_flags.py`` checks that none imports
torch; the training tools print their stored LightningCLI help, :mod:`learned._help`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from learned.console import TOOLS  # noqa: E402  (after the path)


def best(cmd: list[str], repeat: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env, cwd=ROOT, check=False)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = best([sys.executable, "-c", "pass"], args.repeat)
    rows = {name: best([sys.executable, "-m", mod, "--help"], args.repeat) for name, (mod, _) in TOOLS.items()}
    rows["catapult (listing)"] = best([sys.executable, "-m", "learned.console"], args.repeat)
    via = {name: best([sys.executable, "-m", "learned.console", name, "--help"], args.repeat) for name in TOOLS}
    print(f"{'tool':<20} {'python -m [s]':>13} {'catapult [s]':>13} {'beyond python -c pass [s]':>26} "
          f"{'under 1 s':>10}")
    print(f"{'python -c pass':<20} {base:>13.2f} {'':>13} {'':>26} {'':>10}")
    for name, t in rows.items():
        c = via.get(name)
        worst = max(t, c if c is not None else 0.0)
        print(f"{name:<20} {t:>13.2f} {'' if c is None else f'{c:.2f}':>13} {worst - base:>26.2f} "
              f"{'yes' if worst < 1.0 else 'NO':>10}")
    times = list(rows.values()) + list(via.values())
    print(json.dumps({"baseline_s": base, "help_s": rows, "catapult_help_s": via,
                      "under_1s": sum(t < 1.0 for t in times), "n": len(times)}))


if __name__ == "__main__":
    main()
