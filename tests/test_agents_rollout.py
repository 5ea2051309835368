"""The networks and the rollout buffer of docs/model.md §2: Gaussian actor, raw actions, final observations."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch.distributions import Normal

from agents.networks import Actor, Critic
from agents.rollout import RolloutCollector
from agents.runaxis import RunAxis
from agents.stacked import StackedActor
from duel2d import DuelConfig, DuelVectorEnv
from duel2d.scripted import make_policy


def test_networks_are_five_hidden_layers_of_128_relu():
    actor, critic = Actor(28, 2), Critic(28)
    for net, out in ((actor.net, 4), (critic.net, 1)):
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        assert [(m.in_features, m.out_features) for m in linears] == [(28, 128)] + [(128, 128)] * 4 + [(128, out)]
        assert sum(isinstance(m, torch.nn.ReLU) for m in net) == 5
    assert critic(torch.zeros(7, 28)).shape == (7,)
    assert Actor(**actor.layout()).layout() == actor.layout()


def test_log_prob_and_entropy_match_torch_distributions():
    torch.manual_seed(0)
    actor = Actor(28, 2)
    obs, actions = torch.randn(64, 28), torch.randn(64, 2) * 3
    mean, log_std = actor(obs)
    reference = Normal(mean, log_std.exp())
    logprob, entropy = actor.log_prob_entropy(obs, actions)
    assert torch.allclose(logprob, reference.log_prob(actions).sum(-1), atol=1e-5)
    assert torch.allclose(entropy, reference.entropy().sum(-1), atol=1e-5)
    sampled, sampled_logprob = actor.sample(obs, torch.Generator().manual_seed(1))
    assert torch.allclose(sampled_logprob, reference.log_prob(sampled).sum(-1), atol=1e-5)


def test_log_std_is_clamped_to_spec_range():
    actor = Actor(28, 2)
    last = actor.net[-1]
    with torch.no_grad():
        last.bias[2:] = 10.0
        assert torch.allclose(actor(torch.zeros(3, 28))[1], torch.tensor(0.5))
        last.bias[2:] = -10.0
        assert torch.allclose(actor(torch.zeros(3, 28))[1], torch.tensor(-5.0))


def test_sampled_actions_are_raw_and_unclipped():
    actor = Actor(28, 2)
    with torch.no_grad():
        actor.net[-1].bias[2:] = 0.5  # std = e^0.5 ~ 1.65: many samples leave [-2, 2]
    action, _ = actor.sample(torch.zeros(4000, 28), torch.Generator().manual_seed(0))
    assert action.abs().max() > 2.0


def test_rollout_stores_final_observations_and_flags():
    # A 5-step time limit makes every arena truncate at t = 4 and t = 9 (termination from
    # spawn, > 12 m apart, is impossible in 5 steps at 2 m/s).
    config = DuelConfig(max_cycles=5)
    env = DuelVectorEnv(3, config, seed=7)
    collector = RolloutCollector(env, [make_policy("stationary", 0)], num_steps=12)
    torch.manual_seed(0)
    actor = Actor(28, 2)
    stacked = StackedActor.from_actors([actor])
    cohort = collector.collect(stacked, RunAxis([0]))
    assert cohort.obs.shape == (1, 12, 3, 28) and cohort.next_obs.shape == (1, 12, 3, 28)
    batch = SimpleNamespace(**{k: getattr(cohort, k)[0] for k in ("obs", "actions", "logprobs", "rewards", "terminated",
                                                               "truncated", "next_obs", "episodes_per_step",
                                                               "outcomes", "lengths")})
    assert batch.terminated.sum() == 0
    expected_trunc = torch.zeros(12, 3)
    expected_trunc[[4, 9]] = 1.0
    assert torch.equal(batch.truncated, expected_trunc)
    assert batch.episodes_per_step.tolist() == [0, 0, 0, 0, 3, 0, 0, 0, 0, 3, 0, 0]
    assert batch.lengths.tolist() == [5] * 6 and batch.outcomes.tolist() == [0] * 6
    for t in range(11):
        if t in (4, 9):
            # The next observation is the episode's last, not the new episode's first (at rest).
            assert not torch.equal(batch.next_obs[t], batch.obs[t + 1])
            assert torch.all(batch.obs[t + 1][:, 2:4] == 0) and torch.any(batch.next_obs[t][:, 2:4] != 0)
        else:
            assert torch.equal(batch.next_obs[t], batch.obs[t + 1])
    # Replaying the stored actions on a twin env gives the stored rewards and final observations.
    twin = DuelVectorEnv(3, config, seed=7)
    twin.reset()
    for t in range(12):
        joint = np.zeros((3, 2, 2), dtype=np.float32)
        joint[:, 0] = batch.actions[t].numpy()
        obs, reward, _, truncated, info = twin.step(joint)
        assert np.allclose(reward[:, 0], batch.rewards[t].numpy(), atol=1e-6)
        reached = np.where(truncated[:, None], info["final_observation"][:, 0], obs[:, 0])
        assert np.array_equal(reached, batch.next_obs[t].numpy())
    # The log-probabilities are those of the stored raw actions under the acting policy.
    logprob, _ = actor.log_prob_entropy(batch.obs, batch.actions)
    assert torch.allclose(logprob, batch.logprobs, atol=1e-5)


def test_collector_state_round_trip_continues_exactly():
    config = DuelConfig(max_cycles=40)  # episodes end inside the rollouts
    a = RolloutCollector(DuelVectorEnv(3, config, seed=5), [make_policy("bouncing", 1)], num_steps=50)
    actor = StackedActor.from_actors([Actor(28, 2, hidden_units=16, hidden_layers=1)])
    a.collect(actor, RunAxis([0]))
    state = a.run_state(0)
    b = RolloutCollector(DuelVectorEnv(3, config, seed=99), [make_policy("bouncing", 7)], num_steps=50)
    b.load_run_state(0, state)
    first, second = (c.collect(actor, RunAxis([1])) for c in (a, b))
    for name in ("obs", "actions", "rewards", "terminated", "truncated", "next_obs"):
        assert torch.equal(getattr(first, name), getattr(second, name)), name
    assert first.truncated.sum() > 0


def test_gaussian_log_prob_constant():
    actor = Actor(28, 1)
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    logprob, entropy = actor.log_prob_entropy(torch.zeros(1, 28), torch.zeros(1, 1))
    assert logprob.item() == pytest.approx(-0.5 * math.log(2 * math.pi))
    assert entropy.item() == pytest.approx(0.5 + 0.5 * math.log(2 * math.pi))
