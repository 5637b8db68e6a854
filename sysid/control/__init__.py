"""Launch control: polynomial sweeps, direct single shooting and the reachable set."""
