"""A cohort's shared batches (agents/rollout.py, agents/evaluation.py): one DuelVectorEnv holds every
run's arenas, copies of one opponent network act in one forward, evaluations play in one batch;
each run's numbers are those it gets alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.evaluation import evaluate, evaluate_together
from agents.methods import EgoConfig
from agents.networks import Actor, ActorPolicy, act_together, copies_of_one_actor
from agents.rollout import PolicyBlocks, RolloutCollector
from agents.runaxis import RunAxis
from agents.stacked import StackedActor
from duel2d import DuelConfig, DuelVectorEnv
from duel2d.scripted import make_policy

# Long range and a wide cone: episodes end in shots as well as time-outs.
TRIGGER_HAPPY = DuelConfig(d_max=9.0, phi_max=50.0, max_cycles=120)


def wall_bound_actions(rng, n):
    """Own-frame actions (n, 2, 2) past the box [-2, 2]: agents hit walls and obstacles often."""
    return rng.uniform(-3.5, 3.5, (n, 2, 2)).astype(np.float32)


def test_arenas_listed_seeds_play_as_their_own_env():
    seeds = [40, 41, 42, 7, 8, 9]  # two runs' arenas: seeds 40.. and 7..
    together = DuelVectorEnv(6, TRIGGER_HAPPY, seed=seeds)
    parts = [DuelVectorEnv(3, TRIGGER_HAPPY, seed=40), DuelVectorEnv(3, TRIGGER_HAPPY, seed=7)]
    obs = together.reset()[0]
    assert np.array_equal(obs, np.concatenate([p.reset()[0] for p in parts]))
    rng, ended = np.random.default_rng(0), 0
    for _ in range(1500):
        actions = wall_bound_actions(rng, 6)
        out = together.step(actions)
        split = [p.step(actions[3 * k:3 * k + 3]) for k, p in enumerate(parts)]
        for i in range(4):  # observations, rewards, terminated, truncated
            assert np.array_equal(out[i], np.concatenate([s[i] for s in split]))
        assert np.array_equal(out[4]["final_observation"], np.concatenate([s[4]["final_observation"] for s in split]))
        ended += int((out[2] | out[3]).sum())
    assert ended > 30 and together.steps.max() > 0


def test_arena_state_moves_a_run_exactly_into_another_env():
    source = DuelVectorEnv(6, TRIGGER_HAPPY, seed=0)
    source.reset()
    rng = np.random.default_rng(1)
    for _ in range(777):  # mid-episode, with contacts
        source.step(wall_bound_actions(rng, 6))
    target = DuelVectorEnv(3, TRIGGER_HAPPY, seed=123)
    obs = target.reset()[0]
    target.set_arena_state(slice(None), source.arena_state(slice(3, 6)))
    for _ in range(1000):
        actions = wall_bound_actions(rng, 6)
        expected = source.step(actions)
        got = target.step(actions[3:])
        for i in range(4):
            assert np.array_equal(got[i], expected[i][3:])
    with pytest.raises(ValueError, match="holds 3 arenas"):
        target.set_arena_state(slice(0, 2), source.arena_state(slice(0, 3)))
    assert obs.shape == (3, 2, 28)


@pytest.mark.parametrize("seed", [[1, 2], "ab", [1, 2, 3, 4], 1.5])
def test_a_seed_list_must_hold_one_integer_per_arena(seed):
    with pytest.raises((ValueError, TypeError)):
        DuelVectorEnv(3, seed=seed).reset()


def copies(seeds, deterministic=False):
    torch.manual_seed(0)
    actor = Actor(28, 2, hidden_units=32, hidden_layers=2)
    clones = []
    for s in seeds:
        clone = Actor(28, 2, hidden_units=32, hidden_layers=2)
        clone.load_state_dict(actor.state_dict())
        clones.append(ActorPolicy(clone, deterministic=deterministic, seed=s))
    return clones


@pytest.mark.parametrize("deterministic", [False, True])
def test_copies_of_one_actor_act_in_one_forward_as_each_alone(deterministic):
    obs = np.random.default_rng(0).normal(size=(3, 16, 28)).astype(np.float32)
    together, alone = copies([5, 6, 7], deterministic), copies([5, 6, 7], deterministic)
    assert copies_of_one_actor(together)
    for _ in range(3):  # the generators move on exactly as alone
        batched = act_together(together, obs)
        assert np.array_equal(batched, np.stack([p(o) for p, o in zip(alone, obs)]))
    assert deterministic or not np.array_equal(batched[0], batched[1])  # each samples its own noise


def test_only_copies_of_one_network_are_batched():
    policies = copies([0, 1])
    with torch.no_grad():
        policies[1].actor.net[0].bias[0] += 1.0
    assert not copies_of_one_actor(policies)
    assert not copies_of_one_actor(copies([0]) + copies([1], deterministic=True))
    assert not copies_of_one_actor([make_policy("bouncing", 0), make_policy("bouncing", 1)])
    # PolicyBlocks falls back to block-by-block calls, and leaves unlisted blocks at zero.
    blocks = PolicyBlocks(policies, 4)
    obs = np.random.default_rng(1).normal(size=(8, 28)).astype(np.float32)
    twin = copies([0, 1])
    with torch.no_grad():
        twin[1].actor.net[0].bias[0] += 1.0
    actions = blocks(obs, np.array([1]))
    assert np.array_equal(actions[:4], np.zeros((4, 2))) and np.array_equal(actions[4:], twin[1](obs[4:]))


def test_two_runs_in_one_collector_collect_what_each_collects_alone():
    config = DuelConfig(max_cycles=40)  # episodes end inside the rollouts
    opponent = lambda seed: copies([seed])[0]  # noqa: E731  (one network, a sampling seed per run)
    torch.manual_seed(3)
    actors = [Actor(28, 2, hidden_units=16, hidden_layers=1) for _ in range(2)]
    # 4 arenas a run: a forward of 1-3 rows rounds differently from the same rows in a larger batch on
    # some CPUs' sgemm (agents.networks.act_together), and the opponents' forward would differ alone
    both = RolloutCollector(DuelVectorEnv(8, config, seed=[0, 1, 2, 3, 30, 31, 32, 33]), [opponent(4), opponent(5)],
                            50)
    assert both.opponents.batched
    alone = [RolloutCollector(DuelVectorEnv(4, config, seed=s), [opponent(o)], 50) for s, o in ((0, 4), (30, 5))]
    for _ in range(2):
        batch = both.collect(StackedActor.from_actors(actors), RunAxis([8, 9]))
        singles = [c.collect(StackedActor.from_actors([a]), RunAxis([s])) for c, a, s in zip(alone, actors, (8, 9))]
        for name in ("obs", "actions", "rewards", "terminated", "truncated", "next_obs"):
            for r in range(2):
                assert torch.equal(getattr(batch, name)[r], getattr(singles[r], name)[0]), name
        for r in range(2):
            assert np.array_equal(batch.outcomes[r], singles[r].outcomes[0])
    assert batch.truncated.sum() > 0
    # Run 1's state goes on exactly in another collector's run 0.
    moved = RolloutCollector(DuelVectorEnv(4, config, seed=77), [opponent(0)], 50)
    moved.load_run_state(0, both.run_state(1))
    expected = both.collect(StackedActor.from_actors(actors), RunAxis([2, 2]))
    got = moved.collect(StackedActor.from_actors([actors[1]]), RunAxis([2]))
    assert torch.equal(expected.obs[1], got.obs[0]) and torch.equal(expected.rewards[1], got.rewards[0])


@pytest.mark.parametrize("seat", ["a", "b"])
def test_evaluations_played_together_score_as_alone(seat):
    hp = EgoConfig.from_toml(None).train.replace(eval_episodes=8)
    torch.manual_seed(0)
    actors = [Actor(28, 2, hidden_units=16, hidden_layers=1) for _ in range(2)]
    make_opponent = lambda seed: copies([seed])[0]  # noqa: E731
    requests = [(actors[0], 3), (actors[1], 3), (actors[1], 4)]
    together = evaluate_together(requests, make_opponent, hp, TRIGGER_HAPPY, seat)
    alone = [evaluate(actor, make_opponent, index, hp, TRIGGER_HAPPY, seat) for actor, index in requests]
    assert together == alone
    assert together[1] != together[2]  # another index: other arenas and seeds
