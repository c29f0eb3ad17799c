"""The training configuration: one frozen dataclass that the CLI fills and every run folder holds whole.

Defaults are the paper's: b-MAPPO, 300 episodes of 200 slots on the Table I scenario, the paper's
kinematics (``--flight ideal``); the README's main job adds ``--flight ruckig``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from mec.config_io import from_jsonable, read_json_file, to_jsonable
from mec.config_upgrade import upgrade_train_document
from mec.core import EnvConfig
from mec.partition import PartitionRule
from rl.distributions import PolicyDistribution
from rl.maddpg import MaddpgConfig
from rl.mappo import MappoConfig
from uavflight.checks import require_enum, require_int_at_least


class Algo(Enum):
    """b-MAPPO (Beta policy, the paper's), Pure-MAPPO (Gaussian policy, clipped by the environment), or
    DRL+CVX: b-MAPPO learning association, trajectory and CPU, with rho set every slot by the convex step
    (its env.partition is convex: mec.partition.PartitionRule), or MADDPG (deterministic actors, off-policy:
    rl.maddpg)."""

    BMAPPO = "bmappo"
    MAPPO = "mappo"
    BMAPPO_CVX = "bmappo-cvx"
    MADDPG = "maddpg"

    @property
    def is_mappo(self) -> bool:
        """Whether rl.mappo learns it (rl.trainer.MappoLearner); MADDPG is rl.maddpg's."""
        return self is not Algo.MADDPG

    @property
    def distribution(self) -> PolicyDistribution:
        """The MAPPO actors' distribution; MADDPG's actors are deterministic and have none (ValueError)."""
        if not self.is_mappo:
            raise ValueError(f"algo {self.value} has deterministic actors: no policy distribution")
        return PolicyDistribution.GAUSSIAN if self is Algo.MAPPO else PolicyDistribution.BETA

    @property
    def partition(self) -> PartitionRule:
        """Who sets rho in this algorithm's environment."""
        return PartitionRule.CONVEX if self is Algo.BMAPPO_CVX else PartitionRule.LEARNED


class Device(Enum):
    CPU = "cpu"
    CUDA = "cuda"


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run is: algorithm, budget, seed, environment, the learners' hyper-parameters
    (``mappo`` for b-MAPPO, Pure-MAPPO and DRL+CVX, ``maddpg`` for MADDPG; each run reads its own)."""

    algo: Algo = Algo.BMAPPO
    episodes: int = 300  # paper Sec. V: Mt = 300 episodes (of params.scenario.num_slots = 200 steps)
    # Worlds stepped together; each iteration is one episode in each, then one PPO update.
    n_envs: int = 4
    seed: int = 0
    device: Device = Device.CPU
    eval_episodes: int = 10  # the evaluation at the end of training, sampled as trained (summary.json)
    # Torch threads for small MLPs: one while the environment steps (its slot-preparing thread, and flight
    # workers where there are any, want the other core), two for the PPO update, when nothing else runs
    # (measured: 1.2 s -> 0.74 s per update).
    rollout_threads: int = 1
    update_threads: int = 2
    # The RUCKIG chain in this process (env.fleet.workers = 1): compiled, it leaves two worker processes
    # nothing to win on 2 cores (6.0-6.5 against 6.7-7.0 s an iteration, docs/performance.md); the numbers
    # are the same with any number of workers.
    env: EnvConfig = field(default_factory=EnvConfig)
    mappo: MappoConfig = field(default_factory=MappoConfig)
    maddpg: MaddpgConfig = field(default_factory=MaddpgConfig)

    def __post_init__(self) -> None:
        require_enum(self, "algo", Algo)
        require_enum(self, "device", Device)
        for name in ("episodes", "n_envs", "eval_episodes", "rollout_threads", "update_threads"):
            require_int_at_least(self, name, 1)
        require_int_at_least(self, "seed", 0)
        if self.env.partition is not self.algo.partition:
            raise ValueError(
                f"TrainConfig.env.partition = {self.env.partition.value} does not fit algo = {self.algo.value}: "
                f"{self.algo.value} runs with env.partition = {self.algo.partition.value} (DRL+CVX is "
                f"--algo {Algo.BMAPPO_CVX.value}, which sets it)"
            )
        if self.episodes % self.n_envs:
            raise ValueError(
                f"TrainConfig.episodes = {self.episodes} is not a multiple of n_envs = {self.n_envs}: each "
                f"iteration runs one episode in each of the n_envs worlds"
            )
        if self.algo is Algo.MADDPG and self.maddpg.buffer_episodes < self.n_envs:
            raise ValueError(
                f"TrainConfig.maddpg.buffer_episodes = {self.maddpg.buffer_episodes} is below n_envs = "
                f"{self.n_envs}: the replay buffer must hold one iteration's episodes"
            )

    @property
    def iterations(self) -> int:
        return self.episodes // self.n_envs

    def to_json(self) -> str:
        return json.dumps(to_jsonable(self), indent=2)

    @classmethod
    def from_json(cls, text: str, where: str = "config") -> TrainConfig:
        """A config as to_json writes it, or as an earlier version wrote it (mec.config_upgrade)."""
        return from_jsonable(cls, upgrade_train_document(json.loads(text), where))

    @classmethod
    def from_file(cls, path: Path) -> TrainConfig:
        return from_jsonable(cls, upgrade_train_document(read_json_file(path, "config file"), f"config file {path}"))


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted paths where two configs differ, each with both values."""
    out = []
    ja, jb = to_jsonable(a), to_jsonable(b)

    def walk(x: Any, y: Any, path: str) -> None:
        if isinstance(x, dict) and isinstance(y, dict):
            for key in sorted(set(x) | set(y)):
                walk(x.get(key), y.get(key), f"{path}.{key}" if path else key)
        elif x != y:
            out.append(f"{path}: {x!r} != {y!r}")

    walk(ja, jb, prefix)
    return out
