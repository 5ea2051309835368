"""teams_v0 and TeamVectorEnv (docs/model.md §5): the firing and elimination rules on hand-computed cases,
the observation layout, n = 1 against duel_v0, the vector env against the parallel env, PettingZoo's own
tests at n = 1 .. 4, spaces cached by identity, rendering, seeding and pickling.

Placed agents stand still (velocity 0, action 0, so their headings are kept, §1.3). Positions by hand:
the band y in [4.2, 9.8] is clear of both obstacles, and agents parked at the corners (-9, -9) and (9, -9),
heading into the walls, neither see nor are seen by anyone."""

from __future__ import annotations

import functools
import math
import pickle
import sys
import warnings

import numpy as np
import pettingzoo
import pytest
from conftest import expected_shaping
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test, seed_test, state_test

from duel2d import DuelConfig, DuelVectorEnv, Outcome, TeamLayout, TeamVectorEnv, duel_v0, teams_v0
from duel2d.scripted import make_policy
from duel2d.teams_v0 import TeamEnv

WIN = 10.0
TRIGGER_HAPPY = DuelConfig(d_max=9.0, phi_max=50.0, max_cycles=120)
EAST, WEST, NORTH = (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0)
PARK_A, PARK_B = ((-9.0, -9.0), WEST), ((9.0, -9.0), EAST)  # out of everyone's sight
RESULT = {Outcome.WIN: 1, Outcome.LOSS: -1, Outcome.DRAW: 0}  # the vector env's signed team result
INFO_KEYS = {"theta_self", "theta_opp", "distance", "can_fire", "target", "eliminated", "reward_terminal",
             "reward_shaping", "outcome"}


CHASE = make_policy("chase")


def chase_or_wander(layout, observations, rng, chasers):
    """Own-frame actions (..., 2): team ``chasers`` ("a" or "b", one per row of a vector env's arenas) flies
    at its nearest opponent (duel2d's Chase on the 1v1 view of §5.5), the other team at random."""
    wander = rng.uniform(-3.0, 3.0, observations.shape[:-1] + (2,))
    chase = CHASE(layout.duel_observation(observations).reshape(-1, 28)).reshape(wander.shape)
    team_a = np.arange(observations.shape[-2]) < layout.team_size
    return np.where((team_a == (np.asarray(chasers) == "a")[..., None])[..., None], chase, wander)


def place(agents: dict, velocities=None, **overrides):
    """A parallel env reset with every agent placed: {name: ((x, y), heading)}; (env, observations, infos)."""
    env = teams_v0.parallel_env(team_size=len(agents) // 2, **overrides)
    options = {"positions": {a: p for a, (p, _) in agents.items()}, "headings": {a: h for a, (_, h) in agents.items()}}
    if velocities:
        options["velocities"] = velocities
    observations, infos = env.reset(seed=0, options=options)
    return env, observations, infos


def still(env):
    return env.step({agent: np.zeros(2, np.float32) for agent in env.agents})


def shaping(p_self, h_self, p_opp, h_opp):
    """§1.5 by hand from the self's view: cos of each toward the other, and the distance."""
    d = math.dist(p_self, p_opp)
    ux, uy = (p_opp[0] - p_self[0]) / d, (p_opp[1] - p_self[1]) / d
    return expected_shaping(h_self[0] * ux + h_self[1] * uy, -(h_opp[0] * ux + h_opp[1] * uy), d)


# --- firing and elimination (docs/model.md §5.2-5.4), by hand -------------------------------------------

def test_the_nearest_target_is_hit_then_the_last_survivor_ends_the_episode():
    a0, b0, b1 = ((-2.0, 7.0), EAST), ((0.0, 7.0), EAST), ((0.5, 7.5), EAST)
    env, *_ = place({"a_0": a0, "a_1": PARK_A, "b_0": b0, "b_1": b1})
    # Both b's are in a_0's cone (0 and 11.3 degrees) and range (2 and 2.55 m): it fires at the nearer, b_0.
    _, rewards, terminated, truncated, infos = still(env)
    assert infos["a_0"]["can_fire"] and infos["a_0"]["target"] == 0
    assert [infos[a]["eliminated"] for a in ("a_0", "a_1", "b_0", "b_1")] == [False, False, True, False]
    assert terminated == {"a_0": False, "a_1": False, "b_0": True, "b_1": False} and not any(truncated.values())
    assert env.agents == ["a_0", "a_1", "b_1"]
    assert env.world.contacts.bodies[2].space is None  # b_0's body left the space
    assert rewards["a_0"] == pytest.approx(shaping(*a0, *b0), abs=1e-12)   # toward its nearest, b_0
    assert rewards["b_0"] == pytest.approx(-WIN + shaping(*b0, *a0), abs=1e-12)  # the elimination reward
    assert rewards["b_1"] == pytest.approx(shaping(*b1, *a0), abs=1e-12)
    assert rewards["a_1"] == shaping(*PARK_A, *b0) == 0.0  # nearest b_0 (18.36 m, b_1 19.04 m); both look away
    assert {infos[a]["outcome"] for a in infos} == {int(Outcome.NONE)}

    # Next step a_0 fires at b_1, the last of team b: team a wins, and both its members get +10.
    _, rewards, terminated, truncated, infos = still(env)
    assert set(rewards) == {"a_0", "a_1", "b_1"} and infos["a_0"]["target"] == 1
    assert all(terminated.values()) and not any(truncated.values()) and env.agents == []
    assert rewards["a_0"] == pytest.approx(WIN + shaping(*a0, *b1), abs=1e-12)
    assert rewards["a_1"] == pytest.approx(WIN + shaping(*PARK_A, *b1), abs=1e-12)  # now toward b_1
    assert rewards["b_1"] == pytest.approx(-WIN + shaping(*b1, *a0), abs=1e-12)
    assert [infos[a]["outcome"] for a in ("a_0", "a_1", "b_1")] == [Outcome.WIN, Outcome.WIN, Outcome.LOSS]
    assert env.last_outcome == {"a_0": "win", "a_1": "win", "b_0": "lose", "b_1": "lose"}


def test_an_agent_fires_at_the_nearest_opponent_it_can_fire_at_not_the_nearest_one():
    # d_max 9 m: b_0 is nearer (6.80 m, 17.1 degrees) but O1 blocks the line; b_1 (8.14 m, 10.6 degrees) is clear.
    a0, b0, b1 = ((-7.0, 5.0), EAST), ((-0.5, 3.0), EAST), ((1.0, 6.5), EAST)
    env, *_ = place({"a_0": a0, "a_1": PARK_B, "b_0": b0, "b_1": b1}, d_max=9.0)
    _, rewards, terminated, _, infos = still(env)
    assert infos["a_0"]["target"] == 1 and terminated["b_1"] and not terminated["b_0"]
    # The dense reward still looks at the nearest living opponent, b_0.
    assert infos["a_0"]["distance"] == pytest.approx(math.dist(a0[0], b0[0]), abs=1e-12)
    assert rewards["a_0"] == pytest.approx(shaping(*a0, *b0), abs=1e-12)


def test_a_teammate_on_the_line_of_fire_does_not_block_it():
    a0, a1, b0 = ((-2.0, 7.0), EAST), ((-1.0, 7.0), NORTH), ((0.0, 7.0), EAST)
    env, *_ = place({"a_0": a0, "a_1": a1, "b_0": b0, "b_1": PARK_B})
    _, _, terminated, _, infos = still(env)
    assert infos["a_0"]["can_fire"] and infos["a_0"]["target"] == 0 and terminated["b_0"]
    assert not infos["a_1"]["can_fire"]  # 1 m from b_0, but b_0 is 90 degrees off its heading


def test_two_agents_eliminate_each_other_and_the_episode_goes_on():
    a0, b0 = ((-2.0, 7.0), EAST), ((0.0, 7.0), WEST)
    env, *_ = place({"a_0": a0, "a_1": PARK_A, "b_0": b0, "b_1": PARK_B})
    _, rewards, terminated, truncated, infos = still(env)
    assert terminated == {"a_0": True, "a_1": False, "b_0": True, "b_1": False}
    assert rewards["a_0"] == rewards["b_0"] == -WIN  # r_ang = (1 - 1) / 2 = 0
    assert env.agents == ["a_1", "b_1"] and {i["outcome"] for i in infos.values()} == {int(Outcome.NONE)}


def test_at_n_1_a_mutual_hit_is_duel_v0s_draw():
    a0, b0 = ((-2.0, 7.0), EAST), ((0.0, 7.0), WEST)
    env, *_ = place({"a_0": a0, "b_0": b0})
    _, rewards, terminated, _, infos = still(env)
    assert terminated == {"a_0": True, "b_0": True} and rewards == {"a_0": 0.0, "b_0": 0.0}
    assert infos["a_0"]["outcome"] == infos["b_0"]["outcome"] == Outcome.DRAW
    duel = duel_v0.parallel_env()
    duel.reset(seed=0, options={"positions": {"a": a0[0], "b": b0[0]}, "headings": {"a": EAST, "b": WEST}})
    _, duel_rewards, _, _, duel_infos = duel.step({"a": np.zeros(2), "b": np.zeros(2)})
    assert duel_rewards == {"a": 0.0, "b": 0.0} and duel_infos["a"]["outcome"] == Outcome.DRAW


def test_shots_resolve_together_and_a_team_member_hit_on_the_winning_step_shares_the_win():
    # a_0 hits b_0, b_0 hits a_1 and a_1 hits b_1, all in one step: team b is wiped out, a_0 stays.
    a0, b0, a1, b1 = ((-2.0, 7.0), EAST), ((0.0, 7.0), NORTH), ((0.0, 9.0), EAST), ((2.0, 9.0), NORTH)
    env, *_ = place({"a_0": a0, "a_1": a1, "b_0": b0, "b_1": b1})
    _, rewards, terminated, _, infos = still(env)
    assert [infos[a]["target"] for a in ("a_0", "a_1", "b_0", "b_1")] == [0, 1, 1, -1]
    assert [infos[a]["eliminated"] for a in ("a_0", "a_1", "b_0", "b_1")] == [False, True, True, True]
    assert all(terminated.values()) and env.agents == []
    terminal = {a: infos[a]["reward_terminal"] for a in infos}
    assert terminal == {"a_0": WIN, "a_1": WIN, "b_0": -WIN, "b_1": -WIN}
    assert [infos[a]["outcome"] for a in ("a_0", "a_1", "b_0", "b_1")] == [1, 1, 2, 2]


def test_two_shots_at_one_target_eliminate_it_once():
    a0, a1, b0 = ((-2.0, 7.0), EAST), ((0.0, 5.0), NORTH), ((0.0, 7.0), EAST)
    env, *_ = place({"a_0": a0, "a_1": a1, "b_0": b0, "b_1": PARK_B})
    _, rewards, terminated, _, infos = still(env)
    assert infos["a_0"]["target"] == infos["a_1"]["target"] == 0
    assert terminated == {"a_0": False, "a_1": False, "b_0": True, "b_1": False}
    assert infos["b_0"]["reward_terminal"] == -WIN


def test_both_teams_wiped_out_at_once_is_a_draw():
    env, *_ = place({"a_0": ((-2.0, 7.0), EAST), "b_0": ((0.0, 7.0), WEST),
                     "a_1": ((-2.0, -7.0), EAST), "b_1": ((0.0, -7.0), WEST)})
    _, rewards, terminated, _, infos = still(env)
    assert all(terminated.values()) and set(rewards.values()) == {0.0}
    assert {i["outcome"] for i in infos.values()} == {int(Outcome.DRAW)}
    assert env.last_outcome == dict.fromkeys(env.possible_agents, "draw")


def test_a_hit_at_the_time_limit_is_an_elimination_and_every_agent_is_truncated():
    env, *_ = place({"a_0": ((-2.0, 7.0), EAST), "a_1": PARK_A, "b_0": ((0.0, 7.0), EAST), "b_1": PARK_B},
                    max_cycles=1)
    _, _, terminated, truncated, infos = still(env)
    assert terminated == {"a_0": False, "a_1": False, "b_0": True, "b_1": False}
    assert all(truncated.values())  # all(truncations) marks the episode's end, as RLlib's wrapper reads it
    assert [infos[a]["reward_terminal"] for a in env.possible_agents] == [0.0, 0.0, -WIN, 0.0]
    assert {i["outcome"] for i in infos.values()} == {int(Outcome.DRAW)} and env.agents == []


def test_an_eliminated_agent_leaves_the_space_stays_where_it_was_hit_and_is_back_after_reset():
    env, *_ = place({"a_0": ((-2.0, 7.0), EAST), "a_1": PARK_A, "b_0": ((0.0, 7.0), EAST), "b_1": PARK_B},
                    velocities={"b_0": (1.0, 0.0)})
    observations, *_ = still(env)  # b_0 moved to (0.1, 7) and was hit there
    np.testing.assert_allclose(observations["b_0"][:2], (-0.01, -0.7), atol=1e-7)  # its own last view, b's frame
    hit_at = env.world.positions[0, 2].copy()
    for _ in range(3):
        still(env)
    np.testing.assert_array_equal(env.world.positions[0, 2], hit_at)
    assert len(env.world.space.bodies) == 3
    env.reset(seed=1)
    assert len(env.world.space.bodies) == 4 and env.agents == env.possible_agents


# --- observations and state (docs/model.md §5.5-5.6), by hand ---------------------------------------------

def entry(p, h, alive=1.0, sign=1.0):
    return [sign * p[0] / 10, sign * p[1] / 10, 0.0, 0.0, sign * h[0], sign * h[1], alive]


def test_observations_list_teammates_by_index_and_opponents_nearest_first_then_the_eliminated():
    # b_1 is the nearer (1.5 m) but 90 degrees off a_0's heading; b_0 (2.5 m) is in its cone and is hit.
    a0, a1, b0, b1 = ((-2.0, 7.0), EAST), PARK_A, ((0.5, 7.0), EAST), ((-2.0, 5.5), WEST)
    env, observations, _ = place({"a_0": a0, "a_1": a1, "b_0": b0, "b_1": b1})
    layout = TeamLayout(2)
    assert (layout.obs_dim, layout.state_dim) == (43, 44) == (observations["a_0"].shape[0], env.state().shape[0])
    e = list(observations["a_0"][layout.encoding])
    own_a0 = entry(*a0)[:6]
    np.testing.assert_allclose(observations["a_0"], own_a0 + entry(*a1) + entry(*b1) + entry(*b0) + e, atol=1e-7)
    # Team b sees the world rotated by 180 degrees; the symmetric layout gives it the same e.
    own_b1 = entry(*b1, sign=-1.0)[:6]
    expected_b1 = own_b1 + entry(*b0, sign=-1.0) + entry(*a0, sign=-1.0) + entry(*a1, sign=-1.0) + e
    np.testing.assert_allclose(observations["b_1"], expected_b1, atol=1e-7)

    observations, *_ = still(env)  # a_0 hits b_0: still shown where it was hit, its alive flag 0
    np.testing.assert_allclose(observations["a_0"], own_a0 + entry(*a1) + entry(*b1) + entry(*b0, 0.0) + e, atol=1e-7)
    observations, _, terminated, _, infos = still(env)  # no one can fire; b_0 is out: its entries are 0
    assert not any(terminated.values()) and set(observations) == {"a_0", "a_1", "b_1"}
    zeros = [0.0] * 7
    np.testing.assert_allclose(observations["a_0"], own_a0 + entry(*a1) + entry(*b1) + zeros + e, atol=1e-7)
    np.testing.assert_allclose(observations["b_1"], own_b1 + zeros + entry(*a0, sign=-1.0) + entry(*a1, sign=-1.0) + e,
                               atol=1e-7)
    np.testing.assert_allclose(env.state(), entry(*a0) + entry(*a1) + zeros + entry(*b1) + e, atol=1e-7)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_layout_sizes(n):
    layout = TeamLayout(n)
    assert (layout.obs_dim, layout.state_dim) == (14 * n + 15, 14 * n + 16)
    assert layout.opponent(0) == slice(6 + 7 * (n - 1), 13 + 7 * (n - 1)) and layout.encoding.stop == layout.obs_dim


@pytest.mark.parametrize("bad", [0, 5, True, 2.0])
def test_team_size_outside_1_to_4_is_refused(bad):
    with pytest.raises(ValueError, match="team_size must be an integer from 1 to 4"):
        teams_v0.parallel_env(team_size=bad)


# --- n = 1 is duel_v0's game; the vector env is the parallel env's ---------------------------------------

def test_n_1_plays_duel_v0s_game_for_the_same_seeds_and_actions():
    teams, duel = teams_v0.parallel_env(team_size=1, config=TRIGGER_HAPPY), duel_v0.parallel_env(config=TRIGGER_HAPPY)
    observations, _ = teams.reset(seed=5)
    duel_observations, _ = duel.reset(seed=5)
    rng, endings, layout = np.random.default_rng(1), {code: 0 for code in Outcome}, TeamLayout(1)
    for step in range(3000):
        for seat, agent in (("a", "a_0"), ("b", "b_0")):
            # The observation is duel_v0's with the opponent's alive flag inserted at 12.
            np.testing.assert_allclose(np.delete(observations[agent], 12), duel_observations[seat], atol=1e-6)
        if not duel.agents:
            assert not teams.agents
            observations, _ = teams.reset()
            duel_observations, _ = duel.reset()
            continue
        chasers = "ab"[sum(endings.values()) % 2]
        u = chase_or_wander(layout, np.stack([observations["a_0"], observations["b_0"]]), rng, chasers)
        observations, rewards, terminated, truncated, infos = teams.step({"a_0": u[0], "b_0": u[1]})
        duel_observations, duel_rewards, duel_terminated, duel_truncated, duel_infos = duel.step({"a": u[0], "b": u[1]})
        for seat, agent in (("a", "a_0"), ("b", "b_0")):
            assert rewards[agent] == pytest.approx(duel_rewards[seat], abs=1e-12), step
            assert (terminated[agent], truncated[agent]) == (duel_terminated[seat], duel_truncated[seat]), step
            for key in ("outcome", "can_fire", "reward_terminal"):
                assert infos[agent][key] == duel_infos[seat][key], (step, key)
            for key in ("theta_self", "theta_opp", "distance", "reward_shaping"):
                assert infos[agent][key] == pytest.approx(duel_infos[seat][key], abs=1e-9), (step, key)
        endings[Outcome(infos["a_0"]["outcome"])] += not teams.agents
    assert min(endings[Outcome.WIN], endings[Outcome.LOSS], endings[Outcome.DRAW]) > 0, endings


def test_n_1_vector_env_is_duel_vector_env():
    teams, duel = TeamVectorEnv(6, 1, config=TRIGGER_HAPPY, seed=3), DuelVectorEnv(6, config=TRIGGER_HAPPY, seed=3)
    observations, duel_observations = teams.reset()[0], duel.reset()[0]
    rng = np.random.default_rng(2)
    for _ in range(600):
        np.testing.assert_allclose(np.delete(observations, 12, axis=2), duel_observations, atol=1e-6)
        u = rng.uniform(-3.0, 3.0, (6, 2, 2))
        observations, rewards, terminated, truncated, infos = teams.step(u)
        duel_observations, duel_rewards, duel_terminated, duel_truncated, duel_infos = duel.step(u)
        np.testing.assert_allclose(rewards, duel_rewards, atol=1e-12)
        np.testing.assert_array_equal(terminated, np.repeat(duel_terminated[:, None], 2, axis=1))
        np.testing.assert_array_equal(truncated, np.repeat(duel_truncated[:, None], 2, axis=1))
        done = duel_terminated | duel_truncated
        np.testing.assert_array_equal(infos["episode_end"], done)
        np.testing.assert_array_equal(infos["outcome"][done], duel_infos["outcome"][done])
        np.testing.assert_array_equal(infos["episode_length"][done], duel_infos["episode_length"][done])


@pytest.mark.parametrize("n", [2, 3])
def test_vector_env_matches_parallel_env_step_for_step(n):
    arenas, names = 4, teams_v0.parallel_env(team_size=n).possible_agents
    vec = TeamVectorEnv(arenas, n, config=TRIGGER_HAPPY, seed=100)
    vec_observations, _ = vec.reset()
    envs = [teams_v0.parallel_env(team_size=n, config=TRIGGER_HAPPY) for _ in range(arenas)]
    observations = [env.reset(seed=100 + i)[0] for i, env in enumerate(envs)]
    rng, endings, eliminations = np.random.default_rng(0), 0, 0
    for step in range(800):
        for i in range(arenas):
            for k, agent in enumerate(names):
                expected = observations[i].get(agent, np.zeros(vec_observations.shape[2]))  # out of play: 0
                np.testing.assert_array_equal(vec_observations[i, k], expected, err_msg=f"{step} {i} {agent}")
        u = chase_or_wander(TeamLayout(n), vec_observations, rng, np.array(list("abab")))
        u[~vec.world.alive] = np.nan  # the actions of agents out of play are ignored
        vec_observations, vec_rewards, vec_terminated, vec_truncated, infos = vec.step(u)
        for i, env in enumerate(envs):
            observations[i], rewards, terminated, truncated, env_infos = env.step(
                {agent: u[i, k] for k, agent in enumerate(names) if agent in env.agents})
            for k, agent in enumerate(names):
                active = agent in rewards
                assert infos["active"][i, k] == active
                assert vec_rewards[i, k] == (rewards[agent] if active else 0.0)
                assert vec_terminated[i, k] == terminated.get(agent, False)
                assert vec_truncated[i, k] == truncated.get(agent, False)
                if active:
                    np.testing.assert_array_equal(infos["final_observation"][i, k], observations[i][agent])
                    assert infos["eliminated"][i, k] == env_infos[agent]["eliminated"]
                    eliminations += env_infos[agent]["eliminated"]
            assert infos["episode_end"][i] == (not env.agents)
            if not env.agents:
                endings += 1
                for k, agent in enumerate(names):
                    if agent in env_infos:
                        assert infos["outcome"][i, k] == RESULT[Outcome(env_infos[agent]["outcome"])]
                assert infos["episode_length"][i] == env.world.steps[0]
                observations[i], _ = env.reset()
    assert endings >= arenas and eliminations > endings


# --- PettingZoo's own tests at n = 1 .. 4, spaces, seeding and the API ---------------------------------------

@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_pettingzoo_api_tests(n):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo's tests warn where they find something amiss
        parallel_api_test(teams_v0.parallel_env(team_size=n, config=TRIGGER_HAPPY), num_cycles=400)
        api_test(teams_v0.env(team_size=n, config=TRIGGER_HAPPY), num_cycles=400)
        seed_test(functools.partial(teams_v0.env, team_size=n, config=TRIGGER_HAPPY), num_cycles=400)
        state_test(teams_v0.env(team_size=n), teams_v0.parallel_env(team_size=n))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_pettingzoo_render_test_rgb_array_headless(n):
    def env_fn(render_mode=None):  # rgb_array only: "human" would open a window (as for duel_v0)
        env = teams_v0.env(team_size=n, render_mode="rgb_array")
        env.metadata = {**env.metadata, "render_modes": ["rgb_array"]}
        return env

    render_test(env_fn)


def test_pettingzoo_max_cycles_test():
    max_cycles_test(teams_v0)


def test_metadata_and_the_aec_form():
    env = teams_v0.parallel_env(team_size=3)
    assert env.metadata == {"render_modes": ["human", "rgb_array"], "name": "teams_v0", "is_parallelizable": True,
                            "render_fps": 10}
    assert env.possible_agents == ["a_0", "a_1", "a_2", "b_0", "b_1", "b_2"]
    assert isinstance(teams_v0.raw_env(), pettingzoo.AECEnv) and isinstance(teams_v0.env().unwrapped, TeamEnv)
    made = pettingzoo.make("parallel", "duel2d/teams-v0", team_size=3, max_cycles=7)
    assert isinstance(made, TeamEnv) and made.team_size == 3 and made.config.max_cycles == 7
    assert pettingzoo.make("aec", "duel2d/teams-v0").possible_agents == ["a_0", "a_1", "b_0", "b_1"]


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_spaces_are_cached_per_agent_by_identity(n):
    env = teams_v0.parallel_env(team_size=n)
    observation_spaces = [env.observation_space(a) for a in env.possible_agents]
    action_spaces = [env.action_space(a) for a in env.possible_agents]
    assert len({id(s) for s in observation_spaces + action_spaces}) == 4 * n  # one object per agent and kind
    observations, _ = env.reset(seed=0)
    for _ in range(3):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    assert [env.observation_space(a) for a in env.possible_agents] == observation_spaces
    assert all(env.observation_space(a) is s for a, s in zip(env.possible_agents, observation_spaces))
    assert all(env.action_space(a) is s for a, s in zip(env.possible_agents, action_spaces))
    aec = teams_v0.env(team_size=n)
    assert aec.observation_space("a_0") is aec.observation_space("a_0")
    assert observation_spaces[0].shape == (14 * n + 15,) and observation_spaces[0].contains(observations["a_0"])
    with pytest.raises(ValueError, match="unknown agent 'a'"):
        env.observation_space("a")


@pytest.mark.parametrize("n", [1, 3])
def test_seeded_spawns_lie_in_their_teams_boxes_at_rest_facing_the_centre(n):
    env = teams_v0.parallel_env(team_size=n)
    config = env.config
    seen = set()
    for seed in range(20):
        env.reset(seed=seed)
        world = env.world
        for k in range(2 * n):
            xmin, xmax, ymin, ymax = config.spawn_a if k < n else config.spawn_b
            x, y = world.positions[0, k]
            assert xmin <= x <= xmax and ymin <= y <= ymax
            np.testing.assert_allclose(world.headings[0, k], np.array([-x, -y]) / math.hypot(x, y), atol=1e-12)
            seen.add((round(x, 9), round(y, 9)))
        assert not world.velocities.any()
    assert len(seen) == 20 * 2 * n
    first, again = teams_v0.parallel_env(team_size=n).reset(seed=7)[0], env.reset(seed=7)[0]
    assert all(np.array_equal(first[a], again[a]) for a in first)


def test_infos_keep_their_numeric_keys_and_team_rewards_are_shared():
    env, layout = teams_v0.parallel_env(team_size=3, config=TRIGGER_HAPPY), TeamLayout(3)
    observations, infos = env.reset(seed=0)
    rng, endings = np.random.default_rng(0), {code: 0 for code in Outcome}
    for _ in range(2000):
        for info in infos.values():
            assert set(info) == INFO_KEYS
            assert all(isinstance(v, (bool, int, float)) and np.isfinite(v) for v in info.values()), info
        if not env.agents:
            observations, infos = env.reset()
            continue
        seen = np.stack([observations.get(a, np.zeros(layout.obs_dim, np.float32)) for a in env.possible_agents])
        u = chase_or_wander(layout, seen, rng, "ab"[sum(endings.values()) % 2])
        actions = {a: u[k] for k, a in enumerate(env.possible_agents) if a in env.agents}
        observations, rewards, terminated, truncated, infos = env.step(actions)
        codes = {a: Outcome(info["outcome"]) for a, info in infos.items()}
        if env.agents:
            assert set(codes.values()) == {Outcome.NONE}
            assert all(terminated[a] == infos[a]["eliminated"] for a in infos)
            assert all(infos[a]["reward_terminal"] == (-WIN if infos[a]["eliminated"] else 0.0) for a in infos)
            continue
        for team in "ab":  # one outcome per team; ended by eliminations, one terminal reward per team
            members = [a for a in infos if a[0] == team]
            assert len({codes[a] for a in members}) == 1
            if all(terminated.values()):
                assert len({infos[a]["reward_terminal"] for a in members}) == 1
        assert env.last_outcome == {a: codes[next(m for m in infos if m[0] == a[0])].label
                                    for a in env.possible_agents}
        endings[codes[next(iter(codes))]] += 1
    assert min(endings[Outcome.WIN], endings[Outcome.LOSS], endings[Outcome.DRAW]) > 0, endings


def test_actions_of_agents_out_of_play_are_ignored_and_bad_actions_refused():
    env, *_ = place({"a_0": ((-2.0, 7.0), EAST), "a_1": PARK_A, "b_0": ((0.0, 7.0), EAST), "b_1": PARK_B})
    still(env)  # b_0 is hit
    state = env.state()
    with pytest.raises(ValueError, match="missing action for live agent 'b_1'"):
        env.step({"a_0": np.zeros(2), "a_1": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown agent 'c_0'"):
        env.step({**dict.fromkeys(env.agents, np.zeros(2)), "c_0": np.zeros(2)})
    with pytest.raises(ValueError, match="'a_1' is not finite"):
        env.step({"a_0": np.zeros(2), "a_1": np.array([np.nan, 0.0]), "b_1": np.zeros(2)})
    np.testing.assert_array_equal(env.state(), state)  # the refused steps changed nothing
    _, rewards, *_ = env.step({**dict.fromkeys(env.agents, np.zeros(2)), "b_0": np.array([np.nan, np.nan])})
    assert set(rewards) == {"a_0", "a_1", "b_1"}


def test_vector_env_refuses_bad_actions_of_agents_in_play_only():
    vec = TeamVectorEnv(2, 2, seed=0)
    with pytest.raises(ValueError, match="before reset"):
        vec.step(np.zeros((2, 4, 2)))
    vec.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 4, 2\)"):
        vec.step(np.zeros((2, 2, 2)))
    bad = np.zeros((2, 4, 2))
    bad[1, 3, 0] = np.inf
    with pytest.raises(ValueError, match="arena 1, agent 3"):
        vec.step(bad)


def test_pickled_env_continues_identically_after_an_elimination():
    env = teams_v0.parallel_env(team_size=3, config=TRIGGER_HAPPY)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    while len(env.agents) == 6:
        env.step({a: rng.uniform(-2, 2, 2) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    assert len(clone.world.space.bodies) == len(env.world.space.bodies) < 6

    def trace(e):
        r, out = np.random.default_rng(1), []
        for _ in range(300):
            out.append(e.reset()[0] if not e.agents else e.step({a: r.uniform(-2, 2, 2) for a in e.agents})[:2])
        return repr(out)

    assert trace(env) == trace(clone)


# --- rendering -----------------------------------------------------------------------------------------------

def colour_pixels(frame, colour: str) -> int:
    from matplotlib.colors import to_rgb

    return int((frame == np.round(np.array(to_rgb(colour)) * 255)).all(axis=2).sum())


def test_render_draws_each_member_in_its_team_colour_until_it_is_out():
    env, *_ = place({"a_0": ((-2.0, 7.0), EAST), "a_1": PARK_A, "b_0": ((0.0, 7.0), EAST), "b_1": PARK_B},
                    render_mode="rgb_array")
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    colours = {"a_0": "tab:blue", "a_1": "tab:cyan", "b_0": "tab:red", "b_1": "tab:orange"}
    assert all(colour_pixels(frame, c) > 10 for c in colours.values())
    still(env)  # b_0 is hit: drawn where it was hit, with the shot
    shot = env.render()
    assert colour_pixels(shot, "tab:red") > 10 and colour_pixels(shot, "tab:green") > 10
    still(env)
    gone = env.render()
    assert colour_pixels(gone, "tab:red") == 0 and colour_pixels(gone, "tab:blue") > 10
    np.testing.assert_array_equal(env.render("human"), gone)  # a positional mode is ignored (RLlib passes one)
    quiet = teams_v0.parallel_env()
    quiet.reset(seed=0)
    assert quiet.render() is None
    with pytest.raises(ValueError, match="before reset"):
        teams_v0.parallel_env(render_mode="rgb_array").render()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY and WAYLAND_DISPLAY name a Linux display")
def test_human_mode_without_a_display_warns_once_and_plays_on(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = teams_v0.parallel_env(render_mode="human")
        env.reset(seed=0)
        for _ in range(3):
            still(env)
        assert env.render() is None
        env.close()
    assert len(caught) == 1 and "no display" in str(caught[0].message)
