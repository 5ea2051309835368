"""Property tests of duel_v0 over random starts and action sequences (hypothesis), and the
own-frame symmetry of docs/model.md §1.6."""

from __future__ import annotations

import math

import numpy as np
from conftest import HALF, OBSTACLES, RADIUS, V_MAX, box_distance
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from duel2d import duel_v0

# derandomize: the same examples on every run (CI stays reproducible); raise max_examples to hunt.
SETTINGS = settings(max_examples=30, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

coordinate = st.floats(-(HALF - RADIUS), HALF - RADIUS, allow_nan=False)
speed_component = st.floats(-V_MAX / math.sqrt(2.0), V_MAX / math.sqrt(2.0), allow_nan=False)
# Raw actions as a Gaussian policy would give them: mostly in the box, some far outside it.
raw_component = st.one_of(st.floats(-2.0, 2.0), st.floats(-1e6, 1e6), st.sampled_from([-2.0, 0.0, 2.0]))
raw_action = st.tuples(raw_component, raw_component)
# Held actions (action, repeat count): agents travel far enough to hit walls and obstacles.
action_plan = st.lists(st.tuples(raw_action, raw_action, st.integers(1, 40)), min_size=1, max_size=8)


def fits(p) -> bool:
    """docs/model.md §1: inside the arena and clear of both obstacles, written by hand."""
    return (abs(p[0]) <= HALF - RADIUS and abs(p[1]) <= HALF - RADIUS
            and all(box_distance(p, box) >= RADIUS for box in OBSTACLES))


@st.composite
def start_state(draw):
    """Any legal start: positions anywhere in the free space, velocities up to v_max, any heading."""
    pa = (draw(coordinate), draw(coordinate))
    pb = (draw(coordinate), draw(coordinate))
    assume(fits(pa) and fits(pb))
    va = (draw(speed_component), draw(speed_component))
    vb = (draw(speed_component), draw(speed_component))
    ha = (draw(st.floats(-1, 1)), draw(st.floats(-1, 1)))
    hb = (draw(st.floats(-1, 1)), draw(st.floats(-1, 1)))
    assume(math.hypot(*ha) > 1e-3 and math.hypot(*hb) > 1e-3)
    return {"positions": {"a": pa, "b": pb}, "velocities": {"a": va, "b": vb}, "headings": {"a": ha, "b": hb}}


def assert_invariants(env, observations):
    for i, agent in enumerate(("a", "b")):
        x, y = env.world.positions[i]
        assert abs(x) <= HALF - RADIUS + 1e-6 and abs(y) <= HALF - RADIUS + 1e-6, (agent, env.world.positions[i])
        for box in OBSTACLES:
            assert box_distance(env.world.positions[i], box) >= RADIUS - 1e-6, (agent, env.world.positions[i], box)
        assert math.hypot(*env.world.velocities[i]) <= V_MAX + 1e-9, (agent, env.world.velocities[i])
        assert abs(math.hypot(*env.world.headings[i]) - 1.0) < 1e-9, (agent, env.world.headings[i])
        obs = observations[agent]
        assert np.all(np.isfinite(obs))
        assert env.observation_space(agent).contains(obs), (agent, obs)


def run_plan(env, plan):
    """Play a plan; reset (no seed) when an episode ends. Yields after every step."""
    for ua, ub, repeat in plan:
        for _ in range(repeat):
            if not env.agents:
                env.reset()
            out = env.step({"a": np.array(ua, np.float32), "b": np.array(ub, np.float32)})
            yield out


@SETTINGS
@given(seed=st.integers(0, 2 ** 32 - 1), plan=action_plan)
def test_invariants_from_seeded_spawns(seed, plan):
    env = duel_v0.parallel_env()
    observations, _ = env.reset(seed=seed)
    assert_invariants(env, observations)
    for observations, rewards, *_ in run_plan(env, plan):
        assert_invariants(env, observations)
        assert math.isfinite(rewards["a"]) and rewards["b"] == -rewards["a"]


@SETTINGS
@given(start=start_state(), plan=action_plan)
def test_invariants_from_arbitrary_starts(start, plan):
    env = duel_v0.parallel_env()
    observations, _ = env.reset(seed=0, options=start)
    assert_invariants(env, observations)
    for observations, *_ in run_plan(env, plan):
        assert_invariants(env, observations)


@SETTINGS
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_invariants_under_long_random_play(seed):
    # 600 steps of i.i.d. raw Gaussian actions (scale 3, so often clipped), several episodes.
    rng = np.random.default_rng(seed)
    env = duel_v0.parallel_env(max_cycles=150)
    observations, _ = env.reset(seed=seed)
    for _ in range(600):
        if not env.agents:
            observations, _ = env.reset()
        observations, *_ = env.step({a: rng.normal(0.0, 3.0, 2) for a in ("a", "b")})
        assert_invariants(env, observations)


# --- own-frame symmetry (docs/model.md §1.6) ---------------------------------------------------------

def mirror(start):
    """The 180-degree mirror: every vector negated and the seats swapped."""
    neg = lambda p: (-p[0], -p[1])  # noqa: E731
    return {key: {"a": neg(table["b"]), "b": neg(table["a"])} for key, table in start.items()}


def assert_mirrored(out, out_m):
    obs, rew, term, trunc, info = out
    obs_m, rew_m, term_m, trunc_m, info_m = out_m
    for agent, other in (("a", "b"), ("b", "a")):
        np.testing.assert_allclose(obs_m[agent], obs[other], atol=1e-6)
        assert abs(rew_m[agent] - rew[other]) < 1e-9
        assert term_m[agent] == term[other] and trunc_m[agent] == trunc[other]
        assert info_m[agent].get("outcome") == info[other].get("outcome")
        assert abs(info_m[agent]["theta_self"] - info[other]["theta_self"]) < 1e-6


def test_environment_encoding_is_identical_for_both_seats():
    env = duel_v0.parallel_env()
    observations, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observations["a"][12:], observations["b"][12:])
    # By hand: O1/10, O2/10 sorted by xmin, then the corners (-1,-1), (1,-1), (1,1), (-1,1).
    e = [-0.5, -0.1, -0.2, 0.4, 0.1, 0.5, -0.4, 0.2, -1, -1, 1, -1, 1, 1, -1, 1]
    np.testing.assert_allclose(observations["a"][12:], e, atol=1e-7)
    np.testing.assert_allclose(env.state()[12:], e, atol=1e-7)


def test_mirrored_scenario_gives_swapped_observations_step_after_step():
    start = {"positions": {"a": (-7.0, -3.0), "b": (6.5, 7.0)},
             "velocities": {"a": (1.5, 0.4), "b": (-0.3, -1.2)},
             "headings": {"a": (1.0, 0.0), "b": (0.0, -1.0)}}
    env, env_m = duel_v0.parallel_env(), duel_v0.parallel_env()
    obs, _ = env.reset(seed=0, options=start)
    obs_m, _ = env_m.reset(seed=0, options=mirror(start))
    np.testing.assert_allclose(obs_m["a"], obs["b"], atol=1e-7)
    np.testing.assert_allclose(obs_m["b"], obs["a"], atol=1e-7)
    rng = np.random.default_rng(0)
    steps = 0
    while env.agents and steps < 300:
        ua, ub = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        out = env.step({"a": ua, "b": ub})
        out_m = env_m.step({"a": ub, "b": ua})   # seat a of the mirror plays b's part
        assert_mirrored(out, out_m)
        steps += 1
    assert steps > 50


@SETTINGS
@given(start=start_state(), plan=action_plan)
def test_mirror_symmetry_property(start, plan):
    env, env_m = duel_v0.parallel_env(max_cycles=400), duel_v0.parallel_env(max_cycles=400)
    obs, _ = env.reset(seed=0, options=start)
    obs_m, _ = env_m.reset(seed=0, options=mirror(start))
    for agent, other in (("a", "b"), ("b", "a")):
        np.testing.assert_allclose(obs_m[agent], obs[other], atol=1e-7)
    for ua, ub, repeat in plan:
        for _ in range(repeat):
            if not env.agents:
                assert not env_m.agents
                return
            out = env.step({"a": np.array(ua), "b": np.array(ub)})
            out_m = env_m.step({"a": np.array(ub), "b": np.array(ua)})
            assert_mirrored(out, out_m)
