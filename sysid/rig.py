"""``python -m sysid.rig``: the command-line entry point; the library is :mod:`sysid.synth.rig`."""

from sysid._cli import run_cli
from sysid.synth.rig import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
