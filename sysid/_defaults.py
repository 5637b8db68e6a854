"""The defaults and limits that the commands' argument parsers print, in a module that imports no torch.

A command's ``--help`` lists these values (``--knot-dt`` default 0.005 s, ``--model`` choices, the
sweep's ranges); they are defined here and only here, and the library modules that use them
re-export them under the names they always had (``sysid.model.profiles.DEFAULT_KNOT_DT``,
``sysid.control.sweep.DEFAULT_GRID``, ...). Importing this module costs nothing beyond
:mod:`pathlib`, so a parser built from it answers ``--help`` without loading torch, pandas or
scipy.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["default_config_path", "MODEL_NAMES", "DEFAULT_MODEL", "FRICTION_LAWS", "DEFAULT_KNOT_DT",
           "DEFAULT_HORIZON", "REACHABLE_MODES", "DEFAULT_TD_RANGE", "DEFAULT_N_RANGE", "DEFAULT_SWEEP_POINTS",
           "DEFAULT_FIT", "MAX_TRIALS", "TRIAL_FORMATS"]

_PACKAGE = Path(__file__).resolve().parent


def default_config_path(name: str = "catapult.yaml") -> Path:
    """The default configuration ``name``: ``configs/<name>`` of this checkout, else the installed package's copy.

    In a checkout (or an editable install) that is the repository's ``configs/``; a non-editable
    install carries the same files as package data (``sysid/configs/``).
    """
    checkout = _PACKAGE.parent / "configs" / name
    return checkout if checkout.is_file() else _PACKAGE / "configs" / name


#: The hybrid models by name (:data:`sysid.MODELS`): ideal actuator, rotordynamics (docs/physics.md).
MODEL_NAMES: tuple[str, ...] = ("simple", "rotor")
#: The model of every command's ``--model`` when it is not given.
DEFAULT_MODEL = "rotor"
#: Friction laws by name (:data:`sysid.model.friction.LAW_NAMES` holds the same names, checked by a test).
FRICTION_LAWS: tuple[str, ...] = ("coulomb", "stribeck")

#: Knot interval of a knots profile [s] (:class:`sysid.model.profiles.Knots`).
DEFAULT_KNOT_DT = 0.005
#: Time of the shooting solver's last knot [s]: 41 knots at 5 ms (:mod:`sysid.control.shooting`).
DEFAULT_HORIZON = 0.2
#: How a target map searches the reachable set (:func:`sysid.control.target_map.solve_target_map`).
REACHABLE_MODES: tuple[str, ...] = ("extend", "grid", "off")

#: Decay-time range of the polynomial sweep [s], the paper's Fig. 4 range (docs/physics.md, "Reference values").
DEFAULT_TD_RANGE = (0.01, 0.2)
#: Exponent range of the sweep.
DEFAULT_N_RANGE = (0.5, 8.0)
#: Sweep points (NT in t_d, NN in n): ``sysid.control.sweep.DEFAULT_GRID``.
DEFAULT_SWEEP_POINTS = (20, 16)

#: Parameters the trial fit estimates by default (:mod:`sysid.identify.trial_fit`).
DEFAULT_FIT = ("actuator.mass", "actuator.damping", "friction.coulomb", "friction.static")

#: Most trials of one dataset (:mod:`sysid.data.format`: a manifest's limit).
MAX_TRIALS = 100_000
#: Trial table formats the virtual rig writes (:mod:`sysid.synth.writer`).
TRIAL_FORMATS: tuple[str, ...] = ("csv.gz", "csv", "parquet")
