"""The trial fit's simulation adapter: many parameter sets times the trials' commands in one call.

A cost evaluation of :class:`sysid.identify.trial_fit.TrialFitter` needs every trial simulated
under one set of values of the fitted parameters; its Jacobian needs them under ``1 + n_p``
sets (the forward differences). :class:`TrialSimulation` stacks ``S`` sets x ``B`` commands into
one batched :func:`sysid.solver.simulator.simulate` call (``S B`` rows: set ``s``, trial ``k`` is
row ``s B + k``) and returns the dense rows for Hermite sampling (:class:`sysid.solver.dense.DenseRows`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from sysid.model.params import CatapultParams
from sysid.model.rotor import RotorModel
from sysid.solver.dense import DenseRows
from sysid.solver.simulator import simulate

__all__ = ["TrialSimulation"]


class TrialSimulation:
    """Batched dense simulations of trial commands under values of the fitted parameters.

    Parameters
    ----------
    params : CatapultParams
        Every parameter not fitted, and the start values.
    names : sequence of str
        Dotted names of the fitted parameters (the columns of ``values``).
    t_end : float
        Horizon [s] of every simulation.
    model : AbstractHybridModel or None
        Default :class:`sysid.model.rotor.RotorModel`.
    """

    def __init__(self, params: CatapultParams, names: Sequence[str], t_end: float, model=None):
        self.params, self.names, self.t_end = params, tuple(names), float(t_end)
        self.model = model if model is not None else RotorModel()
        self.theta0 = float(params.leg.theta0)

    def params_at(self, values: np.ndarray, B: int = 1) -> CatapultParams:
        """Parameter set with the fitted names set to ``values`` ``(S, n_p)``, each set repeated ``B`` times (``(S B,)`` tensors)."""
        values = np.atleast_2d(values)
        kw = {name: torch.tensor(np.repeat(values[:, j], B), dtype=torch.float64) for j, name in enumerate(self.names)}
        return self.params.replace(**kw)

    def __call__(self, specs: Sequence, values: np.ndarray) -> DenseRows:
        """One batched simulation: ``S = len(values)`` parameter sets x the commands ``specs`` (``B``)."""
        from sysid.model.profiles import batch_profile

        values = np.atleast_2d(values)
        prof = batch_profile(list(specs) * values.shape[0])
        res = simulate(self.model, self.params_at(values, B=len(specs)), prof, dense=True, t_end=self.t_end, throw=False)
        return DenseRows(res, self.theta0)
