"""The PettingZoo / Gymnasium API of duel_v0: PettingZoo's own test suite, registries, the Ego
view, seeding, pickling and the refusal of bad input (docs/model.md §1, §1.1, §1.6), opponent
files given to the trainers included."""

from __future__ import annotations

import math
import pickle
import re
import subprocess
import sys
import warnings
from pathlib import Path

import cloudpickle
import gymnasium
import numpy as np
import pettingzoo
import pytest
from conftest import FAR, act, place
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test, seed_test, state_test

import duel2d
from agents.methods import TrainError
from agents.networks import Actor
from agents.opponents import opponent_factory
from duel2d import DuelConfig, DuelVectorEnv, EgoEnv, Outcome, duel_v0
from duel2d.duel_v0 import DuelEnv
from duel2d.scripted import make_policy
from league.policy import OpponentFileError, load_opponent, load_opponent_policy, save_policy

REPO = Path(__file__).resolve().parents[1]


def random_actions(rng, scale=3.0):
    """Own-frame actions, some of them outside the box [-2, 2]^2 (they must be clipped)."""
    return {agent: rng.uniform(-scale, scale, 2).astype(np.float32) for agent in ("a", "b")}


def play(env, rng, steps):
    """Step with random actions (resetting without a seed after each episode); the whole trace."""
    trace = []
    for _ in range(steps):
        if not env.agents:
            trace.append(("reset",) + env.reset())
        out = env.step(random_actions(rng))
        trace.append(("step",) + out)
    return trace


def assert_same_trace(t1, t2):
    assert len(t1) == len(t2)
    for e1, e2 in zip(t1, t2):
        assert e1[0] == e2[0]
        for d1, d2 in zip(e1[1:], e2[1:]):
            assert d1.keys() == d2.keys()
            for agent in d1:
                if isinstance(d1[agent], np.ndarray):
                    np.testing.assert_array_equal(d1[agent], d2[agent])
                else:
                    assert d1[agent] == d2[agent]


# --- PettingZoo's own tests --------------------------------------------------------------

def test_parallel_api_test():
    parallel_api_test(duel_v0.parallel_env(), num_cycles=400)


def test_aec_api_test():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="We recommend agents to be named")
        api_test(duel_v0.env(), num_cycles=400)


def test_aec_seed_test():
    seed_test(duel_v0.env, num_cycles=400)


def test_max_cycles_test():
    max_cycles_test(duel_v0)


def test_state_test():
    state_test(duel_v0.env(), duel_v0.parallel_env())


def test_render_test_rgb_array_headless():
    # render_test calls env_fn(render_mode=...) for every mode of metadata["render_modes"],
    # including "human" (a window). Run it headless: always build an rgb_array env and
    # advertise only that mode.
    def env_fn(render_mode=None):
        env = duel_v0.env(render_mode="rgb_array")
        env.metadata = {**env.metadata, "render_modes": ["rgb_array"]}
        return env

    render_test(env_fn)


def test_raw_env_is_the_unwrapped_aec_form():
    raw = duel_v0.raw_env()
    assert isinstance(raw, pettingzoo.AECEnv)
    assert isinstance(raw.unwrapped, DuelEnv)
    assert isinstance(duel_v0.env().unwrapped, DuelEnv)


# --- registries --------------------------------------------------------------------------

def test_pettingzoo_make_parallel():
    env = pettingzoo.make("parallel", "duel2d/duel-v0")
    assert isinstance(env, DuelEnv)
    observations, _ = env.reset(seed=3)
    assert set(observations) == {"a", "b"}
    assert observations["a"].shape == (28,)


def test_pettingzoo_make_aec():
    env = pettingzoo.make("aec", "duel2d/duel-v0")
    assert isinstance(env, pettingzoo.AECEnv)
    env.reset(seed=3)
    assert env.agent_selection == "a"
    env.step(np.zeros(2, np.float32))
    assert env.agent_selection == "b"


def test_pettingzoo_make_passes_max_cycles():
    env = pettingzoo.make("parallel", "duel2d/duel-v0", max_cycles=2)
    env.reset(options={"positions": {"a": FAR["sw"], "b": FAR["ne"]}})
    assert not any(act(env)[3].values())
    assert all(act(env)[3].values())


REGISTRY_SCRIPT = """
import duel2d  # registers duel2d/duel-v0: PettingZoo 1.27's registry reads no entry points
import pettingzoo
env = pettingzoo.make("parallel", "duel2d/duel-v0", max_cycles=7)
observations, _ = env.reset(seed=0)
aec = pettingzoo.make("aec", "duel2d/duel-v0")
aec.reset(seed=0)
print(type(env).__name__, env.config.max_cycles, observations["a"].shape, aec.agent_selection)
"""


def test_pettingzoo_make_in_a_fresh_process_after_importing_duel2d():
    # The recipe of docs/env.md (The registry), in a process where nothing imported duel2d before (as a user's script).
    done = subprocess.run([sys.executable, "-c", REGISTRY_SCRIPT], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["DuelEnv", "7", "(28,)", "a"]


def test_gymnasium_make_ego_with_an_opponent():
    seen = []

    def opponent(observation):
        seen.append(observation)
        return np.array([1.0, 0.0])

    env = gymnasium.make("duel2d/Ego-v0", opponent=opponent)
    observation, info = env.reset(seed=5)
    assert env.observation_space.contains(observation)
    observation, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert isinstance(reward, float) and not terminated and not truncated
    assert len(seen) == 1 and seen[0].shape == (28,)
    # The opponent (seat b) pushed (1, 0) in its own frame: world (-1, 0), seen by a as v_b / v_max.
    np.testing.assert_allclose(observation[8:10], (-0.1 / 2.0, 0.0), atol=1e-7)


# The env checker's warnings that this env draws on purpose, each with why; any other warning fails the check.
CHECKER_WARNINGS_MEANT = (
    # The actions are accelerations in m/s^2 bounded by a_max (docs/model.md §1.1), raw and clipped by the env:
    # scaling them to [-1, 1] is a learner's choice (the advice cites SB3's tips), not the env's.
    r".*For Box action spaces, we recommend using a symmetric and normalized space",
    # An EgoEnv built directly has no registry spec, so the checker cannot rebuild it in each render mode;
    # the render modes are tested on their own (the PettingZoo render test above, tests/test_env_recording.py).
    r".*Not able to test alternative render modes due to the environment not having a spec",
)


@pytest.mark.parametrize("seat", ["a", "b"])
def test_gymnasium_env_checker_passes(seat):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for message in CHECKER_WARNINGS_MEANT:
            warnings.filterwarnings("ignore", message=message, category=UserWarning)
        check_env(EgoEnv(seat=seat).unwrapped)


def test_ego_seat_b_sees_its_own_frame():
    env = EgoEnv(seat="b")
    observation, info = env.reset(seed=0, options={"positions": {"a": (-8.0, -8.0), "b": (7.0, 6.0)}})
    np.testing.assert_allclose(observation[:2], (-0.7, -0.6), atol=1e-7)
    assert set(info) >= {"theta_self", "theta_opp", "distance", "line_of_sight", "can_fire"}


def test_ego_seat_b_gets_seat_b_rewards_and_endings():
    # a faces b at 2 m, b faces away: a wins, so the ego in seat b loses.
    env = EgoEnv(seat="b")
    env.reset(seed=0, options={"positions": {"a": (-8.0, -8.0), "b": (-8.0, -6.0)},
                               "headings": {"a": (0.0, 1.0), "b": (0.0, 1.0)}})
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    shaping_a = 0.02 * 1.0 + 0.03 * math.exp(-1.125) * 1.0   # r_ang = 1, w(2) = exp(-1.125)
    assert reward == pytest.approx(-10.0 - shaping_a, abs=1e-12)
    assert terminated and not truncated and info["outcome"] == Outcome.LOSS


# --- determinism, seeding and pickling --------------------------------------------------

def test_parallel_env_many_episode_determinism():
    # pettingzoo 1.27's parallel_seed_test stops after one step: check whole episodes here.
    traces = []
    for _ in range(2):
        env = duel_v0.parallel_env(max_cycles=60)
        env.reset(seed=11)
        traces.append(play(env, np.random.default_rng(7), 400))
    assert sum(e[0] == "reset" for e in traces[0]) >= 5  # several whole episodes
    assert_same_trace(*traces)


def test_different_seeds_give_different_spawns():
    env = duel_v0.parallel_env()
    obs1, _ = env.reset(seed=1)
    obs2, _ = env.reset(seed=2)
    obs1b, _ = env.reset(seed=1)
    assert not np.array_equal(obs1["a"], obs2["a"])
    np.testing.assert_array_equal(obs1["a"], obs1b["a"])


def test_reset_without_seed_continues_the_seeded_stream():
    env1, env2 = duel_v0.parallel_env(), duel_v0.parallel_env()
    env1.reset(seed=4)
    env2.reset(seed=4)
    for _ in range(3):
        o1, _ = env1.reset()
        o2, _ = env2.reset()
        np.testing.assert_array_equal(o1["a"], o2["a"])
        np.testing.assert_array_equal(o1["b"], o2["b"])


@pytest.mark.parametrize("dumps,loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)],
                         ids=["pickle", "cloudpickle"])
def test_pickled_env_continues_identically(dumps, loads):
    # Mid-episode, a is 0.8 m from the right wall and flying into it at v_max.
    env = duel_v0.parallel_env(max_cycles=80)
    env.reset(seed=21, options={"positions": {"a": (8.6, 0.0), "b": FAR["sw"]}, "velocities": {"a": (2.0, 0.0)}})
    for _ in range(2):
        act(env)
    clone = loads(dumps(env))
    assert clone is not env and clone.world.space is not env.world.space
    # The clone must find the coming wall contact itself: 9.0 -> 9.2 -> 9.4 -> 9.6 -> 9.8 (bounce).
    for _ in range(5):
        for e in (env, clone):
            act(e)
    assert clone.world.positions[0][0] <= 10.0 - 0.2 + 1e-6 and clone.world.velocities[0][0] < 0.0
    t1 = play(env, np.random.default_rng(99), 300)
    t2 = play(clone, np.random.default_rng(99), 300)
    assert_same_trace(t1, t2)
    np.testing.assert_array_equal(env.state(), clone.state())


def test_pickled_env_with_renderer_drops_it_and_still_renders():
    env = duel_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.render(), frame)


# --- state() (docs/model.md §1.6) -----------------------------------------------------------------

def test_state_is_world_frame():
    env, *_ = place({"a": (-8.0, -6.0), "b": (6.0, 8.0)}, velocities={"a": (0.4, 0.0), "b": (0.0, -1.0)},
                    headings={"a": (0.0, 1.0), "b": (1.0, 0.0)})
    state = env.state()
    assert state.shape == (28,) and state.dtype == np.float32
    assert env.state_space.contains(state)
    # positions / 10, velocities / v_max, headings, then e (world frame = seat a's frame).
    expected = [-0.8, -0.6, 0.6, 0.8, 0.2, 0.0, 0.0, -0.5, 0.0, 1.0, 1.0, 0.0]
    np.testing.assert_allclose(state[:12], expected, atol=1e-7)
    e = [-0.5, -0.1, -0.2, 0.4, 0.1, 0.5, -0.4, 0.2, -1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0]
    np.testing.assert_allclose(state[12:], e, atol=1e-7)


def test_state_space_contains_the_state_in_a_larger_arena():
    # Arena [-20, 20]: positions / 10 reach +-2. state() orders (pa, pb, va, vb, ha, hb, e), so
    # entries 0-3 are positions (bound 2) and 4-11 velocities and headings (bound 1).
    env = duel_v0.parallel_env(arena=(-20.0, 20.0))
    env.reset(seed=0, options={"positions": {"a": (-8.0, -8.0), "b": (15.0, 15.0)}})
    state = env.state()
    np.testing.assert_allclose(state[:4], [-0.8, -0.8, 1.5, 1.5], atol=1e-7)
    assert env.state_space.contains(state)
    np.testing.assert_array_equal(env.state_space.high[:12], [2.0] * 4 + [1.0] * 8)
    observations = env.world.observations()
    assert env.observation_space("a").contains(observations[0])


def test_observation_layout_by_hand():
    env, obs, _ = place({"a": (-8.0, -6.0), "b": (6.0, 8.0)}, velocities={"a": (0.4, 0.0), "b": (0.0, -1.0)},
                        headings={"a": (0.0, 1.0), "b": (1.0, 0.0)})
    # a: own p/10, v/v_max, h; then b's; world frame.
    np.testing.assert_allclose(obs["a"][:12], [-0.8, -0.6, 0.2, 0.0, 0.0, 1.0, 0.6, 0.8, 0.0, -0.5, 1.0, 0.0],
                               atol=1e-7)
    # b: everything negated (180 degrees), own block first.
    np.testing.assert_allclose(obs["b"][:12], [-0.6, -0.8, 0.0, 0.5, -1.0, 0.0, 0.8, 0.6, -0.2, 0.0, 0.0, -1.0],
                               atol=1e-7)
    # e in b's frame: O2 -> [-5, -1] x [-2, 4] and O1 -> [1, 5] x [-4, 2], sorted: the same boxes.
    np.testing.assert_array_equal(obs["a"][12:], obs["b"][12:])
    for agent in ("a", "b"):
        assert obs[agent].dtype == np.float32
        assert env.observation_space(agent).contains(obs[agent])


def test_spaces():
    env = duel_v0.parallel_env()
    for agent in env.possible_agents:
        space = env.action_space(agent)
        assert space.shape == (2,) and space.dtype == np.float32
        np.testing.assert_array_equal(space.low, [-2.0, -2.0])
        np.testing.assert_array_equal(space.high, [2.0, 2.0])
        assert env.observation_space(agent).shape == (28,)
    assert env.possible_agents == ["a", "b"]


@pytest.mark.parametrize("space", ["observation_space", "action_space"])
@pytest.mark.parametrize("make", [duel_v0.parallel_env, duel_v0.env], ids=["parallel", "aec"])
def test_the_space_of_an_unknown_agent_is_refused_naming_the_agents(make, space):
    with pytest.raises(ValueError, match=r"unknown agent 'zz'; agents are \['a', 'b'\]"):
        getattr(make(), space)("zz")


# --- bad input ----------------------------------------------------------------------------

@pytest.fixture
def live_env():
    env = duel_v0.parallel_env()
    env.reset(seed=0)
    return env


def good(**actions):
    base = {"a": np.zeros(2, np.float32), "b": np.zeros(2, np.float32)}
    base.update(actions)
    return base


@pytest.mark.parametrize("agent", ["a", "b"])
@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)], ids=["nan", "inf", "-inf"])
def test_non_finite_action_is_an_error_naming_the_agent(live_env, agent, bad):
    with pytest.raises(ValueError, match=f"'{agent}'"):
        live_env.step(good(**{agent: np.array(bad, np.float32)}))


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 1)), 1.0, "up", None, [[0.0, 0.0]]],
                         ids=["len3", "2x1", "scalar", "string", "none", "nested"])
def test_wrong_shape_action_is_an_error_naming_the_agent(live_env, bad):
    with pytest.raises(ValueError, match="'b'"):
        live_env.step(good(b=bad))


def test_action_for_an_unknown_agent_is_an_error(live_env):
    with pytest.raises(ValueError, match="'c'"):
        live_env.step({**good(), "c": np.zeros(2)})


def test_missing_action_is_an_error_naming_the_agent(live_env):
    with pytest.raises(ValueError, match="'b'"):
        live_env.step({"a": np.zeros(2)})


def test_step_before_reset_is_an_error():
    with pytest.raises(ValueError):
        duel_v0.parallel_env().step(good())


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("call", ["state", "render"])
def test_state_and_render_before_reset_are_refused_like_step(call, render_mode):
    env = duel_v0.parallel_env(render_mode=render_mode)
    with pytest.raises(ValueError, match=rf"{call}\(\) called before reset\(\).*call reset\(\) first"):
        getattr(env, call)()
    with pytest.raises(ValueError, match=r"call reset\(\) first"):
        duel_v0.raw_env(render_mode=render_mode).state()  # the AEC form, without PettingZoo's order enforcing


def test_state_and_render_still_answer_after_the_episode_ends():
    env, *_ = place({"a": (-8.0, -8.0), "b": (-8.0, -6.0)}, headings={"a": (0.0, 1.0), "b": (0.0, 1.0)},
                    render_mode="rgb_array")
    act(env)
    assert not env.agents
    assert env.state().shape == (28,)
    assert env.render().shape[2] == 3  # the last frame of the episode


def test_out_of_range_finite_actions_are_clipped_not_refused():
    env1, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    env2, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    for _ in range(5):
        o1 = act(env1, (100.0, -3.0), (-1e9, 2.5))
        o2 = act(env2, (2.0, -2.0), (-2.0, 2.0))
        np.testing.assert_array_equal(o1[0]["a"], o2[0]["a"])
        np.testing.assert_array_equal(o1[0]["b"], o2[0]["b"])
        assert o1[1] == o2[1]


def test_actions_as_lists_and_float64_work():
    env1, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    env2, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    o1 = env1.step({"a": [0.5, -0.25], "b": (1.0, 1.0)})
    o2 = env2.step({"a": np.array([0.5, -0.25]), "b": np.array([1.0, 1.0], np.float32)})
    np.testing.assert_array_equal(o1[0]["a"], o2[0]["a"])


@pytest.mark.parametrize("position", [
    (-3.0, 1.0),      # inside O1
    (3.0, -1.0),      # inside O2
    (0.9, 0.0),       # 0.1 m from O2's face: the disc overlaps it
    (-5.1, -2.1),     # 0.14 m from O1's corner
    (10.5, 0.0),      # outside the arena
    (9.9, 0.0),       # centre inside, disc through the wall
    (0.0, -9.85),
], ids=["in-O1", "in-O2", "overlaps-O2", "overlaps-O1-corner", "outside", "through-right-wall",
        "through-bottom-wall"])
def test_reset_refuses_positions_inside_an_obstacle_or_outside_the_arena(position):
    env = duel_v0.parallel_env()
    with pytest.raises(ValueError, match="'a'"):
        env.reset(seed=0, options={"positions": {"a": position}})


@pytest.mark.parametrize("options", [
    {"positions": {"c": (0.0, 0.0)}},
    {"positions": {"a": (0.0, math.nan)}},
    {"positions": {"a": (0.0, 0.0, 0.0)}},
    {"velocities": {"a": (3.0, 0.0)}},
    {"headings": {"a": (0.0, 0.0)}},
], ids=["unknown-agent", "nan", "three-numbers", "faster-than-v_max", "zero-heading"])
def test_reset_refuses_bad_options(options):
    with pytest.raises(ValueError):
        duel_v0.parallel_env().reset(seed=0, options=options)


def test_reset_accepts_positions_touching_a_surface():
    # 0.2 m from O1's left face x = -5 and from two walls: allowed (the disc only touches).
    env, *_ = place({"a": (-5.2, 0.0), "b": (9.8, -9.8)})
    assert env.world.positions == [[-5.2, 0.0], [9.8, -9.8]]


def test_bad_render_mode_is_refused():
    with pytest.raises(ValueError):
        duel_v0.parallel_env(render_mode="ascii")


@pytest.mark.parametrize("bad_seat", ["a", "b"])
@pytest.mark.parametrize("bad", [np.array([math.nan, 0.0], np.float32), np.zeros(3, np.float32), "up"],
                         ids=["nan", "len3", "string"])
def test_a_refused_step_changes_nothing(bad_seat, bad):
    # Both agents are moving, so an action applied before the refusal would show in the state.
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (0.5, 0.25), "b": (-1.0, 0.0)})
    act(env, (1.0, 1.0), (1.0, -1.0))
    world = env.world
    before = (env.state(), [list(p) for p in world.positions], [list(v) for v in world.velocities],
              [list(h) for h in world.headings], world.steps, [tuple(b.position) for b in world.contacts.bodies],
              [tuple(b.velocity) for b in world.contacts.bodies])
    actions = {"a": np.array([2.0, -2.0], np.float32), "b": np.array([-2.0, 2.0], np.float32), bad_seat: bad}
    with pytest.raises(ValueError, match=f"'{bad_seat}'"):
        env.step(actions)
    after = (env.state(), world.positions, world.velocities, world.headings, world.steps,
             [tuple(b.position) for b in world.contacts.bodies], [tuple(b.velocity) for b in world.contacts.bodies])
    np.testing.assert_array_equal(after[0], before[0])
    assert after[1:] == before[1:]
    # The episode goes on as if the refused step had never been tried.
    twin, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (0.5, 0.25), "b": (-1.0, 0.0)})
    act(twin, (1.0, 1.0), (1.0, -1.0))
    np.testing.assert_array_equal(act(env, (0.5, 0.0))[0]["a"], act(twin, (0.5, 0.0))[0]["a"])


@pytest.mark.parametrize("actions", [None, [np.zeros(2), np.zeros(2)], (np.zeros(2), np.zeros(2)), np.zeros((2, 2)),
                                     "ab"], ids=["none", "list", "tuple", "array", "string"])
def test_actions_that_are_no_dict_are_refused_with_one_clear_error(actions):
    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (0.5, 0.25), "b": (-1.0, 0.0)})
    before = env.state()
    with pytest.raises(TypeError, match=r"^actions must be a dict \{agent: action\}, got "):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)
    assert env.world.steps == 0
    twin, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)}, velocities={"a": (0.5, 0.25), "b": (-1.0, 0.0)})
    np.testing.assert_array_equal(act(env, (1.0, 0.5))[0]["a"], act(twin, (1.0, 0.5))[0]["a"])


def test_actions_in_a_read_only_mapping_are_accepted():
    from types import MappingProxyType

    env, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    twin, *_ = place({"a": (-8.0, -8.0), "b": (8.0, 8.0)})
    actions = {"a": np.array([1.0, 0.5], np.float32), "b": np.array([-0.5, 2.0], np.float32)}
    np.testing.assert_array_equal(env.step(MappingProxyType(actions))[0]["b"], twin.step(actions)[0]["b"])


AEC_BAD_ACTIONS = [np.array([math.nan, 0.0], np.float32), np.zeros(3, np.float32), "up", None]
AEC_BAD_IDS = ["nan", "len3", "string", "none"]


def aec_turn_actions(seed):
    rng = np.random.default_rng(seed)
    return lambda: rng.uniform(-2.0, 2.0, 2).astype(np.float32)


@pytest.mark.parametrize("bad_seat", ["a", "b"])
@pytest.mark.parametrize("bad", AEC_BAD_ACTIONS, ids=AEC_BAD_IDS)
def test_aec_env_refuses_a_bad_action_at_its_own_turn_and_changes_nothing(bad_seat, bad):
    # PettingZoo's wrapper alone stored a's bad action and refused b's good one, turn after turn.
    env, twin = duel_v0.env(max_cycles=25), duel_v0.env(max_cycles=25)
    env.reset(seed=4)
    twin.reset(seed=4)
    draw_env, draw_twin = aec_turn_actions(1), aec_turn_actions(1)
    for _ in range(2 if bad_seat == "a" else 3):  # one full cycle, then a's turn too when b is to be bad
        env.step(draw_env())
        twin.step(draw_twin())
    assert env.agent_selection == bad_seat
    before = (env.state(), env.unwrapped.world.steps, dict(env._cumulative_rewards), env.observe("a"), env.observe("b"))
    for _ in range(2):  # the second try too: nothing was stored by the first
        with pytest.raises(ValueError, match=f"^action for agent '{bad_seat}' "):
            env.step(bad)
        assert env.agent_selection == bad_seat
    np.testing.assert_array_equal(env.state(), before[0])
    assert env.unwrapped.world.steps == before[1] and env._cumulative_rewards == before[2]
    np.testing.assert_array_equal(env.observe("a"), before[3])
    np.testing.assert_array_equal(env.observe("b"), before[4])
    # The episode then runs to its end exactly as the twin's, which never saw the bad action.
    turns = 0
    for agent, other in zip(env.agent_iter(), twin.agent_iter()):
        assert agent == other
        mine, theirs = env.last(), twin.last()
        np.testing.assert_array_equal(mine[0], theirs[0])
        assert mine[1:] == theirs[1:]
        done = mine[2] or mine[3]
        env.step(None if done else draw_env())
        twin.step(None if done else draw_twin())
        turns += 1
    assert not env.agents and not twin.agents
    assert env.unwrapped.world.steps == twin.unwrapped.world.steps > before[1]
    assert turns >= 2


def test_aec_env_is_pettingzoos_wrapper_so_its_converters_recognise_it():
    from pettingzoo.utils.conversions import aec_to_parallel

    assert isinstance(aec_to_parallel(duel_v0.env()), DuelEnv)


@pytest.mark.parametrize("key", ["position", "velocity", "heading", "seed", "Positions"])
def test_reset_refuses_an_unknown_option_naming_it_and_the_known_ones(key):
    env = duel_v0.parallel_env()
    with pytest.raises(ValueError, match=f"'{key}'.*positions, velocities, headings"):
        env.reset(seed=0, options={key: {"a": (0.0, 5.0)}})


def test_a_refused_reset_draws_nothing():
    env, fresh = duel_v0.parallel_env(), duel_v0.parallel_env()
    env.reset(seed=3)
    fresh.reset(seed=3)
    with pytest.raises(ValueError):
        env.reset(options={"position": {"a": (0.0, 5.0)}})
    with pytest.raises(ValueError):
        env.reset(options={"positions": {"a": (-3.0, 1.0)}})  # inside O1
    np.testing.assert_array_equal(env.reset()[0]["a"], fresh.reset()[0]["a"])


def test_reset_accepts_pettingzoo_api_probe_and_empty_options():
    # PettingZoo's api_test / parallel_api_test call reset(seed=0, options={"options": 1}).
    env = duel_v0.parallel_env()
    probed, _ = env.reset(seed=0, options={"options": 1})
    plain, _ = duel_v0.parallel_env().reset(seed=0, options={})
    np.testing.assert_array_equal(probed["a"], plain["a"])


@pytest.mark.parametrize("options", [["positions"], "positions", 3], ids=["list", "str", "int"])
def test_reset_refuses_options_that_are_no_dict(options):
    with pytest.raises(ValueError, match="options must be a dict"):
        duel_v0.parallel_env().reset(seed=0, options=options)


# --- infos: the same numeric keys on every step (docs/model.md §1.4) ----------------------------------

INFO_KEYS = {"theta_self", "theta_opp", "distance", "line_of_sight", "can_fire", "reward_terminal",
             "reward_shaping", "outcome"}


def test_outcome_codes():
    # The documented codes (docs/env.md, Infos and outcomes); code outside duel2d relies on WIN == 1.
    assert [(o.name, int(o)) for o in Outcome] == [("NONE", 0), ("WIN", 1), ("LOSS", 2), ("DRAW", 3)]
    assert [o.label for o in Outcome] == ["none", "win", "lose", "draw"]
    assert [o.opposite for o in Outcome] == [Outcome.NONE, Outcome.LOSS, Outcome.WIN, Outcome.DRAW]
    # The world's one encoding, a seat's signed result, converts to the code at duel_v0's edge.
    assert [Outcome.of_result(r) for r in (1, -1, 0)] == [Outcome.WIN, Outcome.LOSS, Outcome.DRAW]
    assert all(Outcome.of_result(-r) == Outcome.of_result(r).opposite for r in (1, -1, 0))


def test_infos_have_the_same_numeric_keys_on_every_step_from_reset_on():
    # The chasing seat alternates per episode and the other flies at random, so both seats win
    # some episodes; time-outs (max_cycles 150) are draws.
    env = duel_v0.parallel_env(max_cycles=150)
    chase, rng = make_policy("chase"), np.random.default_rng(0)
    observations, infos = env.reset(seed=0)
    endings = {code: 0 for code in Outcome}
    episode = 0
    for _ in range(3000):
        for agent in ("a", "b"):
            assert set(infos[agent]) == INFO_KEYS
            for key, value in infos[agent].items():
                assert isinstance(value, (bool, int, float)) and np.isfinite(value), (key, value)
            assert type(infos[agent]["outcome"]) is int
        if not env.agents:
            observations, infos = env.reset()
            assert infos["a"]["outcome"] == infos["b"]["outcome"] == Outcome.NONE
            episode += 1
            continue
        chaser = "ab"[episode % 2]
        actions = {a: rng.uniform(-2, 2, 2) for a in ("a", "b")}
        actions[chaser] = chase(observations[chaser][None])[0]
        observations, _, term, trunc, infos = env.step(actions)
        code_a, code_b = Outcome(infos["a"]["outcome"]), Outcome(infos["b"]["outcome"])
        assert (code_a == Outcome.NONE) == (not (term["a"] or trunc["a"]))
        assert code_b == code_a.opposite
        if code_a != Outcome.NONE:
            assert env.last_outcome == {"a": code_a.label, "b": code_b.label}
            assert (code_a == Outcome.DRAW) == (infos["a"]["can_fire"] == infos["b"]["can_fire"])
        endings[code_a] += 1
    assert min(endings[Outcome.WIN], endings[Outcome.LOSS], endings[Outcome.DRAW]) > 0, endings


def test_last_outcome_is_kept_through_reset_until_the_next_ending():
    env, *_ = place({"a": (-8.0, -8.0), "b": (-8.0, -6.0)}, headings={"a": (0.0, 1.0), "b": (0.0, 1.0)})
    assert env.last_outcome is None
    act(env)
    assert env.last_outcome == {"a": "win", "b": "lose"}
    env.reset(seed=1)
    assert env.last_outcome == {"a": "win", "b": "lose"}


@pytest.mark.parametrize("make", [duel_v0.env, duel_v0.raw_env], ids=["env", "raw_env"])
def test_last_outcome_reaches_through_the_aec_wrappers(make):
    env = make()
    assert env.last_outcome is None  # before the first reset too, as on the parallel env
    env.reset(seed=0, options={"positions": {"a": (-8.0, -8.0), "b": (-8.0, -6.0)},
                               "headings": {"a": (0.0, 1.0), "b": (0.0, 1.0)}})
    env.step(np.zeros(2, np.float32))
    assert env.last_outcome is None  # the parallel step runs at b's turn
    env.step(np.zeros(2, np.float32))
    assert env.last_outcome == {"a": "win", "b": "lose"}
    env.reset(seed=1)
    assert env.last_outcome == {"a": "win", "b": "lose"}


# --- np_random (Gymnasium / PettingZoo convention) -------------------------------------------

def test_np_random_is_a_generator_seeded_by_reset():
    env1, env2 = duel_v0.parallel_env(), duel_v0.parallel_env()
    env1.reset(seed=5)
    env2.reset(seed=5)
    assert isinstance(env1.np_random, np.random.Generator)
    np.testing.assert_array_equal(env1.np_random.random(4), env2.np_random.random(4))
    env2.reset(seed=6)
    assert env1.np_random.random() != env2.np_random.random()


def test_np_random_draws_the_spawns():
    env1, env2 = duel_v0.parallel_env(), duel_v0.parallel_env()
    env1.reset(seed=5)
    env2.reset(seed=5)
    env1.np_random.random()  # a wrapper's draw shifts the next unseeded spawn
    assert not np.array_equal(env1.reset()[0]["a"], env2.reset()[0]["a"])
    env1.np_random = np.random.default_rng(0)
    env2.np_random = np.random.default_rng(0)
    np.testing.assert_array_equal(env1.reset()[0]["a"], env2.reset()[0]["a"])


def test_np_random_exists_before_the_first_reset():
    assert isinstance(duel_v0.parallel_env().np_random, np.random.Generator)


# --- the observation layout (docs/model.md §1.6), defined once in duel2d.layout ------------------------

def test_layout_constants_by_hand():
    assert (duel2d.OBS_DIM, duel2d.ACT_DIM, duel2d.STATE_DIM, duel2d.NUM_OBSTACLES) == (28, 2, 28, 2)
    by_hand = {"OWN_POSITION": (0, 2), "OWN_VELOCITY": (2, 4), "OWN_HEADING": (4, 6), "OPP_POSITION": (6, 8),
               "OPP_VELOCITY": (8, 10), "OPP_HEADING": (10, 12), "OWN": (0, 6), "OPP": (6, 12),
               "KINEMATICS": (0, 12), "ENCODING": (12, 28), "ENCODING_OBSTACLES": (12, 20),
               "ENCODING_CORNERS": (20, 28), "STATE_POSITIONS": (0, 4), "STATE_VELOCITIES": (4, 8),
               "STATE_HEADINGS": (8, 12), "STATE_ENCODING": (12, 28)}
    for name, (start, stop) in by_hand.items():
        assert getattr(duel2d, name) == slice(start, stop), name
        assert getattr(duel2d.layout, name) is getattr(duel2d, name)


def test_every_env_uses_the_layout():
    env = duel_v0.parallel_env()
    assert env.observation_space("a").shape == (duel2d.OBS_DIM,)
    assert env.action_space("b").shape == (duel2d.ACT_DIM,)
    assert env.state_space.shape == (duel2d.STATE_DIM,)
    vec = DuelVectorEnv(2, seed=0)
    assert vec.reset()[0].shape == (2, 2, duel2d.OBS_DIM)
    assert vec.single_action_space.shape == (duel2d.ACT_DIM,)
    env, obs, _ = place({"a": (-8.0, -6.0), "b": (6.0, 8.0)}, velocities={"a": (0.4, 0.0)},
                        headings={"a": (0.0, 1.0), "b": (1.0, 0.0)})
    np.testing.assert_allclose(obs["a"][duel2d.OWN_POSITION], (-0.8, -0.6), atol=1e-7)
    np.testing.assert_allclose(obs["a"][duel2d.OWN_VELOCITY], (0.2, 0.0), atol=1e-7)
    np.testing.assert_allclose(obs["a"][duel2d.OPP_HEADING], (1.0, 0.0), atol=1e-7)
    np.testing.assert_allclose(obs["b"][duel2d.OPP_POSITION], (0.8, 0.6), atol=1e-7)  # a, rotated 180 degrees
    np.testing.assert_allclose(env.state()[duel2d.STATE_VELOCITIES], (0.2, 0.0, 0.0, 0.0), atol=1e-7)
    np.testing.assert_allclose(obs["a"][duel2d.ENCODING_CORNERS], (-1, -1, 1, -1, 1, 1, -1, 1), atol=1e-7)


@pytest.mark.parametrize("obstacles", [((-2.0, 2.0, -1.0, 1.0),),
                                       ((-5.0, -1.0, -2.0, 4.0), (1.0, 5.0, -4.0, 2.0), (-1.0, 0.0, 6.0, 7.0))],
                         ids=["one", "three"])
def test_envs_refuse_an_obstacle_count_the_layout_cannot_hold(obstacles):
    config = DuelConfig(obstacles=obstacles)
    with pytest.raises(ValueError, match="exactly 2 obstacles"):
        duel_v0.parallel_env(config=config)
    with pytest.raises(ValueError, match="exactly 2 obstacles"):
        DuelVectorEnv(1, config=config)


# --- the arena's config -----------------------------------------------------------------------------

def test_duel_config_from_toml_none_gives_the_defaults_like_the_other_configs():
    assert DuelConfig.from_toml(None) == DuelConfig() == DuelConfig.from_toml(REPO / "configs" / "duel2d.toml")
    assert DuelConfig.from_toml(None, max_cycles=7) == DuelConfig(max_cycles=7)


# --- opponent files handed to the trainers (league/policy.py's refusals) ---------------------------

def test_a_file_that_is_no_torch_file_given_as_an_opponent_is_called_so_not_damaged(tmp_path):
    picture = tmp_path / "picture.pt"
    picture.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))  # a PNG's signature, renamed .pt
    with pytest.raises(OpponentFileError, match="is not a torch file") as refused:
        load_opponent_policy(picture, env_config=DuelConfig())
    assert "damaged" not in str(refused.value)
    with pytest.raises(TrainError, match="is not a torch file"):
        opponent_factory(str(picture), DuelConfig(), load_file=load_opponent)


def test_a_truncated_or_emptied_opponent_file_is_still_called_damaged(tmp_path):
    path = save_policy(tmp_path / "b.pt", Actor(duel2d.OBS_DIM, duel2d.ACT_DIM), DuelConfig(), kind="opponent",
                       stage=3, iteration=1, episodes=1)
    data = path.read_bytes()
    for damaged in (data[: len(data) // 2], data[:2], b""):
        path.write_bytes(damaged)
        with pytest.raises(OpponentFileError, match="damaged"):
            load_opponent_policy(path, env_config=DuelConfig())


def test_a_league_directory_given_as_an_opponent_suggests_its_opponent_file(tmp_path):
    league = tmp_path / "league"
    league.mkdir()
    save_policy(league / "opponent.pt", Actor(duel2d.OBS_DIM, duel2d.ACT_DIM), DuelConfig(), kind="opponent",
                stage=3, iteration=1, episodes=1)
    suggestion = re.escape(f"pass its opponent file, {league / 'opponent.pt'}")
    with pytest.raises(OpponentFileError, match=suggestion):
        load_opponent_policy(league, env_config=DuelConfig())
    with pytest.raises(TrainError, match=suggestion):
        opponent_factory(str(league), DuelConfig(), load_file=load_opponent)


def test_importing_duel2d_leaves_matplotlib_unimported_until_something_is_drawn():
    # matplotlib was 0.4 s of `import duel2d`'s 0.6 s; only a Renderer or save_gif needs it.
    script = ("import sys, duel2d; assert 'matplotlib' not in sys.modules, 'imported'; "
              "duel2d.duel_v0.parallel_env(render_mode='rgb_array').reset(seed=0); print('matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"  # an env that has not rendered yet has not drawn either
