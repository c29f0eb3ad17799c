"""Missions: rollouts as MAVLink tlogs and ground-station plans, replay and validation."""
