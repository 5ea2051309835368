"""Env speed: duel_v0 steps/s against the bare pymunk work a step needs, DuelVectorEnv arena-steps/s, and teams_v0's.

Run: ``python bench/env_speed.py`` (single-threaded; takes about two minutes). ``--clock cpu`` times the
process's CPU time instead of the wall clock, for a machine whose cores other work keeps busy.

Rounds interleave the measured loops so that machine noise hits all of them alike; the
figures are medians over rounds, and the ratio is the median of the per-round ratios.

- ``parallel_env``: random actions (a fixed pre-drawn table), resetting when an episode ends.
- ``bare pymunk``: on the env's own space, ``Space.step(dt)`` plus one segment query (the
  issue's definition), and the same plus what else a step cannot avoid asking pymunk: set
  two velocities and read two positions. (The env itself asks the segment query only where
  its verdict is uncertain, ``duel2d.physics.line_of_sight``.)
- ``DuelVectorEnv(64)``: random actions, arena-steps per second.
- teams_v0 (docs/model.md §5) at n = 2 and 4: ``parallel_env`` steps/s and ``TeamVectorEnv(64)`` arena-steps/s,
  random actions, as above (issue 30 asks for the figures, with no goal).
Goals (issue 2): >= 20,000 steps/s, ratio <= 2.5, >= 100,000 arena-steps/s.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from duel2d import DuelVectorEnv, TeamVectorEnv, duel_v0, teams_v0
from duel2d.physics import LINE_OF_SIGHT_FILTER

TEAM_SIZES = (2, 4)
clock = time.perf_counter


def time_parallel(env, actions, steps: int) -> float:
    start = clock()
    for k in range(steps):
        env.step(actions[k % len(actions)])
        if not env.agents:
            env.reset()
    return steps / (clock() - start)


def time_teams(env, actions, steps: int) -> float:
    """As time_parallel, each step given the actions of the agents still in play."""
    start = clock()
    for k in range(steps):
        joint = actions[k % len(actions)]
        env.step({agent: joint[agent] for agent in env.agents})
        if not env.agents:
            env.reset()
    return steps / (clock() - start)


def time_bare_pymunk(env, steps: int, with_bodies: bool) -> float:
    space, (body_a, body_b) = env.world.space, env.world.contacts.bodies
    dt = env.config.dt
    pa, pb = body_a.position, body_b.position
    start = clock()
    if with_bodies:
        for _ in range(steps):
            body_a.velocity = (0.0, 0.0)
            body_b.velocity = (0.0, 0.0)
            space.step(dt)
            pa, pb = body_a.position, body_b.position
            space.segment_query_first(pa, pb, 0.0, LINE_OF_SIGHT_FILTER)
    else:
        for _ in range(steps):
            space.step(dt)
            space.segment_query_first(pa, pb, 0.0, LINE_OF_SIGHT_FILTER)
    return steps / (clock() - start)


def time_vector(env: DuelVectorEnv | TeamVectorEnv, actions: np.ndarray, steps: int) -> float:
    start = clock()
    for k in range(steps):
        env.step(actions[k % len(actions)])
    return steps * env.num_envs / (clock() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=20_000, help="parallel-env steps per round")
    parser.add_argument("--arenas", type=int, default=64)
    parser.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                        help="time the wall clock, or the process's CPU time (for a busy machine)")
    args = parser.parse_args()
    global clock
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    try:
        import torch  # noqa: F401  (only to pin its threads if present)
        torch.set_num_threads(1)
    except ImportError:
        pass

    rng = np.random.default_rng(0)
    env = duel_v0.parallel_env()
    env.reset(seed=0)
    dict_actions = [{agent: rng.uniform(-2.5, 2.5, 2).astype(np.float32) for agent in ("a", "b")}
                    for _ in range(1000)]
    vector = DuelVectorEnv(args.arenas, seed=0)
    vector.reset()
    vector_actions = rng.uniform(-2.5, 2.5, (100, args.arenas, 2, 2)).astype(np.float32)
    vector_steps = max(1, args.steps // args.arenas * 4)
    teams, team_actions, team_vectors, team_vector_actions = {}, {}, {}, {}
    for n in TEAM_SIZES:
        teams[n] = teams_v0.parallel_env(team_size=n)
        teams[n].reset(seed=0)
        team_actions[n] = [{agent: rng.uniform(-2.5, 2.5, 2).astype(np.float32) for agent in teams[n].possible_agents}
                           for _ in range(1000)]
        team_vectors[n] = TeamVectorEnv(args.arenas, n, seed=0)
        team_vectors[n].reset()
        team_vector_actions[n] = rng.uniform(-2.5, 2.5, (100, args.arenas, 2 * n, 2)).astype(np.float32)
    team_steps = max(1, args.steps // 10)

    time_parallel(env, dict_actions, 2000)  # warm-up
    env_rates, vector_rates = [], []
    team_rates: dict[int, list[float]] = {n: [] for n in TEAM_SIZES}
    team_vector_rates: dict[int, list[float]] = {n: [] for n in TEAM_SIZES}
    bare, ratios = {False: [], True: []}, {False: [], True: []}
    for _ in range(args.rounds):
        env_rate = time_parallel(env, dict_actions, args.steps)
        env_rates.append(env_rate)
        for with_bodies in (False, True):
            env.reset()
            bare_rate = time_bare_pymunk(env, args.steps, with_bodies)
            bare[with_bodies].append(bare_rate)
            ratios[with_bodies].append(bare_rate / env_rate)
        env.reset()
        vector_rates.append(time_vector(vector, vector_actions, vector_steps))
        for n in TEAM_SIZES:
            team_rates[n].append(time_teams(teams[n], team_actions[n], team_steps))
            team_vector_rates[n].append(time_vector(team_vectors[n], team_vector_actions[n], vector_steps // (2 * n)))

    med = statistics.median
    print(f"parallel_env steps/s                      : {med(env_rates):>10,.0f}   (goal >= 20,000)")
    print(f"bare pymunk: Space.step + segment query /s: {med(bare[False]):>10,.0f}")
    print(f"  cost ratio env / that                   : {med(ratios[False]):>10.2f}   (goal <= 2.5)")
    print(f"bare pymunk with 2 velocity sets and 2 position reads /s: {med(bare[True]):>10,.0f}")
    print(f"  cost ratio env / that                   : {med(ratios[True]):>10.2f}")
    print(f"DuelVectorEnv({args.arenas}) arena-steps/s          : {med(vector_rates):>10,.0f}   (goal >= 100,000)")
    for n in TEAM_SIZES:
        print(f"teams_v0 n={n}: parallel_env steps/s        : {med(team_rates[n]):>10,.0f}")
        print(f"teams_v0 n={n}: TeamVectorEnv({args.arenas}) arena-steps/s: {med(team_vector_rates[n]):>10,.0f}")
    print(f"medians over {args.rounds} rounds, {args.clock} clock")


if __name__ == "__main__":
    main()
