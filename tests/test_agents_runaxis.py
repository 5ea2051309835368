"""agents/runaxis.py: the run axis (each run's weights, generator and mask) and method state as (R, ...) rows;
agents/learner.py: one run's whole learner state, found among the learner's attributes."""

from __future__ import annotations

import torch

from agents.config import TrainConfig
from agents.methods import METHODS, EgoConfig, make_learner
from agents.networks import Actor, Critic
from agents.rnd import RunningMeanStd
from agents.runaxis import RunAxis
from agents.vbrs import BetaSchedule
from duel2d.physics import DuelConfig

TINY = TrainConfig(num_envs=2, num_steps=8, minibatch=8, hidden_units=16, hidden_layers=2)


def test_each_run_draws_its_networks_as_a_run_alone_and_nothing_globally():
    torch.manual_seed(123)
    before = torch.get_rng_state()
    axis = RunAxis([4, 9])
    actors = axis.each(lambda: Actor(28, 2, 16, 2))
    critics = axis.each(lambda: Critic(28, 16, 2))
    assert torch.equal(torch.get_rng_state(), before)
    for r, seed in enumerate((4, 9)):
        torch.manual_seed(seed)
        alone = (Actor(28, 2, 16, 2), Critic(28, 16, 2))  # built one after the other, as a single run does
        for ours, theirs in zip((actors[r], critics[r]), alone):
            assert all(torch.equal(a, b) for a, b in zip(ours.state_dict().values(), theirs.state_dict().values()))


def test_a_runs_minibatches_come_from_its_own_generator():
    together = list(RunAxis([3, 5]).minibatches(10, 4, 2))
    alone = list(RunAxis([5]).minibatches(10, 4, 2))
    assert [idx.shape for idx in together] == [(2, 4), (2, 4), (2, 2)] * 2
    assert all(torch.equal(a[1], b[0]) for a, b in zip(together, alone))


def test_method_state_rows_round_trip_and_stopped_runs_keep_theirs():
    axis = RunAxis([0, 1, 2])
    old = RunningMeanStd.start(3, (4,))
    new = old.updated(torch.randn(3, 5, 4, generator=torch.Generator().manual_seed(0)))
    axis.stop(1)
    kept = axis.where_active(new, old)
    for r, source in ((0, new), (1, old), (2, new)):
        assert all(torch.equal(a, b) for a, b in zip(kept.run_rows(r).values(), source.run_rows(r).values()))
    moved = RunningMeanStd.start(2, (4,))
    moved.load_run_rows(1, new.run_rows(2))
    assert torch.equal(moved.mean[1], new.mean[2]) and torch.equal(moved.count[1], new.count[2])
    schedule = BetaSchedule.start(2, 0.001)
    schedule.load_run_rows(0, {"k": 3, "lbar": 0.5, "confidence": 0.6, "target": 0.006, "beta": 0.002})
    assert int(schedule.k[0]) == 3 and float(schedule.beta[0]) == 0.002 and float(schedule.beta[1]) == 0.001


def test_a_learners_run_state_holds_every_network_optimiser_and_method_state():
    config = EgoConfig.from_toml(None)
    expected = {"vbrs": ({"main", "main_opt"}, {"schedule"}),
                "rnd": ({"target", "predictor", "predictor_opt"}, {"obs_rms", "int_returns"})}
    for method in METHODS:
        learner = make_learner(method, TINY, config.method_config(method), RunAxis([0, 1]), DuelConfig())
        state = learner.run_state(1)
        parts, extra = expected.get(method.removesuffix("-fixed"), (set(), set()))
        assert set(state.components) == {"actor", "critic", "actor_opt", "critic_opt"} | parts
        assert set(state.extra) == extra
        other = make_learner(method, TINY, config.method_config(method), RunAxis([5]), DuelConfig())
        other.load_run_state(0, state)
        assert other.run_state(0).actor.keys() == state.actor.keys()
        assert all(torch.equal(a, b) for a, b in zip(other.actor.export(0).state_dict().values(),
                                                     learner.actor.export(1).state_dict().values()))
