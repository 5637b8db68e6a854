"""``python -m learned.pipeline``: the command-line entry point; the library is :mod:`learned.orchestration.pipeline`."""

from sysid._cli import run_cli
from learned.orchestration.pipeline import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
