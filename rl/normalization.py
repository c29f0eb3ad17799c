"""Value normalisation: running mean and variance of the value targets, as MAPPO's ValueNorm keeps them.

The critic learns normalised targets (target - mean) / std; its outputs are de-normalised before they
enter GAE, so advantages are in reward units. The statistics are exponential moving averages with
weight ``beta`` and a debiasing term, which tracks the targets' drift as the policy improves (beta close
to 1 is close to a plain running average over all targets seen).
"""

from __future__ import annotations

import torch
from torch import nn


class ValueNorm(nn.Module):
    """Running mean/variance of scalar targets; buffers so that they save and load with the module."""

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5) -> None:
        super().__init__()
        if not 0.0 < beta < 1.0:
            raise ValueError(f"beta = {beta!r}: must lie in (0, 1)")
        self.beta = beta
        self.epsilon = epsilon
        self.register_buffer("running_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_mean_sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debiasing_term", torch.zeros((), dtype=torch.float64))

    def _stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        mean_sq = self.running_mean_sq / debias
        var = (mean_sq - mean**2).clamp(min=1e-2)
        return mean, var

    @torch.no_grad()
    def update(self, targets: torch.Tensor) -> None:
        x = targets.detach().to(torch.float64).reshape(-1)
        w = self.beta  # one batch of targets is one update, as in MAPPO
        self.running_mean.mul_(w).add_(x.mean() * (1.0 - w))
        self.running_mean_sq.mul_(w).add_((x**2).mean() * (1.0 - w))
        self.debiasing_term.mul_(w).add_(1.0 - w)

    def normalize(self, values: torch.Tensor) -> torch.Tensor:
        mean, var = self._stats()
        return ((values.to(torch.float64) - mean) / var.sqrt()).to(values.dtype)

    def denormalize(self, values: torch.Tensor) -> torch.Tensor:
        mean, var = self._stats()
        return (values.to(torch.float64) * var.sqrt() + mean).to(values.dtype)
