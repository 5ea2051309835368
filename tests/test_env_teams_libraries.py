"""teams_v0 in the MARL libraries, as it is (docs/model.md §5): TorchRL with a group per team across
eliminations, RLlib's multi-agent PPO with one policy per team (the ``rllib`` extra, not in ``test``),
Tianshou through the AEC form, and SuperSuit's wrappers with Stable-Baselines3. Each test is an example of
docs/teams.md, a tiny run, and skips when its library is missing.

Agents leave the env when they are eliminated. TorchRL and RLlib take that as it is; Tianshou's PettingZooEnv
and SuperSuit's vector envs need every agent until the episode's end, which SuperSuit's ``black_death_v3``
gives (zero observations and rewards for an eliminated agent), but SuperSuit 3.11's never ends an episode:
its done test is ``(terminations & truncations).all()``, where ``|`` is meant (SuperSuit issue 254, fixed by
pull request 265 after 3.11), so the first episode end goes unnoticed and the next step steps a finished env.
:class:`BlackDeath` below is the workaround, the wrapper with that test fixed."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.wrappers import BaseParallelWrapper
from test_env_teams import TRIGGER_HAPPY, chase_or_wander

from duel2d import DuelConfig, Outcome, TeamLayout, teams_v0

# Ten steps from the spawns, over 12 m apart: no one can fire, every episode is truncated after 10 steps.
TEN_STEPS = DuelConfig(max_cycles=10)


class BlackDeath(BaseParallelWrapper):
    """SuperSuit's ``black_death_v3`` with its episode end fixed: an eliminated agent stays in ``agents``,
    observing zeros with reward 0 (and empty infos), until the env's episode ends, which it reports to every
    agent as the env does (each agent's own flags, terminated for those already out)."""

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        self.agents = self.env.agents[:]
        return observations, infos

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(
            {agent: actions[agent] for agent in self.env.agents})
        over = not self.env.agents
        out = ({a: observations.get(a, np.zeros_like(self.observation_space(a).low)) for a in self.agents},
               {a: rewards.get(a, 0.0) for a in self.agents},
               {a: over and terminations.get(a, True) for a in self.agents},
               {a: over and truncations.get(a, False) for a in self.agents},
               {a: infos.get(a, {}) for a in self.agents})
        if over:
            self.agents = []
        return out


# --- TorchRL: a group per team, rollouts across eliminations ------------------------------------------------

def test_torchrl_groups_by_team_and_rolls_out_across_eliminations():
    pytest.importorskip("tensordict")
    torchrl_envs = pytest.importorskip("torchrl.envs")
    import warnings

    import torch
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested using version")
        # use_mask: agents leave; done_on_any=False: the episode ends when every agent is done, not at a hit.
        env = torchrl_envs.PettingZooWrapper(env=teams_v0.parallel_env(team_size=2, config=TRIGGER_HAPPY), seed=0,
                                             group_map={"a": ["a_0", "a_1"], "b": ["b_0", "b_1"]}, use_mask=True,
                                             done_on_any=False, return_state=True)
    check_env_specs(env)
    layout, rng = TeamLayout(2), np.random.default_rng(0)

    def policy(td):
        # Team a flies at its nearest opponents, team b at random, so that team b members are eliminated.
        seen = torch.cat([td["a", "observation"], td["b", "observation"]]).numpy()
        u = torch.as_tensor(chase_or_wander(layout, seen, rng, "a"), dtype=torch.float32)
        td["a", "action"], td["b", "action"] = u[:2], u[2:]
        return td

    rollout = env.rollout(1500, policy, break_when_any_done=False)
    done = rollout["next", "done"].reshape(-1)
    mask = torch.cat([rollout["next", "a", "mask"], rollout["next", "b", "mask"]], dim=1)  # in play after the step
    agent_done = torch.cat([rollout["next", "a", "done"], rollout["next", "b", "done"]], dim=1)[..., 0]
    assert rollout["next", "state"].shape == (1500, layout.state_dim)
    assert done.sum() >= 5
    hit_mid_episode = agent_done.any(dim=1) & ~done
    assert hit_mid_episode.sum() > 0  # eliminations that did not end the episode
    # An agent out before a step gets reward 0 and stays masked until the episode ends.
    out_before = torch.cat([rollout["a", "mask"], rollout["b", "mask"]], dim=1) == 0
    rewards = torch.cat([rollout["next", "a", "reward"], rollout["next", "b", "reward"]], dim=1)[..., 0]
    assert out_before.any() and (rewards[out_before] == 0).all() and not mask[out_before].any()
    # After an episode's end every agent is back in play.
    assert torch.cat([rollout["a", "mask"], rollout["b", "mask"]], dim=1)[1:][done[:-1]].all()
    outcome = torch.cat([rollout["next", "a", "info", "outcome"], rollout["next", "b", "info", "outcome"]], dim=1)
    in_play = ~out_before
    assert set(outcome[done][in_play[done]].long().tolist()) <= {int(Outcome.WIN), int(Outcome.LOSS),
                                                                  int(Outcome.DRAW)}
    assert (outcome[done][:, :2].long() == int(Outcome.WIN)).any()  # the chasing team wins some


# --- RLlib: multi-agent PPO, one policy per team ---------------------------------------------------------------

def test_rllib_multi_agent_ppo_with_one_policy_per_team(ray_local, one_torch_thread):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    register_env("duel2d-teams", lambda _: ParallelPettingZooEnv(teams_v0.parallel_env(team_size=2, config=TEN_STEPS)))
    config = (PPOConfig().environment("duel2d-teams").env_runners(num_env_runners=0)
              .multi_agent(policies={"a", "b"}, policy_mapping_fn=lambda agent_id, episode, **kwargs: agent_id[0])
              .training(train_batch_size_per_learner=80, minibatch_size=40, num_epochs=1)
              .rl_module(model_config={"fcnet_hiddens": [16]}).debugging(seed=0))
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    runners = result["env_runners"]
    assert runners["num_episodes"] >= 80 // TEN_STEPS.max_cycles
    assert set(runners["agent_episode_returns_mean"]) == {"a_0", "a_1", "b_0", "b_1"}
    assert {"a", "b"} <= set(result["learners"])  # one PPO module per team was updated


# --- Tianshou: through the AEC form -----------------------------------------------------------------------------

def play_tianshou_episode(env, seed):
    """Seeded random actions through Tianshou's PettingZooEnv until it reports the episode done: the agents
    still in play in teams_v0 then, and the fewest that were in play on the way."""
    observation, _ = env.reset(seed=seed)
    rng, inner = np.random.default_rng(seed), env.env
    teams, fewest = inner.unwrapped, 4
    while True:
        agent = observation["agent_id"]
        dead = inner.terminations[agent] or inner.truncations[agent]
        observation, _, terminated, truncated, _ = env.step(None if dead else rng.uniform(-2, 2, 2))
        if terminated or truncated:
            return teams.agents, fewest
        fewest = min(fewest, len(teams.agents))


def test_tianshou_ends_its_episode_at_the_first_elimination_unless_eliminated_agents_stay():
    tianshou_env = pytest.importorskip("tianshou.env")
    # Tianshou's step reports the selected agent's flags: after a hit, the eliminated agent's dead step.
    in_play, _ = play_tianshou_episode(tianshou_env.PettingZooEnv(teams_v0.env(team_size=2, config=TRIGGER_HAPPY)), 0)
    assert 0 < len(in_play) < 4  # an agent was hit and the game goes on, but Tianshou's episode is over
    # With the eliminated agents kept (black death), Tianshou's episode is the game's.
    env = tianshou_env.PettingZooEnv(parallel_to_aec(BlackDeath(teams_v0.parallel_env(team_size=2,
                                                                                      config=TRIGGER_HAPPY))))
    episodes = [play_tianshou_episode(env, seed) for seed in range(4)]
    assert all(in_play == [] for in_play, _ in episodes)  # Tianshou's episode ends with the game
    assert min(fewest for _, fewest in episodes) < 4  # after eliminations on the way


def tianshou_ppo(env):
    """One agent's PPO learner, with 16-unit networks (as for duel_v0)."""
    from tianshou.algorithm import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    dim = env.observation_space.shape[0]
    actor = ContinuousActorProbabilistic(preprocess_net=Net(state_shape=dim, hidden_sizes=[16]), action_shape=2,
                                         max_action=float(env.action_space.high[0]))
    critic = ContinuousCritic(preprocess_net=Net(state_shape=dim, hidden_sizes=[16]))
    policy = ProbabilisticActorPolicy(actor=actor, dist_fn=lambda loc_scale: Independent(Normal(*loc_scale), 1),
                                      action_space=env.action_space, action_scaling=False)
    return PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=1e-3))


def test_tianshou_ppo_trains_through_the_aec_form(one_torch_thread):
    pytest.importorskip("tianshou")
    import torch
    from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv
    from tianshou.trainer import OnPolicyTrainerParams

    def make_env():
        return PettingZooEnv(parallel_to_aec(BlackDeath(teams_v0.parallel_env(team_size=2, config=TEN_STEPS))))

    torch.manual_seed(0)
    env = make_env()
    algorithm = MultiAgentOnPolicyAlgorithm(algorithms=[tianshou_ppo(env) for _ in env.agents], env=env)
    training_envs, test_envs = DummyVectorEnv([make_env] * 2), DummyVectorEnv([make_env])
    training_envs.seed(0)
    test_envs.seed(1)
    training = Collector[CollectStats](algorithm, training_envs, VectorReplayBuffer(320, 2))
    test = Collector[CollectStats](algorithm, test_envs)
    before = [p.detach().clone() for p in algorithm.parameters()]
    result = algorithm.run_training(OnPolicyTrainerParams(
        training_collector=training, test_collector=test, max_epochs=1, epoch_num_steps=160,
        collection_step_num_env_steps=80, batch_size=40, test_step_num_episodes=2,
        multi_agent_return_reduction=lambda returns: returns[:, :2].sum(axis=1), verbose=False,
        show_progress=False))  # team a's return
    assert any(not torch.equal(b, p) for b, p in zip(before, algorithm.parameters()))
    assert result.train_step == 160
    stats = test.collect(n_episode=2, reset_before_collect=True)
    assert stats.returns.shape == (2, 4) and np.all(stats.returns != 0.0)  # each agent's own return
    assert stats.lens.tolist() == [4 * TEN_STEPS.max_cycles] * 2  # each agent's turn is one Tianshou step


# --- SuperSuit (+ Stable-Baselines3) --------------------------------------------------------------------------

def test_supersuit_black_death_v3_never_ends_an_episode_and_the_fixed_wrapper_does():
    import supersuit as ss

    def run(wrapped, steps=300):
        vec = ss.pettingzoo_env_to_vec_env_v1(wrapped)
        vec.reset(seed=0)
        rng, ends = np.random.default_rng(0), 0
        for _ in range(steps):
            _, _, terminated, truncated, _ = vec.step(rng.uniform(-2, 2, (4, 2)).astype(np.float32))
            ends += bool((terminated | truncated).all())
        return ends

    short = DuelConfig(max_cycles=20)
    with pytest.raises(ValueError, match="no live agents"):  # the step after the first episode's end
        run(ss.black_death_v3(teams_v0.parallel_env(team_size=2, config=short)))
    assert run(BlackDeath(teams_v0.parallel_env(team_size=2, config=short))) == 300 // short.max_cycles


def test_supersuit_padding_wrappers_and_black_death_keep_every_agent():
    import supersuit as ss

    # Every agent of teams_v0 has the same spaces, so the padding wrappers change nothing.
    env = ss.pad_action_space_v0(ss.pad_observations_v0(teams_v0.parallel_env(team_size=2, config=TRIGGER_HAPPY)))
    env = BlackDeath(env)
    observations, _ = env.reset(seed=3)
    assert all(o.shape == (TeamLayout(2).obs_dim,) for o in observations.values())
    rng, layout, zero_rows = np.random.default_rng(3), TeamLayout(2), 0
    for _ in range(2000):
        if not env.agents:
            observations, _ = env.reset()
        seen = np.stack([observations[a] for a in env.possible_agents])
        u = chase_or_wander(layout, seen, rng, "a")
        observations, rewards, terminated, truncated, _ = env.step(dict(zip(env.possible_agents, u)))
        assert set(observations) == set(env.possible_agents)
        out = [a for a in env.possible_agents if not observations[a].any()]
        zero_rows += len(out)
        assert all(rewards[a] == 0.0 for a in out)
    assert zero_rows > 0


def test_stable_baselines3_ppo_trains_on_the_black_death_vector_env(one_torch_thread):
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    vec = ss.pettingzoo_env_to_vec_env_v1(BlackDeath(teams_v0.parallel_env(team_size=2, config=TRIGGER_HAPPY)))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=0)  # SuperSuit's ConcatVecEnv has no seed() (as for duel_v0, tests/test_env_interop.py)
    set_random_seed(0)
    assert vec.num_envs == 8  # 2 copies x 4 agents, one shared policy
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, policy_kwargs={"net_arch": [16]},
                device="cpu", verbose=0)
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    vec.close()
