"""The residual network: the hybrid (physics + network) model, its data, training system and evaluation."""
