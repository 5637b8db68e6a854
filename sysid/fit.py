"""``python -m sysid.fit``: the command-line entry point; the library is :mod:`sysid.identify.trial_fit`."""

from sysid._cli import run_cli
from sysid.identify.trial_fit import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
