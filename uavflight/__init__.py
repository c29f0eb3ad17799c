"""The flight layer: jerk-limited references, MAVLink setpoints, simulated multirotors, propulsion energy.

It knows nothing of mobile edge computing; ``mec`` builds on it.
"""
