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
