"""MAVLink 2 between the ground side and the simulated vehicles, every byte as pymavlink defines it.

``messages`` (named constants, type masks, builders, decoders), ``signing``, ``endpoint`` (one speaker on one
link), ``links`` (in-memory and UDP transports), ``tlog`` (the telemetry-log writer and reader); for the
in-memory links, ``codec`` (which codec), ``fastcodec`` (the compiled codec: pymavlink's frames, many at a time),
``batch`` (N speakers on N MemoryPipe ends through it) and ``batch_messages`` (the builders for N vehicles).
"""
