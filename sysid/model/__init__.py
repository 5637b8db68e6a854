"""The catapult's physics: parameters, geometry, friction laws, command profiles, the two hybrid models."""
