"""MADDPG (``--algo maddpg``, rl.maddpg, rl.replay): the CLIs on tiny budgets, an exact resume, and the
learner's parts against hand-worked values: the soft update, the per-agent actor gradient, the noise
schedule, the action box, the replay buffer's transitions, and a bandit the actor must learn."""

import csv
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mec.core import MecCore
from missions import export
from rl import diagnose, evaluate, train
from rl.checkpoint import load_checkpoint
from rl.config import Algo, TrainConfig
from rl.maddpg import JointCritic, MaddpgConfig, MaddpgGroup, MaddpgLearner, soft_update
from rl.replay import ReplayBuffer
from rl.train import build_parser, config_from_args
from rl.trainer import LOSS_KEYS, METRIC_COLUMNS, Trainer

# tests/test_rl_train.py's scenario; the warm-up shortened to one iteration of n_envs = 2 so that learning begins.
TINY = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "2", "--no-progress"]
MADDPG = ["--algo", "maddpg", "--set", "maddpg.warmup_episodes=2"]
TIMING = {"sps", "wall_s", "env_share", "inference_share", "update_share"}


def tiny_config(episodes=4, *extra):
    return config_from_args(build_parser().parse_args([*TINY, *MADDPG, "--episodes", str(episodes), *extra]))


@pytest.fixture(scope="module")
def maddpg_run(tmp_path_factory):
    """A finished tiny MADDPG run folder through the CLI (in-process); read, never written, by the tests."""
    out = tmp_path_factory.mktemp("maddpg") / "run"
    assert train.main([*TINY, *MADDPG, "--episodes", "4", "--out", str(out)]) == 0
    return out


def test_maddpg_trains_through_the_cli_into_the_same_run_folder(tmp_path, run_main):
    out = tmp_path / "run"
    done = run_main(train.main, *TINY, *MADDPG, "--episodes", "4", "--out", out)
    assert done.returncode == 0, done.stderr
    assert "(maddpg, ideal flight" in done.stderr and str(out) in done.stdout
    assert {"config.json", "metrics.csv", "checkpoint.pt", "checkpoint_best.pt", "summary.json", "tb"} <= {
        p.name for p in out.iterdir()
    }
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == list(METRIC_COLUMNS)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4]
    for row in rows:  # learning after the first iteration (the warm-up): MADDPG's figures, and NaN for PPO's
        for group in ("ue", "uav"):
            for key in ("policy_loss", "value_loss", "grad_norm_actor", "grad_norm_critic"):
                assert np.isfinite(float(row[f"{group}_{key}"])), (group, key)
            for key in ("entropy", "approx_kl", "clip_fraction"):
                assert math.isnan(float(row[f"{group}_{key}"])), (group, key)
    config = TrainConfig.from_json((out / "config.json").read_text())
    assert config.algo is Algo.MADDPG and config.maddpg.warmup_episodes == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "maddpg" and summary["evaluation"]["episodes"] == 2
    assert list((out / "tb").iterdir()), "no TensorBoard events"
    # Both checkpoints read with the safe loader; the buffer is in checkpoint.pt only.
    latest, best = load_checkpoint(out / "checkpoint.pt"), load_checkpoint(out / "checkpoint_best.pt")
    assert latest["replay"]["episodes_written"] == 4 and "replay" not in best
    assert latest["replay"]["ue_obs"].dtype == torch.float32


def test_warm_up_iterations_make_no_update_and_say_so_with_nan(tmp_path):
    config = tiny_config(4, "--set", "maddpg.warmup_episodes=4")
    history = Trainer(config, tmp_path / "run", progress=False).run().history
    assert all(math.isnan(row[f"ue_{key}"]) for row in history[:2] for key in LOSS_KEYS)
    assert all(np.isfinite(row["ue_value_loss"]) for row in history[2:])


def test_defaults_are_the_papers_and_set_reaches_maddpg(run_main):
    config = config_from_args(build_parser().parse_args(["--algo", "maddpg"]))
    assert config.episodes == 300 and config.env.params.scenario.num_slots == 200
    cfg = config.maddpg
    assert cfg.learning_rate == 5e-4 and cfg.gamma == 0.98 and cfg.reward_clip == 5.0
    assert cfg.value_scale == pytest.approx(250.0)
    config = config_from_args(build_parser().parse_args(["--algo", "maddpg", "--set", "maddpg.batch_size=64"]))
    assert config.maddpg.batch_size == 64
    refused = run_main(train.main, "--algo", "maddpg", "--set", "maddpg.tau=0")
    assert refused.returncode == 2 and "tau" in refused.stderr
    refused = run_main(train.main, "--algo", "maddpg", "--set", "maddpg.buffer_episodes=2")
    assert refused.returncode == 2 and "buffer_episodes = 2 is below n_envs = 4" in refused.stderr
    with pytest.raises(ValueError, match="deterministic actors"):
        Algo.MADDPG.distribution  # noqa: B018


def _same(a, b):
    """History rows equal value for value, NaN equal to NaN, timings left out."""
    strip = [[{k: v for k, v in row.items() if k not in TIMING} for row in rows] for rows in (a, b)]
    np.testing.assert_equal(strip[0], strip[1])


def test_resume_continues_exactly_as_the_uninterrupted_run(tmp_path):
    config = tiny_config(6)  # three iterations: the warm-up, then two that learn; cut after the second
    whole = Trainer(config, tmp_path / "whole", progress=False).run()
    Trainer(config, tmp_path / "cut", progress=False).run(stop_after_iterations=2)
    resumed = Trainer(config, tmp_path / "cut", resume=True, progress=False).run()
    _same(resumed.history, whole.history)
    a, b = load_checkpoint(tmp_path / "whole" / "checkpoint.pt"), load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    for group in ("ue", "uav"):
        assert a[group].keys() == b[group].keys()
        for key in a[group]:  # actors, critics, their targets, the noise
            assert torch.equal(a[group][key], b[group][key]), (group, key)
    for key, value in a["replay"].items():
        assert torch.equal(value, b["replay"][key]) if isinstance(value, torch.Tensor) else value == b["replay"][key]
    assert torch.equal(a["torch_rng"], b["torch_rng"])
    assert resumed.evaluation == whole.evaluation


def test_evaluate_diagnose_and_export_read_a_maddpg_checkpoint(maddpg_run, tmp_path, run_main):
    checkpoint = maddpg_run / "checkpoint.pt"
    done = run_main(evaluate.main, "--checkpoint", checkpoint, "--episodes", "2", "--json")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert figures["algo"] == "maddpg" and figures["episodes"] == 2 and "weighted_energy_j" in figures
    # The final evaluation of the run is this evaluation (same worlds: the run's seed, deterministic actors).
    summary = json.loads((maddpg_run / "summary.json").read_text())["evaluation"]
    assert figures["weighted_energy_j"] == summary["weighted_energy_j"]
    done = run_main(diagnose.main, "--checkpoint", checkpoint, "--episodes", "2", "--json")
    assert done.returncode == 0, done.stderr
    assert "nearest" in json.loads(done.stdout)
    out = tmp_path / "maddpg.tlog"
    done = run_main(export.main, "--checkpoint", checkpoint, "--slots", "4", "--out", out)
    assert done.returncode == 0, done.stderr
    mission = json.loads(out.with_suffix(".json").read_text())
    assert mission["policy"] == "checkpoint" and mission["messages"]["by_type"]["SET_POSITION_TARGET_LOCAL_NED"] > 0


def test_the_soft_update_is_tau_online_plus_one_minus_tau_target():
    torch.manual_seed(0)
    online, target = JointCritic(5, 3, 2, (8, 6)), JointCritic(5, 3, 2, (8, 6))
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, online, 0.25)
    for t, o, b in zip(target.parameters(), online.parameters(), before, strict=True):
        torch.testing.assert_close(t, 0.25 * o + 0.75 * b, rtol=1e-6, atol=1e-7)
    # And inside an update: the targets move a tau step towards the networks just stepped.
    group, now, nxt, done = _tiny_group_and_batch()
    actor_t, critic_t = ([p.clone() for p in m.parameters()] for m in (group.actor_target, group.critic_target))
    group.update(now, nxt, done)
    tau = group.config.tau
    pairs = ((group.actor, group.actor_target, actor_t), (group.critic, group.critic_target, critic_t))
    for online, target, old in pairs:
        for o, t, b in zip(online.parameters(), target.parameters(), old, strict=True):
            torch.testing.assert_close(t, tau * o + (1 - tau) * b, rtol=1e-6, atol=1e-7)


def test_agent_k_s_value_moves_only_with_its_own_action():
    # Q_k with agent k's action replaced (own_action_values) equals the critic on that joint action, and its
    # gradient reaches agent k's own action only.
    torch.manual_seed(1)
    critic = JointCritic(state_dim=3, num_agents=3, action_dim=2, hidden=(5, 4))
    state, actions = torch.randn(7, 3), torch.rand(7, 3, 2)
    own = torch.rand(7, 3, 2, requires_grad=True)
    q = critic.own_action_values(state, actions, own)
    for k in range(3):
        joint = actions.clone()
        joint[:, k] = own[:, k]
        torch.testing.assert_close(q[:, k], critic(state, joint)[:, k], rtol=1e-5, atol=1e-6)
        (grad,) = torch.autograd.grad(q[:, k].sum(), own, retain_graph=True)
        for j in range(3):
            assert (grad[:, j].abs().sum() > 0) == (j == k), (k, j)


def test_the_actor_gradient_is_the_sum_of_every_agent_s_own_term():
    # The batched actor loss against its definition, one joint action per agent (K copies): same gradient.
    group, now, _, _ = _tiny_group_and_batch()
    params = list(group.actor.parameters())
    mu = group.actor(now["obs"])
    batched = -group.critic.own_action_values(now["state"], now["actions"], mu).mean()
    copies = []
    for k in range(group.num_agents):
        joint = now["actions"].clone()
        joint[:, k] = mu[:, k]
        copies.append(group.critic(now["state"], joint)[:, k])
    by_copies = -torch.stack(copies, dim=-1).mean()
    grads = torch.autograd.grad(batched, params, retain_graph=True)  # mu's graph serves both
    for a, b in zip(grads, torch.autograd.grad(by_copies, params), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


def test_the_noise_decays_linearly_then_stays_and_acts_with_that_spread():
    cfg = MaddpgConfig()
    assert [cfg.noise_std(e) for e in (0, 100, 200, 1000)] == pytest.approx([0.3, 0.175, 0.05, 0.05])
    assert MaddpgConfig(noise_decay_episodes=0).noise_std(0) == 0.05
    group = MaddpgGroup(4, 3, 6, 2, (8,), cfg)
    group.noise_std.fill_(0.1)
    obs = torch.zeros(20000, 2, 4)
    actions, mean = group.act(obs)
    assert (actions - mean).std().item() == pytest.approx(0.1, rel=0.03)  # the mean is 0.5: no clipping at 0.1
    deterministic, _ = group.act(obs, deterministic=True)
    assert torch.equal(deterministic, mean)


def test_each_iteration_explores_with_the_schedule_s_noise():
    config = tiny_config(6, "--set", "maddpg.noise_decay_episodes=4")
    core = MecCore(config.env, config.n_envs)
    learner = MaddpgLearner(config, core.layout)
    for iteration, sigma in enumerate((0.3, 0.175, 0.05)):  # after 0, 2 and 4 episodes
        learner.iteration(core, iteration, seed=iteration)
        assert learner.ue.noise_std.item() == learner.uav.noise_std.item() == pytest.approx(sigma)
    core.close()


@given(
    arrays(np.float32, (5, 3, 4), elements=st.floats(-1e4, 1e4, width=32)),
    st.floats(0.0, 1.0),
    st.booleans(),
)
def test_actions_stay_in_the_box(obs, noise, deterministic):
    torch.manual_seed(0)
    group = MaddpgGroup(4, 3, 6, 3, (8,), MaddpgConfig())
    with torch.no_grad():  # a far-from-initial actor, whose outputs saturate
        group.actor.head.weight.mul_(1e3)
    group.noise_std.fill_(noise)
    actions, _ = group.act(torch.from_numpy(obs), deterministic)
    assert torch.isfinite(actions).all() and actions.min() >= 0.0 and actions.max() <= 1.0


def test_the_buffer_samples_stored_episodes_only_and_their_next_slots():
    buffer = ReplayBuffer(capacity=3, slots=4, fields={"x": (1,)})

    def write(episodes):  # value 100 episode + slot
        buffer.begin(len(episodes))
        for t in range(4):
            buffer.store(t, x=torch.tensor([[100.0 * e + t] for e in episodes]))
        buffer.end()

    def sampled_episodes():
        torch.manual_seed(0)
        batch = buffer.sample(2000)
        x, following = batch.now["x"][:, 0], batch.next["x"][:, 0]
        slot = x % 100
        assert torch.equal(batch.done, (slot == 3).float())
        assert torch.equal(following, torch.where(slot == 3, x, x + 1))  # the next slot, same episode
        return set((x // 100).int().tolist())

    write([0, 1])
    assert len(buffer) == 8 and sampled_episodes() == {0, 1}  # not the empty third row
    write([2, 3])  # the ring: episode 3 overwrites episode 0
    assert len(buffer) == 12 and sampled_episodes() == {1, 2, 3}
    state = buffer.state_dict()
    other = ReplayBuffer(capacity=3, slots=4, fields={"x": (1,)})
    other.load_state_dict(state)
    assert torch.equal(other.data["x"], buffer.data["x"]) and len(other) == 12
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(capacity=4, slots=4, fields={"x": (1,)}).load_state_dict(state)


def test_stored_transitions_are_the_environment_s():
    # An iteration fills the buffer; the same worlds replayed with the stored actions show the stored
    # observations, states and (clipped) rewards at every slot, and a sample's next slot is the next one seen.
    config = tiny_config(2)
    core = MecCore(config.env, config.n_envs)
    learner = MaddpgLearner(config, core.layout)
    learner.iteration(core, 0, seed=11)
    core.close()
    data = learner.buffer.data
    replay = MecCore(config.env, config.n_envs)
    replay.reset(11)
    seen = {"ue_obs": [], "uav_obs": [], "ue_state": [], "uav_state": []}
    clip = config.maddpg.reward_clip
    for t in range(learner.buffer.slots):
        seen["ue_obs"].append(torch.from_numpy(replay.ue_observations()))
        seen["ue_state"].append(torch.from_numpy(replay.state()))
        replay.act_ues(data["ue_actions"][:2, t].numpy())
        seen["uav_obs"].append(torch.from_numpy(replay.uav_observations()))
        seen["uav_state"].append(torch.from_numpy(replay.state()))
        result = replay.act_uavs(data["uav_actions"][:2, t].numpy())
        for name in seen:
            assert torch.equal(data[name][:2, t], seen[name][t]), (name, t)
        for group, rewards in (("ue", result.ue_reward), ("uav", result.uav_reward)):
            clipped = torch.from_numpy(np.clip(rewards, -clip, clip).astype(np.float32))
            assert torch.equal(data[f"{group}_rewards"][:2, t], clipped), (group, t)
    replay.close()
    batch = learner.buffer.sample(64)
    for i in range(64):
        e, t = int(batch.episode[i]), int(batch.slot[i])
        following = min(t + 1, learner.buffer.slots - 1)
        for name in seen:
            assert torch.equal(batch.next[name][i], seen[name][following][e]), (name, e, t)


def _tiny_group_and_batch(batch=32, agents=3):
    torch.manual_seed(2)
    group = MaddpgGroup(4, 2, 5, agents, (16,), MaddpgConfig(critic_hidden=(16, 16)))
    now = {
        "state": torch.randn(batch, 5),
        "obs": torch.randn(batch, agents, 4),
        "actions": torch.rand(batch, agents, 2),
        "rewards": torch.randn(batch, agents),
    }
    nxt = {"state": torch.randn(batch, 5), "obs": torch.randn(batch, agents, 4)}
    return group, now, nxt, (torch.arange(batch) % 4 == 3).float()


def test_critic_and_actor_learn_a_bandit():
    # One-step episodes (done everywhere): Q_k(s, a) = r_k = sign_k . a_k, each agent rewarded for its own
    # action alone and each wanting another corner of the box. The critic must fit it from uniform
    # (off-policy) actions, and the shared actor (the agents' one-hot ids are their observations) send every
    # agent to its own corner.
    torch.manual_seed(3)
    agents, batch = 3, 128
    sign = torch.tensor([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    cfg = MaddpgConfig(reward_clip=2.0, gamma=0.5, learning_rate=1e-3, critic_hidden=(32, 32))
    group = MaddpgGroup(agents, 2, 4, agents, (16,), cfg)
    state = torch.zeros(batch, 4)
    obs = torch.eye(agents).expand(batch, agents, agents)
    for _ in range(300):  # measured: the actor within 0.05 of its corners for seeds 3-6
        actions = torch.rand(batch, agents, 2)
        now = {"state": state, "obs": obs, "actions": actions, "rewards": (actions * sign).sum(-1)}
        stats = group.update(now, {"state": state, "obs": obs}, torch.ones(batch))
    assert stats["value_loss"] < 0.002  # reward units squared: the rewards spread over [-1, 2]
    probe = torch.rand(512, agents, 2)
    with torch.no_grad():
        fitted = group.critic(torch.zeros(512, 4), probe) * cfg.value_scale
    assert (fitted - (probe * sign).sum(-1)).abs().max() < 0.3
    acted, _ = group.act(torch.eye(agents), deterministic=True)
    assert torch.allclose(acted, (sign > 0).float(), atol=0.1), acted
