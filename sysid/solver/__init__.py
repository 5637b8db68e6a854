"""Integration of the hybrid models: Runge-Kutta steps, the batched event simulator, the scipy reference."""
