"""The resumable pipeline from a dataset to the firmware: the stage engine, the settings, the stages and the report."""
