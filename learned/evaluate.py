"""``python -m learned.evaluate``: the command-line entry point; the library is :mod:`learned.residual.evaluate`."""

from sysid._cli import run_cli
from learned.residual.evaluate import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
