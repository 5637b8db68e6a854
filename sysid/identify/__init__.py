"""Identification: the trial fit of the rotor parameters and the actuator bench identification."""
