"""Launch control: polynomial sweeps, direct single shooting, the reachable set and grids of targets."""
