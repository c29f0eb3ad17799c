"""Generalised advantage estimation over a rollout of whole episodes.

Every episode of the environment ends after N slots, and the critics see the slot index n / N in the
global state, so the end of an episode is a true terminal of that time-augmented MDP: the value after
the last slot is 0 and nothing is bootstrapped past it.
"""

from __future__ import annotations

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns for rollouts that end in a terminal state.

    rewards, values: (T, ...) with values V(s_t) in reward units (de-normalised). Returns
    (advantages, returns), each (T, ...), with returns = advantages + values.
        delta_t = r_t + gamma V(s_{t+1}) - V(s_t),  V(s_T) = 0
        A_t = delta_t + gamma lambda A_{t+1},       A_T = 0
    """
    if rewards.shape != values.shape:
        raise ValueError(f"rewards {tuple(rewards.shape)} and values {tuple(values.shape)} must match")
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    next_value = torch.zeros_like(values[0])
    for t in range(steps - 1, -1, -1):
        delta = rewards[t] + gamma * next_value - values[t]
        running = delta + gamma * lam * running
        advantages[t] = running
        next_value = values[t]
    return advantages, advantages + values
