"""Random UE observations in mec.spaces' layout (id one-hot, UAV positions, task size and type, own position)
for the per-UAV-branch actors' tests (test_rl_autoregressive, test_rl_hybrid)."""

import numpy as np
import torch

K, M, Z = 6, 3, 5
OBS_DIM = K + 2 * M + 1 + Z + 2


def observations(n, seed=0):
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, OBS_DIM), dtype=np.float32)
    obs[np.arange(n), rng.integers(0, K, n)] = 1.0
    obs[:, K : K + 2 * M] = rng.uniform(0, 1, (n, 2 * M))
    obs[:, K + 2 * M] = rng.uniform(0.7, 1.0, n)
    obs[np.arange(n), K + 2 * M + 1 + rng.integers(0, Z, n)] = 1.0
    obs[:, -2:] = rng.uniform(0, 1, (n, 2))
    return torch.from_numpy(obs)
