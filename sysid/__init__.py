"""catapult-sysid physics layer: parameters, mechanics, force profiles, hybrid models, simulator.

The batched simulator is :func:`sysid.solver.simulator.simulate` (``from sysid.solver.simulator import
simulate``); ``sysid.simulate`` is the command-line module of the same name.
"""

from importlib import import_module

from sysid._errors import ConfigError, InputError, NotFittedError, SimulationError

__version__ = "0.1.0"

# Imported on first use (PEP 562), so that a command's --help and its argument errors do not pay
# for torch: name -> (module, attribute or None for the module itself).
_LAZY = {
    "CatapultParams": ("sysid.model.params", "CatapultParams"),
    "load_params": ("sysid.model.params", "load_params"),
    "Constant": ("sysid.model.profiles", "Constant"),
    "Knots": ("sysid.model.profiles", "Knots"),
    "PolyDecay": ("sysid.model.profiles", "PolyDecay"),
    "RotorModel": ("sysid.model.rotor", "RotorModel"),
    "SimpleModel": ("sysid.model.simple", "SimpleModel"),
    "simulator": ("sysid.solver.simulator", None),
    "SimResult": ("sysid.solver.simulator", "SimResult"),
    "Trajectory": ("sysid.solver.simulator", "Trajectory"),
}


def __getattr__(name: str):
    if name == "MODELS":
        models = {"simple": __getattr__("SimpleModel"), "rotor": __getattr__("RotorModel")}
        globals()["MODELS"] = models
        return models
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'sysid' has no attribute {name!r}") from None
    value = import_module(module)
    value = value if attr is None else getattr(value, attr)
    globals()[name] = value
    return value


def make_model(name: str, **kwargs):
    """Model by name: ``"simple"`` or ``"rotor"``."""
    models = __getattr__("MODELS")
    try:
        return models[name](**kwargs)
    except KeyError:
        raise InputError(f"unknown model '{name}' (expected one of {', '.join(models)})") from None


__all__ = [
    "CatapultParams", "ConfigError", "NotFittedError", "Constant", "InputError", "Knots", "MODELS", "PolyDecay",
    "RotorModel", "SimResult", "SimpleModel", "SimulationError", "Trajectory", "load_params",
    "make_model", "simulator", "__version__",
]
