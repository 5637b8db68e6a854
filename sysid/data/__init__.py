"""Recordings: the dataset format and its loader, and the preprocessing from markers to the leg's motion."""
