"""From models to the board: the table format, the calibration, the knot sources, the export, the firmware's host model
and the closed-loop check."""
