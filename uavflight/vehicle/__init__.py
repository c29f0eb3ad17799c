"""Simulated vehicles that consume MAVLink setpoints and report telemetry."""
