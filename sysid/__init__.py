"""catapult-sysid physics layer: parameters, mechanics, force profiles, hybrid models, simulator.

The batched simulator is :func:`sysid.solver.simulator.simulate` (``from sysid.solver.simulator import
simulate``); ``sysid.simulate`` is the command-line module of the same name.
"""

from sysid._errors import ConfigError, InputError, NotFittedError, SimulationError
from sysid.model.params import CatapultParams, load_params
from sysid.model.profiles import Constant, Knots, PolyDecay
from sysid.model.rotor import RotorModel
from sysid.model.simple import SimpleModel
from sysid.solver import simulator
from sysid.solver.simulator import SimResult, Trajectory

__version__ = "0.1.0"

MODELS = {"simple": SimpleModel, "rotor": RotorModel}


def make_model(name: str, **kwargs):
    """Model by name: ``"simple"`` or ``"rotor"``."""
    try:
        return MODELS[name](**kwargs)
    except KeyError:
        raise InputError(f"unknown model '{name}' (expected one of {', '.join(MODELS)})") from None


__all__ = [
    "CatapultParams", "ConfigError", "NotFittedError", "Constant", "InputError", "Knots", "MODELS", "PolyDecay",
    "RotorModel", "SimResult", "SimpleModel", "SimulationError", "Trajectory", "load_params",
    "make_model", "simulator", "__version__",
]
