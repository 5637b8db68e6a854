"""Shared test configuration: a strict, reproducible numerical environment.

* every test runs with torch's default dtype set to float64 and fixed seeds (torch, NumPy,
  ``random``); the global torch state (default dtype, grad mode, RNG state) is restored after
  each test, so that no test leaks settings into another;
* ``params``: the project's parameter set (``configs/catapult.yaml``), loaded once per session.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

import sysid

SEED = 0
# Tests use small batches, for which one intra-op thread is as fast as two and immune to
# oversubscription when other jobs share the machine.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _float64_and_seeds():
    """float64 default dtype and fixed seeds for each test; global torch state restored after."""
    dtype = torch.get_default_dtype()
    grad = torch.is_grad_enabled()
    torch_rng = torch.random.get_rng_state()
    np_rng = np.random.get_state()
    py_rng = random.getstate()
    torch.set_default_dtype(torch.float64)
    torch.manual_seed(SEED)
    np.random.seed(SEED)
    random.seed(SEED)
    try:
        yield
    finally:
        torch.set_default_dtype(dtype)
        torch.set_grad_enabled(grad)
        torch.random.set_rng_state(torch_rng)
        np.random.set_state(np_rng)
        random.setstate(py_rng)


@pytest.fixture(scope="session")
def params() -> sysid.CatapultParams:
    """The validated parameter set of ``configs/catapult.yaml`` (immutable, shared)."""
    return sysid.load_params()


@pytest.fixture(scope="session")
def tiny_pipeline_run(tmp_path_factory):
    """One `learned.pipeline --preset tiny` run on a tiny rig dataset (4 profiles x 2 trials), shared by the
    tests that check what a user does with a run (its stages, its report in a browser, its table on the
    simulated board). Returns ``(run_dir, dataset_dir, wall_s, completed_process)``."""
    import subprocess
    import sys
    import time
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    base = tmp_path_factory.mktemp("tiny_pipeline")
    ds, run = base / "tiny", base / "run"
    subprocess.run([sys.executable, "-m", "sysid.rig", "--profiles", "knots:3;-3,knots:3;0,knots:3;1.8,poly:0.05:2",
                    "--trials", "2", "--seed", "1", "--out", str(ds)], check=True, cwd=repo, capture_output=True)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "learned.pipeline", "--dataset", str(ds), "--out", str(run),
                           "--preset", "tiny", "--no-progress"], capture_output=True, text=True, cwd=repo)
    return run, ds, time.perf_counter() - t0, proc
