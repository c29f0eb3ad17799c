"""The training loop, top to bottom: iterations of a learner in B worlds, metrics, checkpoints, and an
evaluation at the end (the policy sampled, as trained, from a seeded stream: rl.policy_action).

The run folder's machinery (the lock, config.json, metrics.csv, TensorBoard, checkpoints, resume, interrupts,
summary.json, the evaluation) is the Trainer's, the same for every algorithm; what an iteration does is the
learner's (rl.learner.Learner), chosen by config.algo: MappoLearner here (a rollout, GAE and the PPO update
of both groups: b-MAPPO, Pure-MAPPO, DRL+CVX) or rl.maddpg.MaddpgLearner (exploration, the replay buffer,
off-policy updates).

Reproducibility: iteration i resets the worlds with a seed derived from (seed, i), and the torch RNG
state is saved with every checkpoint (with everything else the learner needs: optimisers, MADDPG's replay
buffer), so a run resumed from its checkpoint continues exactly as the uninterrupted run would have (the
tests compare the two).
"""

from __future__ import annotations

import csv
import io
import json
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mec.cli import Interrupted, interrupts_deferred
from mec.config_io import to_jsonable, write_json_atomic
from mec.controllers import Controller
from mec.core import EnvConfig, MecCore
from mec.episode import run_episode
from mec.episode_stats import SUMMARY_KEYS, EpisodeSummary
from mec.partition import PartitionRule
from mec.progress import Progress
from mec.spaces import Layout
from rl.checkpoint import (
    CheckpointError,
    checkpoint_config,
    load_checkpoint,
    require_same_config,
    save_checkpoint,
)
from rl.config import Algo, Device, TrainConfig
from rl.gae import gae
from rl.learner import IterationStats, Learner
from rl.maddpg import MaddpgGroup, MaddpgLearner, build_maddpg_groups
from rl.mappo import AdvantageKind, CriticState, GroupBatch, MappoGroup, UpdateStats, learning_rate_at
from rl.networks import AutoregressiveUeActor, HybridUeActor, UeActorKind
from rl.policy_action import DEFAULT_ACTION, PolicyAction
from rl.rollout import GroupTrace, PolicyController, collect_rollout
from rl.run_lock import RunLock
from uavflight.atomic import write_bytes_atomic

CHECKPOINT = "checkpoint.pt"
BEST_CHECKPOINT = "checkpoint_best.pt"
METRICS = "metrics.csv"
CONFIG = "config.json"
SUMMARY = "summary.json"

LOSS_KEYS = tuple(UpdateStats.__dataclass_fields__)
METRIC_COLUMNS = (
    "episode",
    "iteration",
    "world",
    "env_steps",
    *SUMMARY_KEYS,
    "sps",
    "wall_s",
    "env_share",
    "inference_share",
    "update_share",
    *(f"ue_{k}" for k in LOSS_KEYS),
    *(f"uav_{k}" for k in LOSS_KEYS),
)


def derived_seed(seed: int, *stream: int) -> int:
    """A seed for one iteration (or evaluation) of a run, independent across streams."""
    return int(np.random.SeedSequence([seed, *stream]).generate_state(1)[0])


EVAL_STREAM = 1_000_003  # stream id for the final evaluation's worlds, apart from any iteration
#: Stream id of a sampled evaluation's actions (PolicyAction.SAMPLE), apart from its worlds: rl.experiments' since
#: issue 16, so its sampled rows are these numbers.
SAMPLING_STREAM = 2_000_003


def sampling_seed(seed: int) -> int:
    """The seed of the sampled actions of an evaluation seeded `seed` (rl.rollout.PolicyController's stream)."""
    return derived_seed(seed, SAMPLING_STREAM)


def policy_controller(
    ue: PolicyGroup, uav: PolicyGroup, action: PolicyAction, partition: PartitionRule, seed: int
) -> PolicyController:
    """The trained groups as the controller of an evaluation seeded `seed`, acting as `action` says
    (rl.policy_action), the samples of PolicyAction.SAMPLE from that evaluation's own sampling stream."""
    return PolicyController(ue, uav, action, partition, sampling_seed(seed))


def seed_everything(seed: int) -> None:
    """The one place the run's global RNGs are seeded (numpy draws use per-iteration generators)."""
    torch.manual_seed(seed)


def build_groups(config: TrainConfig, layout: Layout) -> tuple[MappoGroup, MappoGroup]:
    dist = config.algo.distribution
    cfg = config.mappo
    ue_actor = None
    # With the convex partition (DRL+CVX) the UE actor draws the association only: rho is not its action.
    ue_action_dim = layout.ue_action_dim - (config.env.partition is PartitionRule.CONVEX)
    branch_actor_args = (layout.num_ues, layout.num_uavs, layout.ue_obs_dim, cfg.ue_hidden, dist, cfg.gaussian_init_std)
    if cfg.ue_actor is UeActorKind.AUTOREGRESSIVE:
        if config.env.partition is PartitionRule.CONVEX:
            raise ValueError(
                "mappo.ue_actor = autoregressive draws rho after the association; with the convex partition "
                f"(--algo {config.algo.value}) rho is not learned: use mappo.ue_actor = mlp or hybrid"
            )
        ue_actor = AutoregressiveUeActor(*branch_actor_args, beta=cfg.beta_shape)
    elif cfg.ue_actor is UeActorKind.HYBRID:
        # The hybrid actor's association is a Categorical of its own, so with the convex partition it is that
        # Categorical alone (the one-hot of the UAV, M components).
        ue_actor = HybridUeActor(
            *branch_actor_args, with_rho=config.env.partition is not PartitionRule.CONVEX, beta=cfg.beta_shape
        )
    columns = layout.persistent_state_columns() if cfg.critic_state is CriticState.PERSISTENT else None
    ue = MappoGroup(
        layout.ue_obs_dim,
        ue_action_dim,
        layout.state_dim,
        layout.num_ues,
        cfg.ue_hidden,
        dist,
        cfg,
        ue_actor,
        critic_columns=columns,
    )
    # The UAV's CPU components get an advantage of their own only where it differs from the acceleration's.
    split_at = None if cfg.uav_cpu_advantage is AdvantageKind.GAE else Layout.UAV_CPU_FROM
    uav = MappoGroup(
        layout.uav_obs_dim,
        layout.uav_action_dim,
        layout.state_dim,
        layout.num_uavs,
        cfg.uav_hidden,
        dist,
        cfg,
        critic_columns=columns,
        split_at=split_at,
    )
    return ue, uav


def group_batch(
    group: MappoGroup,
    trace: GroupTrace,
    gamma: float,
    lam: float,
    advantage: AdvantageKind = AdvantageKind.GAE,
    split_advantage: AdvantageKind | None = None,
) -> GroupBatch:
    """A trace (T, B, n, ...) -> advantages -> the flat batch of the PPO update. advantage: that of the whole
    action, or with split_advantage given, of the components before the group's split_at; split_advantage:
    that of the components from split_at on (rl.mappo.AdvantageKind). The critic's targets are GAE's returns
    either way."""
    obs = trace.stacked("obs")  # (T, B, n, d)
    state = trace.stacked("state")  # (T, B, s)
    values_norm = trace.stacked("values_norm")  # (T, B, n)
    rewards = trace.stacked("rewards")
    values = group.value_norm.denormalize(values_norm)
    advantages, returns = gae(rewards, values, gamma, lam)
    samples = obs.shape[0] * obs.shape[1] * obs.shape[2]
    states = obs.shape[0] * obs.shape[1]

    def credited(kind: AdvantageKind) -> torch.Tensor:
        return (advantages if kind is AdvantageKind.GAE else immediate_advantages(rewards)).reshape(samples)

    return GroupBatch(
        obs=obs.reshape(samples, -1),
        actions=trace.stacked("actions").reshape(samples, -1),
        logp=trace.stacked("logp").reshape(samples),
        advantages=credited(advantage),
        state=state.reshape(states, -1),
        values_norm=values_norm.reshape(states, -1),
        returns=returns.reshape(states, -1),
        advantages_split=None if split_advantage is None else credited(split_advantage),
    )


def immediate_advantages(rewards: torch.Tensor) -> torch.Tensor:
    """(T, B, n) rewards -> each slot's reward less the mean reward of the same agent over the batch (its slots
    and worlds): AdvantageKind.IMMEDIATE."""
    return rewards - rewards.mean(dim=(0, 1), keepdim=True)


class MappoLearner:
    """The rl.learner.Learner of b-MAPPO, Pure-MAPPO and DRL+CVX: a rollout of both groups' policies in every
    world, GAE, then the PPO update of each group."""

    def __init__(self, config: TrainConfig, layout: Layout) -> None:
        self.config = config
        self.ue, self.uav = build_groups(config, layout)

    def iteration(self, core: MecCore, iteration: int, seed: int) -> IterationStats:
        cfg = self.config
        rollout = collect_rollout(core, self.ue, self.uav, seed, cfg.mappo.reward_clip)
        t1 = time.perf_counter()
        losses: dict[str, float] = {}
        torch.set_num_threads(cfg.update_threads)
        try:
            m = cfg.mappo
            learning_rate = learning_rate_at(m, iteration, cfg.iterations)
            for group in (self.ue, self.uav):
                group.set_learning_rate(learning_rate)
            uav_split = None if self.uav.split_at is None else m.uav_cpu_advantage
            for name, group, trace, lam, advantage, split in (
                ("ue", self.ue, rollout.ue, m.ue_lambda, m.ue_advantage, None),
                ("uav", self.uav, rollout.uav, m.gae_lambda, AdvantageKind.GAE, uav_split),
            ):
                batch = group_batch(group, trace, m.gamma, lam, advantage, split)
                stats = group.update(batch)
                losses.update({f"{name}_{k}": v for k, v in stats.__dict__.items()})
        finally:
            torch.set_num_threads(cfg.rollout_threads)
        update_s = time.perf_counter() - t1
        return IterationStats(
            rollout.episode, rollout.steps, rollout.times.env_s, rollout.times.inference_s, update_s, losses
        )

    def payload(self, resumable: bool) -> dict[str, Any]:
        # Networks and optimisers are all of MAPPO's state, and small: both checkpoints hold the whole of it.
        return {
            "ue": self.ue.state_dict(),
            "uav": self.uav.state_dict(),
            "ue_opt": {"actor": self.ue.actor_opt.state_dict(), "critic": self.ue.critic_opt.state_dict()},
            "uav_opt": {"actor": self.uav.actor_opt.state_dict(), "critic": self.uav.critic_opt.state_dict()},
        }

    def load_payload(self, payload: dict[str, Any]) -> None:
        self.ue.load_state_dict(payload["ue"])
        self.uav.load_state_dict(payload["uav"])
        self.ue.actor_opt.load_state_dict(payload["ue_opt"]["actor"])
        self.ue.critic_opt.load_state_dict(payload["ue_opt"]["critic"])
        self.uav.actor_opt.load_state_dict(payload["uav_opt"]["actor"])
        self.uav.critic_opt.load_state_dict(payload["uav_opt"]["critic"])


def make_learner(config: TrainConfig, layout: Layout) -> Learner:
    """The learner of config.algo (the module docstring)."""
    if config.algo is Algo.MADDPG:
        return MaddpgLearner(config, layout)
    return MappoLearner(config, layout)


#: A trained group as a checkpoint gives it back (load_policy): MAPPO's or MADDPG's.
PolicyGroup = MappoGroup | MaddpgGroup


def policy_groups(config: TrainConfig, layout: Layout) -> tuple[PolicyGroup, PolicyGroup]:
    """The two groups of config.algo, untrained: what a checkpoint's "ue" and "uav" load into."""
    if config.algo is Algo.MADDPG:
        return build_maddpg_groups(config, layout)
    return build_groups(config, layout)


@dataclass
class TrainResult:
    out_dir: Path
    history: list[dict[str, float]]
    evaluation: dict[str, Any]
    wall_s: float


def _metrics_csv(history: list[dict[str, float]]) -> bytes:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=METRIC_COLUMNS, extrasaction="raise", lineterminator="\n")
    writer.writeheader()
    for row in history:
        writer.writerow(row)
    return text.getvalue().encode()


def _episode_rows(
    episode: EpisodeSummary, iteration: int, config: TrainConfig, timings: dict[str, float], losses: dict[str, float]
) -> list[dict[str, float]]:
    rows = []
    slots = episode.slots
    for w in range(config.n_envs):
        number = iteration * config.n_envs + w + 1
        row = {"episode": number, "iteration": iteration + 1, "world": w, "env_steps": number * slots}
        row.update(episode.world(w))
        row.pop("slots")
        row.update(timings)
        row.update(losses)
        rows.append(row)
    return rows


class Trainer:
    """One training run in one run folder (see the module docstring)."""

    def __init__(
        self,
        config: TrainConfig,
        out_dir: Path,
        *,
        resume: bool = False,
        progress: bool = True,
        log_every_s: float | None = None,
    ) -> None:
        self.config = config
        self.out_dir = Path(out_dir)
        self.progress = progress
        self.log_every_s = log_every_s  # None: mec.progress's choice (a bar on a terminal)
        self.lock = RunLock(self.out_dir)
        self._evaluating = False
        self.core: MecCore | None = None
        if config.device is Device.CUDA and not torch.cuda.is_available():
            raise ValueError("device = cuda: no CUDA device is available here (use --device cpu)")
        # The folder is this process's before anything is built, read or written: a second run started into
        # it at the same time is refused here (rl.run_lock), at once, and the checks below cannot race a write.
        self.lock.acquire()
        try:
            self.device = torch.device(config.device.value)
            torch.set_num_threads(config.rollout_threads)
            self.core = MecCore(config.env, num_worlds=config.n_envs)
            seed_everything(config.seed)
            self.learner = make_learner(config, self.core.layout)
            self.ue, self.uav = self.learner.ue, self.learner.uav
            self.history: list[dict[str, float]] = []
            self.start_iteration = 0
            self.best_reward = -float("inf")
            checkpoint = self.out_dir / CHECKPOINT
            if resume:
                self._resume(checkpoint)
            elif checkpoint.exists():
                raise ValueError(
                    f"{self.out_dir} already holds a run ({CHECKPOINT}); "
                    "pass --resume to continue it or choose another --out"
                )
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the run folder and close the environment (its flight workers); run() may not follow."""
        self.lock.release()
        if self.core is not None:
            self.core.close()

    # -- checkpoints -----------------------------------------------------------------------------------
    def _payload(self, iteration: int, resumable: bool = True) -> dict[str, Any]:
        """The checkpoint after `iteration` iterations; resumable=False leaves out what only a resume needs
        where the learner has that much (MADDPG's replay buffer: checkpoint_best.pt is for evaluation)."""
        return {
            "config_json": self.config.to_json(),
            "iteration": iteration,
            **self.learner.payload(resumable),
            "torch_rng": torch.get_rng_state(),
            "history": self.history,
            "best_reward": self.best_reward,
        }

    def _resume(self, path: Path) -> None:
        payload = load_checkpoint(path)
        require_same_config(checkpoint_config(payload, path), self.config, path, int(payload["iteration"]))
        try:
            self.learner.load_payload(payload)
            torch.set_rng_state(payload["torch_rng"])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {path}: its networks do not fit this configuration: {exc}") from None
        self.history = list(payload["history"])
        self.start_iteration = int(payload["iteration"])
        self.best_reward = float(payload["best_reward"])

    # -- the loop --------------------------------------------------------------------------------------
    def run(self, stop_after_iterations: int | None = None) -> TrainResult:
        """Train to the configured episode count (or stop early after some iterations, for tests)."""
        self.lock.acquire()  # held already, unless an earlier run() of this trainer released it
        try:
            return self._run(stop_after_iterations)
        except KeyboardInterrupt as exc:  # SIGINT or SIGTERM (mec.cli.Interrupted): say where, and how to go on
            raise Interrupted.of(exc, self._where_stopped()) from None
        finally:
            self.lock.release()

    def _run(self, stop_after_iterations: int | None) -> TrainResult:
        cfg = self.config
        write_bytes_atomic(self.out_dir / CONFIG, (cfg.to_json() + "\n").encode())
        writer = self._tensorboard()
        progress = Progress(
            cfg.episodes,
            unit="episodes",
            desc=f"train {cfg.algo.value}/{cfg.env.flight.value}",
            enabled=self.progress,
            log_every_s=self.log_every_s,
            initial=self.start_iteration * cfg.n_envs,
        )
        started = time.perf_counter()
        last = (
            cfg.iterations
            if stop_after_iterations is None
            else min(cfg.iterations, self.start_iteration + stop_after_iterations)
        )
        try:
            for iteration in range(self.start_iteration, last):
                rows = self._iteration(iteration)
                # An interrupt waits for the iteration's files: the history, both checkpoints and metrics.csv
                # then always describe the same episodes, and --resume continues from them exactly.
                with interrupts_deferred():
                    self.history.extend(rows)
                    self._log(writer, progress, rows)
                    mean_reward = float(np.mean([r["ue_reward"] for r in rows]))
                    # The best reward is updated before checkpoint.pt is written, so a resumed run compares
                    # against the same best as the uninterrupted one and rewrites checkpoint_best.pt as it would.
                    better = mean_reward > self.best_reward
                    self.best_reward = max(self.best_reward, mean_reward)
                    save_checkpoint(self.out_dir / CHECKPOINT, self._payload(iteration + 1))
                    if better:
                        save_checkpoint(self.out_dir / BEST_CHECKPOINT, self._payload(iteration + 1, resumable=False))
                    write_bytes_atomic(self.out_dir / METRICS, _metrics_csv(self.history))
        finally:
            progress.close()
            if writer is not None:
                writer.close()
        evaluation: dict[str, Any] = {}
        if last == cfg.iterations:
            self._evaluating = True
            evaluation = self.evaluate()
            write_json_atomic(
                self.out_dir / SUMMARY,
                {
                    "algo": cfg.algo.value,
                    "flight": cfg.env.flight.value,
                    "episodes": cfg.episodes,
                    "seed": cfg.seed,
                    "train_wall_s": time.perf_counter() - started,
                    "last_iteration": {
                        k: float(np.mean([r[k] for r in self.history[-cfg.n_envs :]])) for k in SUMMARY_KEYS
                    },
                    "evaluation": evaluation,
                },
            )
        return TrainResult(self.out_dir, self.history, evaluation, time.perf_counter() - started)

    def _iteration(self, iteration: int) -> list[dict[str, float]]:
        cfg = self.config
        assert self.core is not None
        t0 = time.perf_counter()
        stats = self.learner.iteration(self.core, iteration, derived_seed(cfg.seed, iteration))
        wall = time.perf_counter() - t0
        timings = {
            "sps": stats.steps * cfg.n_envs / wall,
            "wall_s": wall,
            "env_share": stats.env_s / wall,
            "inference_share": stats.inference_s / wall,
            "update_share": stats.update_s / wall,
        }
        return _episode_rows(stats.episode, iteration, cfg, timings, stats.losses)

    def evaluate(self, episodes: int | None = None, action: PolicyAction = DEFAULT_ACTION) -> dict[str, Any]:
        """The evaluation over eval_episodes worlds of one batched episode on the run's seed, the policy acting
        as `action` says (default: sampled, as trained, from its own seeded stream: rl.policy_action); the
        figures of summarise with "action" first."""
        n = episodes or self.config.eval_episodes
        policy = policy_controller(self.ue, self.uav, action, self.config.env.partition, self.config.seed)
        return {"action": action.value, **summarise(evaluation_episode(self.config.env, policy, n, self.config.seed))}

    # -- logging ---------------------------------------------------------------------------------------
    def _tensorboard(self) -> Any:
        from torch.utils.tensorboard import SummaryWriter

        purge = self.start_iteration * self.config.n_envs * self.config.env.params.scenario.num_slots or None
        return SummaryWriter(str(self.out_dir / "tb"), purge_step=purge)

    def _where_stopped(self) -> str:
        """What an interrupt stopped and the command that goes on from there, in one line."""
        cfg = self.config
        done = len(self.history)  # whole iterations only: the history grows with the checkpoint
        out = shlex.quote(str(self.out_dir))
        resume = f"python -m rl.train --out {out} --resume"
        checkpoint = self.out_dir / CHECKPOINT
        if self._evaluating:
            return f"in the final evaluation ({checkpoint} holds all {done} episodes); finish it with: {resume}"
        under_way = f"episodes {done + 1}-{min(done + cfg.n_envs, cfg.episodes)} of {cfg.episodes}"
        if done == 0:
            config = shlex.quote(str(self.out_dir / CONFIG))
            return (
                f"in {under_way}, before the first checkpoint (nothing to resume); start it again with: "
                f"python -m rl.train --config {config} --out {out}"
            )
        return f"in {under_way} ({checkpoint} holds the {done} before them); resume with: {resume}"

    def _log(self, writer: Any, progress: Progress, rows: list[dict[str, float]]) -> None:
        mean = {k: float(np.mean([r[k] for r in rows])) for k in METRIC_COLUMNS if k not in ("world",)}
        step = int(rows[-1]["env_steps"])
        for key in SUMMARY_KEYS:
            writer.add_scalar(f"charts/{key}", mean[key], step)
        for key in LOSS_KEYS:
            writer.add_scalar(f"losses/ue_{key}", mean[f"ue_{key}"], step)
            writer.add_scalar(f"losses/uav_{key}", mean[f"uav_{key}"], step)
        for key in ("sps", "env_share", "inference_share", "update_share"):
            writer.add_scalar(f"perf/{key}", mean[key], step)
        progress.update(
            len(rows),
            ue_r=f"{mean['ue_reward']:.3f}",
            uav_r=f"{mean['uav_reward']:.3f}",
            E_w=f"{mean['weighted_energy_j']:.0f}J",
            met=f"{mean['deadline_met_wc']:.2f}",
            sps=f"{mean['sps']:.0f}",
        )


def summarise(summary: EpisodeSummary) -> dict[str, Any]:
    """An episode summary as JSON: the mean and std over worlds of every figure, and the episode count."""
    out: dict[str, Any] = {"episodes": len(summary.weighted_energy_j)}
    for key in SUMMARY_KEYS:
        values = np.asarray(getattr(summary, key), dtype=float)
        out[key] = float(values.mean())
        out[f"{key}_std"] = float(values.std())
    return out


def evaluation_episode(
    env: EnvConfig, controller: Controller, worlds: int, seed: int, progress: Progress | None = None
) -> EpisodeSummary:
    """One batched episode of `worlds` worlds on the evaluation stream of `seed` (the same worlds for every
    controller given the seed), with the core closed afterwards, workers and all; progress, if given, counts
    its slots."""
    core = MecCore(env, num_worlds=worlds)
    on_slot = None if progress is None else lambda slot: progress.update(1)
    try:
        return run_episode(core, controller, derived_seed(seed, EVAL_STREAM), on_slot=on_slot)
    finally:
        core.close()


def load_policy(path: Path) -> tuple[TrainConfig, PolicyGroup, PolicyGroup]:
    """The config and both groups of a checkpoint, for evaluation or export: MappoGroups, or MaddpgGroups for
    a MADDPG run; rl.rollout.PolicyController acts with either."""
    payload = load_checkpoint(path)
    config = checkpoint_config(payload, path)
    # The networks' sizes come from the layout alone: no environment (nor its flight workers) is built.
    ue, uav = policy_groups(config, Layout.of(config.env.params))
    try:
        ue.load_state_dict(payload["ue"])
        uav.load_state_dict(payload["uav"])
    except (KeyError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path}: its networks do not fit its own config: {exc}") from None
    return config, ue, uav


def dump_json(payload: Any) -> str:
    return json.dumps(to_jsonable(payload), indent=2)
