"""``python -m learned.export``: the command-line entry point; the library is :mod:`learned.deploy.export`."""

from sysid._cli import run_cli
from learned.deploy.export import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
