"""The resumable pipeline from a dataset to the firmware, and its report."""
