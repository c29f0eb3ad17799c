"""Guidance: an acceleration command becomes a jerk-limited ruckig reference inside the kinematic limits and the
geofence; ``limits`` also holds the validator that checks flown and planned trajectories against them."""
