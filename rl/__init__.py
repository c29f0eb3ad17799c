"""Multi-agent reinforcement learning for the MEC environment: b-MAPPO, Pure-MAPPO, baselines, CLIs."""
