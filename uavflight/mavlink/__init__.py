"""MAVLink 2 between the ground side and the simulated vehicles, every byte through pymavlink.

``messages`` (named constants, type masks, builders, decoders), ``signing``, ``endpoint`` (one speaker on one
link), ``links`` (in-memory and UDP transports), ``tlog`` (the telemetry-log writer and reader).
"""
