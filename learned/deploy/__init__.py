"""From models to the board: the table format, the firmware's host model, the export and the closed-loop check."""
