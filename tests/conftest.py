"""Shared test settings."""

from hypothesis import settings

# Property tests run the real planner and model; keep the default budget modest and deterministic in CI.
settings.register_profile("ci", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile("ci")
