"""The inverse model: launch target to force knots, its shooting-table data, training and comparison."""
