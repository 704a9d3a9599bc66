"""Flat trajectory generation: B-spline flat outputs through waypoints, verified."""
