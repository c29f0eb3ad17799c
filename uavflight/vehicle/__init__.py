"""Simulated multirotors: airframe parameters, sensors, cascaded controller, dynamics, wind, battery, and their
MAVLink side (setpoints in, telemetry out)."""
