"""``python -m learned.compare_inverse``: the command-line entry point; the library is :mod:`learned.inversion.compare`."""

from sysid._cli import run_cli
from learned.inversion.compare import main

__all__ = ["main"]

if __name__ == "__main__":
    run_cli(main)
