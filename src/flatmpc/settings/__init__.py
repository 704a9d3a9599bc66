"""What a scenario says: limits, wind, controller, planner and simulation settings."""
