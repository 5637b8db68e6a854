"""benchmarks/bench_device.py, the scripted accelerator check, run here on the CPU: every part runs through the
device path (profiles moved, the trainers' accelerator flag), the simulator agrees with itself, bad arguments
and a missing device fail with one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_device.py"


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT,
                          env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})


def test_every_part_runs_on_the_cpu_device_path(tmp_path):
    proc = _run("--device", "cpu", "--batches", "8", "--repeats", "1", "--out", str(tmp_path / "logs"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    rep = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rep["device"] == "cpu" and set(rep["parts"]) == {"simulate", "residual", "inverse"}
    assert all(p["ok"] for p in rep["parts"].values()), rep["parts"]
    sim = rep["parts"]["simulate"]
    assert sim["batches"]["8"]["launches_per_s"] > 0
    assert sim["max_abs_diff_vs_cpu"] == {"omega_rad_s": 0.0, "t_s": 0.0, "rows": 8}
    assert rep["parts"]["residual"]["epochs_run"] == 1 and rep["parts"]["inverse"]["epochs_run"] == 1
    assert (tmp_path / "logs" / "residual").is_dir() and (tmp_path / "logs" / "inverse").is_dir()


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_missing_device_and_bad_arguments_fail_with_one_line(tmp_path):
    proc = _run("--device", "cuda")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == (f"error: --device cuda: torch {torch.__version__} sees no CUDA device "
                                   "(torch.cuda.is_available() is False)")
    for args, msg in ((["--batches", "0"], "error: --batches: each must be from 1 to 65536"),
                      (["--repeats", "50"], "error: --repeats: must be from 1 to 20"),
                      (["--device", "tpu9"], "error: --device 'tpu9'")):
        proc = _run("--device", "cpu", *args) if args[0] != "--device" else _run(*args)
        assert proc.returncode == 2 and proc.stderr.startswith(msg) and proc.stderr.count("\n") == 1, proc.stderr
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.txt").write_text("keep")
    proc = _run("--device", "cpu", "--out", str(full))
    assert proc.returncode == 2 and "exists and is not empty" in proc.stderr and (full / "mine.txt").read_text() == "keep"
