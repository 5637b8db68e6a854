"""Intra-op thread count of torch for the length of a block.

The batched simulator's tensors are small (``B x 4``): on a loaded 2-core machine intra-op
threads spin on each other (a 2430-row simulation takes 0.7 s on one thread and 20-34 s on two
while another process runs), so the command-line tools and the solvers they call run on one.
"""

from __future__ import annotations

import contextlib
from typing import Iterator, Optional

import torch

__all__ = ["torch_threads"]


@contextlib.contextmanager
def torch_threads(n: Optional[int]) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` (restored after; ``None``: unchanged)."""
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)
