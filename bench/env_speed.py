"""Env speed: duel_v0 steps/s against the bare pymunk work a step needs, and DuelVectorEnv arena-steps/s.

Run: ``python bench/env_speed.py`` (single-threaded; takes about a minute).

Rounds interleave the measured loops so that machine noise hits all of them alike; the
figures are medians over rounds, and the ratio is the median of the per-round ratios.

- ``parallel_env``: random actions (a fixed pre-drawn table), resetting when an episode ends.
- ``bare pymunk``: on the env's own space, ``Space.step(dt)`` plus one segment query (the
  issue's definition), and the same plus what else a step cannot avoid asking pymunk: set
  two velocities and read two positions. (The env itself asks the segment query only where
  its verdict is uncertain, ``duel2d.physics.line_of_sight``.)
- ``DuelVectorEnv(64)``: random actions, arena-steps per second.
Goals (issue 2): >= 20,000 steps/s, ratio <= 2.5, >= 100,000 arena-steps/s.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from duel2d import DuelVectorEnv, duel_v0
from duel2d.physics import LINE_OF_SIGHT_FILTER


def time_parallel(env, actions, steps: int) -> float:
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % len(actions)])
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def time_bare_pymunk(env, steps: int, with_bodies: bool) -> float:
    space, (body_a, body_b) = env.world.space, env.world.contacts.bodies
    dt = env.config.dt
    pa, pb = body_a.position, body_b.position
    start = time.perf_counter()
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
    return steps / (time.perf_counter() - start)


def time_vector(env: DuelVectorEnv, actions: np.ndarray, steps: int) -> float:
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % len(actions)])
    return steps * env.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=20_000, help="parallel-env steps per round")
    parser.add_argument("--arenas", type=int, default=64)
    args = parser.parse_args()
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

    time_parallel(env, dict_actions, 2000)  # warm-up
    env_rates, vector_rates = [], []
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

    med = statistics.median
    print(f"parallel_env steps/s                      : {med(env_rates):>10,.0f}   (goal >= 20,000)")
    print(f"bare pymunk: Space.step + segment query /s: {med(bare[False]):>10,.0f}")
    print(f"  cost ratio env / that                   : {med(ratios[False]):>10.2f}   (goal <= 2.5)")
    print(f"bare pymunk with 2 velocity sets and 2 position reads /s: {med(bare[True]):>10,.0f}")
    print(f"  cost ratio env / that                   : {med(ratios[True]):>10.2f}")
    print(f"DuelVectorEnv({args.arenas}) arena-steps/s          : {med(vector_rates):>10,.0f}   (goal >= 100,000)")
    print(f"medians over {args.rounds} rounds")


if __name__ == "__main__":
    main()
