"""The critic's persistent state columns and the advantage options (rl.mappo.CriticState, AdvantageKind): the
columns by hand, a critic that cannot see what changes every slot, the immediate advantage by hand, and the UAV
update whose CPU components get their own advantage (a zero one leaves their head untouched while the
acceleration's moves)."""

from __future__ import annotations

import pytest
import torch

from mec.spaces import Layout
from rl.config import TrainConfig
from rl.distributions import PolicyDistribution
from rl.mappo import AdvantageKind, CriticState, GroupBatch, MappoConfig, MappoGroup
from rl.trainer import build_groups, immediate_advantages


def test_the_persistent_columns_by_hand():
    # K = 2, M = 1, Z = 1: UE xy 0-3 | task sizes 4-5 | types 6-7 | association 8-9 | rho 10-11 |
    # UAV xy 12-13 | UAV velocity 14-15 | slot 16
    layout = Layout(2, 1, 1)
    assert layout.state_dim == 17
    assert layout.persistent_state_columns() == [0, 1, 2, 3, 12, 13, 14, 15, 16]


def test_a_persistent_critic_does_not_see_the_slots_tasks_and_decisions():
    layout = Layout(4, 2, 3)
    config = MappoConfig(critic_state=CriticState.PERSISTENT)
    group = MappoGroup(
        layout.uav_obs_dim,
        layout.uav_action_dim,
        layout.state_dim,
        2,
        (16,),
        PolicyDistribution.BETA,
        config,
        critic_columns=layout.persistent_state_columns(),
    )
    state = torch.rand(5, layout.state_dim)
    changed = state.clone()
    kept = layout.persistent_state_columns()
    drawn = [c for c in range(layout.state_dim) if c not in kept]
    changed[:, drawn] = torch.rand(5, len(drawn))
    assert torch.equal(group.values(state), group.values(changed))
    moved = state.clone()
    moved[:, kept[0]] += 0.5  # a UE position
    assert not torch.equal(group.values(state), group.values(moved))


def test_the_immediate_advantage_by_hand():
    rewards = torch.tensor([[[1.0, -2.0]], [[3.0, -4.0]]])  # (T = 2, B = 1, n = 2)
    assert immediate_advantages(rewards).tolist() == [[[-1.0, 1.0]], [[1.0, -1.0]]]


def test_the_trainer_builds_what_the_options_say():
    mappo = MappoConfig(
        critic_state=CriticState.PERSISTENT,
        uav_cpu_advantage=AdvantageKind.IMMEDIATE,
        ue_advantage=AdvantageKind.IMMEDIATE,
    )
    config = TrainConfig(mappo=mappo)
    layout = Layout.of(config.env.params)
    ue, uav = build_groups(config, layout)
    columns = len(layout.persistent_state_columns())
    first = next(m for m in ue.critic.trunk.modules() if isinstance(m, torch.nn.Linear))
    assert first.in_features == columns
    assert uav.split_at == Layout.UAV_CPU_FROM and ue.split_at is None
    gae = MappoConfig(ue_advantage=AdvantageKind.GAE, uav_cpu_advantage=AdvantageKind.GAE)
    _, gae_uav = build_groups(TrainConfig(mappo=gae), layout)
    assert gae_uav.split_at is None


def uav_batch(group: MappoGroup, obs_dim: int, n: int, adv: torch.Tensor, adv_cpu: torch.Tensor) -> GroupBatch:
    obs = torch.rand(n, obs_dim)
    with torch.no_grad():
        actions, logp = group.act(obs)
    state = torch.rand(n, 7)
    return GroupBatch(obs, actions, logp, adv, state, torch.zeros(n, 1), torch.zeros(n, 1), adv_cpu)


@pytest.mark.parametrize("distribution", list(PolicyDistribution))
def test_a_zero_cpu_advantage_leaves_the_cpu_head_alone_and_moves_the_accelerations(distribution):
    torch.manual_seed(0)
    action_dim, obs_dim, split = 6, 5, 2
    config = MappoConfig(entropy_coef=0.0, epochs=2, minibatches=2)
    group = MappoGroup(obs_dim, action_dim, 7, 1, (8,), distribution, config, split_at=split)
    head = group.actor.head.linear
    rows_cpu = [d for d in range(action_dim) if d >= split]
    if distribution is PolicyDistribution.BETA:  # alpha's rows, then beta's
        rows_cpu = rows_cpu + [action_dim + d for d in rows_cpu]
    rows_motion = [r for r in range(head.out_features) if r not in rows_cpu]
    before = head.weight.detach().clone()
    n = 64
    batch = uav_batch(group, obs_dim, n, torch.randn(n), torch.zeros(n))
    group.update(batch, generator=torch.Generator().manual_seed(0))
    after = head.weight.detach()
    assert torch.equal(after[rows_cpu], before[rows_cpu])
    assert not torch.allclose(after[rows_motion], before[rows_motion])


def test_a_split_group_refuses_a_batch_without_the_second_advantage():
    group = MappoGroup(5, 6, 7, 1, (8,), PolicyDistribution.BETA, MappoConfig(), split_at=2)
    batch = uav_batch(group, 5, 8, torch.randn(8), torch.randn(8))
    with pytest.raises(ValueError, match="advantages_split"):
        group.update(
            GroupBatch(
                *[
                    getattr(batch, f)
                    for f in ("obs", "actions", "logp", "advantages", "state", "values_norm", "returns")
                ]
            )
        )
    with pytest.raises(ValueError, match="split_at = 6"):
        MappoGroup(5, 6, 7, 1, (8,), PolicyDistribution.BETA, MappoConfig(), split_at=6)


def test_the_options_are_named_in_their_errors():
    for field in ("critic_state", "ue_advantage", "uav_cpu_advantage"):
        with pytest.raises(ValueError, match=field):
            MappoConfig(**{field: "sometimes"})
