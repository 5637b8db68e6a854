"""One short scripted check on an accelerator: the simulator and both trainings run on ``--device``.

    .venv/bin/python benchmarks/bench_device.py [--device cuda] [--batches 1024 8192] [--repeats 2]
                                                [--parts simulate residual inverse] [--out DIR]

Parts (each runs even when another fails; a failure is reported with its one-line reason):

* ``simulate``: the rotordynamics launches of ``bench_simulate.py``'s mix (half polynomial decays,
  half random +-3 N knots) at each batch size on the device (eager; float64), launches/s (best of
  ``--repeats``, after a warm-up call), and the largest difference from the same rows on the CPU
  (the first 64) in launch rate [rad/s] and time [s];
* ``residual``: one epoch of the residual network (``learned.residual.training.train_residual``) on
  ``datasets/virtual-rig-v1``, two batches, on the device (``--trainer.accelerator``);
* ``inverse``: one epoch of the inverse model (``learned.inversion.training.train_inverse``) on a
  2 x 2 shooting table, 16 samples, on the device.

Prints a table and, last, one JSON line. ``--device cpu`` runs the same code on the CPU (what the
tests do). A device that torch cannot use: one line ``error: ...`` and exit 2. Never part of
``make test`` with a GPU; the numbers belong in ``benchmarks/README.md`` with the card's name.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("simulate", "residual", "inverse")


def _device(name: str):
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise SystemExit(f"error: --device {name!r}: {exc}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"error: --device {name}: torch {torch.__version__} sees no CUDA device "
                         f"(torch.cuda.is_available() is False)")
    if dev.type not in ("cpu", "cuda"):
        raise SystemExit(f"error: --device {name}: only cpu and cuda are checked")
    return dev


def _mix(n: int):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_simulate import make_profiles

    return make_profiles(n)


def _on(profile, dev):
    from learned.residual.system import profile_to

    return profile_to(profile, dev)


def _sync(dev) -> None:
    import torch

    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def check_simulate(dev, batches, repeats: int) -> dict:
    """Launches/s per batch size on ``dev`` and the largest difference from the CPU on the first 64 rows."""
    import torch

    from sysid import RotorModel, load_params
    from sysid.solver.simulator import simulate

    params = load_params()
    out: dict = {"batches": {}}
    for b in batches:
        profs = [_on(p, dev) for p in _mix(int(b)) if p.batch > 0]
        best = float("inf")
        for k in range(int(repeats) + 1):                 # the first call warms up (allocator, kernels)
            _sync(dev)
            t0 = time.perf_counter()
            for p in profs:
                simulate(RotorModel(), params, p)
            _sync(dev)
            if k:
                best = min(best, time.perf_counter() - t0)
        out["batches"][int(b)] = {"launches_per_s": int(b) / best, "seconds": best}
    n = min(64, max(int(b) for b in batches))
    w_d, t_d, w_c, t_c = [], [], [], []
    for p in _mix(n):
        if p.batch == 0:
            continue
        rd = simulate(RotorModel(), params, _on(p, dev))
        rc = simulate(RotorModel(), params, p)
        w_d.append(rd.omega_launch.cpu())
        t_d.append(rd.t_launch.cpu())
        w_c.append(rc.omega_launch)
        t_c.append(rc.t_launch)
    dw = (torch.cat(w_d) - torch.cat(w_c)).abs().max().item()
    dt = (torch.cat(t_d) - torch.cat(t_c)).abs().max().item()
    out["max_abs_diff_vs_cpu"] = {"omega_rad_s": dw, "t_s": dt, "rows": n}
    return out


def _accelerator(dev) -> list[str]:
    return ["--trainer.accelerator", "gpu" if dev.type == "cuda" else "cpu", "--trainer.devices", "1"]


def check_residual(dev, out_dir: Path) -> dict:
    from learned.residual.training import train_residual

    t0 = time.perf_counter()
    tr = train_residual(root_dir=out_dir / "residual", dataset=ROOT / "datasets" / "virtual-rig-v1", max_epochs=1,
                        seed=0, progress=False,
                        extra_args=_accelerator(dev) + ["--data.batch_size", "8", "--trainer.limit_train_batches", "2",
                                                        "--trainer.limit_val_batches", "1"])
    return {"seconds": time.perf_counter() - t0, "epochs_run": tr.epochs_run, "best_score": tr.best_score}


def check_inverse(dev, out_dir: Path) -> dict:
    from learned.inversion.training import train_inverse

    t0 = time.perf_counter()
    tr = train_inverse(root_dir=out_dir / "inverse", max_epochs=1, seed=0, progress=False,
                       extra_args=_accelerator(dev) + ["--data.grid", "[2, 2]", "--data.samples_per_epoch", "16",
                                                       "--data.val_targets", "4", "--model.warm_steps", "30",
                                                       "--model.reach_steps", "30"])
    return {"seconds": time.perf_counter() - t0, "epochs_run": tr.epochs_run, "best_score": tr.best_score}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda", help="torch device to check (default cuda)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1024, 8192], metavar="B",
                    help="simulator batch sizes (default 1024 8192; each 1 to 65536)")
    ap.add_argument("--repeats", type=int, default=2, help="timed calls per batch size, best kept (1 to 20)")
    ap.add_argument("--parts", nargs="+", default=list(PARTS), choices=PARTS, help="what to check (default all)")
    ap.add_argument("--out", default=None, help="folder for the trainings' logs (default a temporary one)")
    args = ap.parse_args(argv)
    if any(not 1 <= b <= 65536 for b in args.batches):
        print(f"error: --batches: each must be from 1 to 65536, got {args.batches}", file=sys.stderr)
        return 2
    if not 1 <= args.repeats <= 20:
        print(f"error: --repeats: must be from 1 to 20, got {args.repeats}", file=sys.stderr)
        return 2
    if args.out is not None and Path(args.out).exists() and any(Path(args.out).iterdir()):
        print(f"error: --out {args.out}: exists and is not empty (this script writes only into a new folder)",
              file=sys.stderr)
        return 2
    try:
        dev = _device(args.device)
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu"
    report: dict = {"device": str(dev), "name": name, "torch": torch.__version__, "parts": {}}
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(args.out) if args.out else Path(tmp)
        for part in args.parts:
            try:
                if part == "simulate":
                    res = check_simulate(dev, args.batches, args.repeats)
                elif part == "residual":
                    res = check_residual(dev, out_dir)
                else:
                    res = check_inverse(dev, out_dir)
                report["parts"][part] = {"ok": True, **res}
            except Exception as exc:  # a failing part is the finding: report it, check the others
                report["parts"][part] = {"ok": False, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}"}
    print(f"device {report['device']} ({name}), torch {report['torch']}")
    for part, r in report["parts"].items():
        if not r["ok"]:
            print(f"  {part:9s} FAILED  {r['error']}")
        elif part == "simulate":
            rates = ", ".join(f"batch {b}: {v['launches_per_s']:.0f} launches/s" for b, v in r["batches"].items())
            d = r["max_abs_diff_vs_cpu"]
            print(f"  simulate  ok      {rates}; vs CPU max |d omega| {d['omega_rad_s']:.2e} rad/s, "
                  f"|d t| {d['t_s']:.2e} s ({d['rows']} rows)")
        else:
            print(f"  {part:9s} ok      1 epoch in {r['seconds']:.1f} s (best score {r['best_score']})")
    print(json.dumps(report, default=float))
    return 0 if all(r["ok"] for r in report["parts"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
