"""Closed-loop simulation: plants, the 6-DOF model's autopilot, turbulence, the loop, metrics."""
