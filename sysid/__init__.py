"""catapult-sysid physics layer: parameters, mechanics, force profiles, hybrid models, simulator.

The batched simulator is :func:`sysid.simulator.simulate` (``from sysid.simulator import
simulate``); ``sysid.simulate`` is the command-line module of the same name.
"""

from ._errors import ConfigError, InputError, NotFittedError, SimulationError
from .params import CatapultParams, load_params
from .profiles import Constant, Knots, PolyDecay
from .rotor import RotorModel
from .simple import SimpleModel
from . import simulator
from .simulator import SimResult, Trajectory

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
