"""``catapult``: one console command for every tool of the project.

Usage::

    catapult                      # the tools, in the order of the work
    catapult TOOL [ARGS...]       # = python -m <module of TOOL> [ARGS...]
    catapult TOOL --help

Each tool is a thin command-line module over the library (``sysid.*``, ``learned.*``); ``catapult``
only dispatches to it, importing nothing but the chosen tool (so ``catapult --help`` is instant and
each tool's ``--help`` costs only what that tool needs to parse its arguments). Exit status is the
tool's: 0 on success, 2 on bad input with one line on stderr.
"""

from __future__ import annotations

import sys
from importlib import import_module
from typing import Optional, Sequence

__all__ = ["main", "TOOLS"]

#: tool name -> (module, one line), in the order of the work: data in, physics, identification,
#: learning, the board
TOOLS: dict[str, tuple[str, str]] = {
    "import-tracks": ("sysid.import_tracks", "tracker files (DeepLabCut, DLTdv8, Tracker, CSV) into a dataset"),
    "check": ("sysid.check", "what the loader sees per trial of a dataset; exit 1 on problems"),
    "rig": ("sysid.rig", "synthetic recordings from the virtual rig (labelled synthetic)"),
    "plot-trials": ("sysid.plot_trials", "plot a dataset's trials with their envelope"),
    "simulate": ("sysid.simulate", "one launch of the simple or rotordynamics model, as JSON"),
    "sweep": ("sysid.sweep", "launches over polynomial decays (t_d x n)"),
    "shoot": ("sysid.shoot", "force knots for a target launch; target maps and the reachable set"),
    "fit": ("sysid.fit", "fit rotor mass, damping and friction to recordings"),
    "fit-actuator": ("sysid.fit_actuator", "identify an actuator from closed-loop records (EMPS)"),
    "train": ("learned.train", "train the residual network on recordings"),
    "evaluate": ("learned.evaluate", "evaluate a residual checkpoint on held-out profiles"),
    "train-inverse": ("learned.train_inverse", "train the inverse model (target -> knots)"),
    "inverse": ("learned.inverse", "knots for targets from an inverse checkpoint"),
    "compare-inverse": ("learned.compare_inverse", "inverse model against the shooting solver"),
    "export": ("learned.export", "the profile table for the board (profiles.h, .csv, .json, report)"),
    "pipeline": ("learned.pipeline", "the main job: recordings to a table and firmware, resumable"),
    "play": ("learned.play", "play a table's profile on the board over serial"),
}


def _usage() -> str:
    width = max(len(n) for n in TOOLS)
    lines = ["usage: catapult TOOL [ARGS...]   (catapult TOOL --help for a tool's options)", "", "tools:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in TOOLS.items()]
    lines += ["", "aliases: " + ", ".join(f"{a} = {t}" for a, t in ALIASES.items())]
    return "\n".join(lines)


#: other names a tool answers to
ALIASES = {"import": "import-tracks"}


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    key = ALIASES.get(name, name.replace("_", "-"))
    if key not in TOOLS:
        print(f"error: unknown tool {name!r} (catapult --help lists them)", file=sys.stderr)
        return 2
    module = import_module(TOOLS[key][0])
    from sysid._cli import run_cli

    sys.argv = [f"catapult {key}", *rest]
    run_cli(module.main, rest)
    return 0  # pragma: no cover - run_cli exits


if __name__ == "__main__":
    sys.exit(main())
