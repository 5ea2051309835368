"""duel_v0 in the MARL libraries of docs/libraries.md: Tianshou (the ``test``
extra), RLlib (the ``rllib`` extra, not in ``test``) and AgileRL (its PettingZoo < 1.27 pin cannot
install beside the test extra). Each test is that page's example, a tiny run, and skips when its
library is missing.

The rewards are zero-sum, so every return summed or averaged over the two seats is 0: each test
checks that the library's per-seat returns are nonzero and cancel, and reads one seat's."""

from __future__ import annotations

import numpy as np
import pytest

from duel2d import ACT_DIM, OBS_DIM, DuelConfig, Outcome, duel_v0

# The seats spawn over 16 m apart and fly at most 2 m/s: in 10 steps (1 s) no one can fire, so
# every episode is truncated after exactly 10 steps with a shaping-only, nonzero return.
TEN_STEPS = DuelConfig(max_cycles=10)


# --- Tianshou -------------------------------------------------------------------------------

def tianshou_ppo(env):
    """One seat's PPO learner as in docs/libraries.md, with 16-unit networks."""
    from tianshou.algorithm import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    actor = ContinuousActorProbabilistic(preprocess_net=Net(state_shape=OBS_DIM, hidden_sizes=[16]),
                                         action_shape=ACT_DIM, max_action=float(env.action_space.high[0]))
    critic = ContinuousCritic(preprocess_net=Net(state_shape=OBS_DIM, hidden_sizes=[16]))
    policy = ProbabilisticActorPolicy(actor=actor, dist_fn=lambda loc_scale: Independent(Normal(*loc_scale), 1),
                                      action_space=env.action_space, action_scaling=False)
    return PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=1e-3))


def test_tianshou_wraps_the_aec_form_not_the_parallel_one():
    tianshou_env = pytest.importorskip("tianshou.env")
    with pytest.raises(AttributeError, match="last"):
        tianshou_env.PettingZooEnv(duel_v0.parallel_env())
    env = tianshou_env.PettingZooEnv(duel_v0.env())
    assert env.agents == ["a", "b"]


def test_tianshou_ppo_trains_and_reads_one_seats_return(one_torch_thread):
    pytest.importorskip("tianshou")
    import torch
    from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv
    from tianshou.trainer import OnPolicyTrainerParams

    def make_env():
        return PettingZooEnv(duel_v0.env(config=TEN_STEPS))

    torch.manual_seed(0)
    env = make_env()
    algorithm = MultiAgentOnPolicyAlgorithm(algorithms=[tianshou_ppo(env), tianshou_ppo(env)], env=env)
    training_envs, test_envs = DummyVectorEnv([make_env] * 2), DummyVectorEnv([make_env])
    training_envs.seed(0)
    test_envs.seed(1)
    training = Collector[CollectStats](algorithm, training_envs, VectorReplayBuffer(200, 2))
    test = Collector[CollectStats](algorithm, test_envs)
    before = [p.detach().clone() for p in algorithm.parameters()]
    result = algorithm.run_training(OnPolicyTrainerParams(
        training_collector=training, test_collector=test, max_epochs=1, epoch_num_steps=80,
        collection_step_num_env_steps=40, batch_size=20, test_step_num_episodes=2,
        multi_agent_return_reduction=lambda returns: returns[:, 0], verbose=False, show_progress=False))
    assert any(not torch.equal(b, p) for b, p in zip(before, algorithm.parameters()))
    assert result.train_step == 80
    assert result.best_reward != 0.0  # seat a's mean return; the seats' mean would be 0

    stats = test.collect(n_episode=3, reset_before_collect=True)
    returns = stats.returns  # (episodes, seats)
    assert returns.shape == (3, 2)
    np.testing.assert_array_equal(returns[:, 1], -returns[:, 0])
    assert np.all(returns[:, 0] != 0.0)
    assert stats.returns_stat.mean == 0.0  # Tianshou's own summary averages the seats
    # Each seat's turn is one Tianshou step: 10 env steps are 20.
    assert stats.lens.tolist() == [2 * TEN_STEPS.max_cycles] * 3


# --- RLlib ----------------------------------------------------------------------------------

def test_rllib_ppo_trains_and_reports_per_seat_returns(ray_local, one_torch_thread):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    register_env("duel2d", lambda _: ParallelPettingZooEnv(duel_v0.parallel_env(config=TEN_STEPS)))
    config = (PPOConfig().environment("duel2d").env_runners(num_env_runners=0)
              .multi_agent(policies={"a", "b"}, policy_mapping_fn=lambda agent_id, episode, **kwargs: agent_id)
              .training(train_batch_size_per_learner=80, minibatch_size=40, num_epochs=1)
              .rl_module(model_config={"fcnet_hiddens": [16]}).debugging(seed=0))
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    runners = result["env_runners"]
    assert runners["num_episodes"] == 80 // TEN_STEPS.max_cycles
    assert runners["episode_return_mean"] == 0.0  # the two seats' sum
    seats = runners["agent_episode_returns_mean"]
    assert seats["a"] != 0.0 and seats["b"] == pytest.approx(-seats["a"], abs=1e-12)
    assert {"a", "b"} <= set(result["learners"])  # one PPO module per seat was updated


# --- AgileRL --------------------------------------------------------------------------------

AGILERL_APART = ("AgileRL 2.58 pins PettingZoo < 1.27 and tensordict 0.13, against the test extra's PettingZoo 1.28 "
                 "and TorchRL 0.15: it needs a venv of its own (docs/libraries.md, AgileRL)")


def test_agilerl_ippo_trains_with_per_seat_scores(one_torch_thread):
    pytest.importorskip("agilerl", reason=AGILERL_APART)
    import torch
    from agilerl.algorithms import IPPO
    from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    torch.manual_seed(0)
    vec = AsyncPettingZooVecEnv([lambda: duel_v0.parallel_env(config=TEN_STEPS) for _ in range(2)])
    vec.reset(seed=0)
    agent = IPPO(observation_spaces=[vec.single_observation_space(a) for a in vec.agents],
                 action_spaces=[vec.single_action_space(a) for a in vec.agents], agent_ids=list(vec.agents),
                 net_config={"encoder_config": {"hidden_size": [16]}, "head_config": {"hidden_size": [16]}},
                 learn_step=40, batch_size=20, update_epochs=1)
    before = [p.detach().clone() for p in agent.actors["a"].parameters()]
    # sum_scores=False: AgileRL's default sums the seats' scores, which here is always 0.
    _, fitnesses = train_multi_agent_on_policy(vec, "duel2d", "IPPO", pop=[agent], sum_scores=False, max_steps=80,
                                               evo_steps=40, verbose=False)  # closes vec
    assert agent.steps == 80
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.actors["a"].parameters()))
    (seats,) = fitnesses
    assert seats["a"] != 0.0 and seats["b"] == pytest.approx(-seats["a"], abs=1e-12)


def test_agilerl_async_vector_env_loses_the_final_infos_and_last_outcome_keeps_them():
    pytest.importorskip("agilerl", reason=AGILERL_APART)
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    vec = AsyncPettingZooVecEnv([lambda: duel_v0.parallel_env(config=TEN_STEPS) for _ in range(2)])
    try:
        vec.reset(seed=0)
        assert vec.get_attr("last_outcome") == (None, None)
        for _ in range(TEN_STEPS.max_cycles):
            _, _, _, truncations, infos = vec.step({a: np.zeros((2, 2), np.float32) for a in vec.agents})
        assert truncations["a"].all()
        # The arenas auto-reset inside the step: its infos are reset's, outcome NONE instead of DRAW.
        assert infos["a"]["outcome"].tolist() == [int(Outcome.NONE)] * 2
        assert vec.get_attr("last_outcome") == ({"a": "draw", "b": "draw"},) * 2
    finally:
        vec.close()
