"""The defaults that the ``learned`` commands' argument parsers print, in a module that imports no torch.

``python -m learned.export --help`` lists its target grid, tolerances and output files; they are
defined here and re-exported by :mod:`learned.deploy.export` under the names they always had, so
that the parser (and ``--help``) needs neither torch nor the deployment library.
"""

from __future__ import annotations

__all__ = ["DEFAULT_EXPORT_GRID", "DEFAULT_TOLERANCES", "DEFAULT_LANDING_TOLERANCES", "MAX_TARGETS", "OUTPUT_FILES", "RESIDUAL_CONFIG",
           "INVERSE_CONFIG"]

#: The default settings of ``python -m learned.train`` and ``python -m learned.train_inverse`` (LightningCLI YAML).
RESIDUAL_CONFIG = "configs/residual.yaml"
INVERSE_CONFIG = "configs/inverse.yaml"

#: Export targets ``W_LO W_HI NW T_LO T_HI NT`` [rad/s, -, s, s, -]: inside the rotor model's
#: full-stroke reachable set (79.8-99 rad/s from 0.06 s on); ``learned.deploy.export.DEFAULT_GRID``.
DEFAULT_EXPORT_GRID = (80.0, 98.0, 15, 0.06, 0.19, 15)
#: Largest misses of a kept, quantised profile: launch rate [rad/s], launch time [s].
DEFAULT_TOLERANCES = (1.5, 3e-3)
#: Largest misses of a kept, quantised landing-keyed profile, flown: range [m], arrival time [s].
DEFAULT_LANDING_TOLERANCES = (0.01, 1e-3)
#: The files of an export folder.
OUTPUT_FILES = ("profiles.h", "profiles.csv", "profiles.json", "report.txt")
#: Most targets of one export.
MAX_TARGETS = 10_000
