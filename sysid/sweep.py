"""``python -m sysid.sweep``: the command-line entry point; the library is :mod:`sysid.control.sweep`."""

from sysid._cli import run_cli
from sysid.control.sweep import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
