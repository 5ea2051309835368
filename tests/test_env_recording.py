"""Both envs' every output pinned to a recording: seeded random-action episodes of duel_v0 (parallel,
AEC, Ego) and of DuelVectorEnv, and seeded matches, hashed bit for bit (values, dtypes, types and key
order) and compared with the digests recorded from the code at commit ce28c09.

The digests hold on machines whose floating-point math gives the recording machine's results: numpy's
``exp`` and ``hypot`` depend on the CPU's SIMD paths, ``math.exp`` on the C library. Elsewhere the test
skips, with a canary digest of those functions as its reason.
"""

from __future__ import annotations

import hashlib
import math
import struct

import numpy as np
import pytest

from duel2d import DuelConfig, DuelVectorEnv, EgoEnv, duel_v0
from duel2d.match import play_episodes
from duel2d.scripted import make_policy

TRIGGER_HAPPY = DuelConfig(d_max=9.0, phi_max=50.0, max_cycles=120)
CONFIGS = {"default": DuelConfig(), "trigger-happy": TRIGGER_HAPPY,
           "sluggish-heading": DuelConfig(heading_eps=0.5, phi_max=60.0, d_max=8.0),
           "no-win-reward": DuelConfig(win_reward=0.0, d_max=9.0, phi_max=50.0, max_cycles=80),
           "no-heading-eps": DuelConfig(heading_eps=0.0, max_cycles=150)}

# Recorded at ce28c09 (python 3.11, numpy 2.4.6, pymunk 7.4.0, x86-64 with AVX-512).
CANARY = "7ae786051101ff403c1aa21fcafe66fd7f0cc99d69eb041cf989b0dce6a4c7aa"
DIGESTS = {"parallel": "b80e378d82201b2ac6bbc2a9e4f03578bf9b233e168b8bdc8893fc08293ea7e2",
           "aec": "eaa3c3c14544ba7176bba4354dfc0c00635ad239342af2cd53aec4cd4fcd32df",
           "ego": "11bf263311f251ae544415c236f8018e124606106d5175061266a1e27d0967db",
           "vector": "87f339f7ed12badb242c3492b49250ff544bd9e52a8ea6732ff4662b403e56b6",
           "match": "c622cb4d7076f5a0b50bd1c20b394d2f1dc81b55915a403e27a7363285e50e39"}


class Digest:
    """A sha256 of a stream of values, each with its type (and an array's dtype and shape)."""

    def __init__(self):
        self.sha = hashlib.sha256()

    def add(self, value) -> None:
        sha = self.sha
        sha.update(type(value).__name__.encode())
        if isinstance(value, np.ndarray):
            sha.update(f"{value.dtype.str}{value.shape}".encode())
            sha.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, dict):
            for key, item in value.items():  # insertion order: the key order is part of the API
                self.add(key)
                self.add(item)
        elif isinstance(value, list | tuple):
            sha.update(str(len(value)).encode())
            for item in value:
                self.add(item)
        elif isinstance(value, float | np.floating):
            sha.update(struct.pack("<d", float(value)))
        elif value is None or isinstance(value, bool | int | str | np.integer | np.bool_):
            sha.update(repr(value).encode())
        else:
            raise TypeError(f"cannot digest {type(value).__name__}")

    def hexdigest(self) -> str:
        return self.sha.hexdigest()


def canary() -> str:
    """The functions whose last bits vary between machines, on fixed inputs."""
    x = np.random.default_rng(0).uniform(-12.0, 12.0, (4000, 2))
    digest = Digest()
    digest.add(np.exp(-x[:, 0] ** 2))
    digest.add([math.exp(-v * v) for v in x[:, 0].tolist()])
    digest.add(np.hypot(x[:, 0], x[:, 1]))
    digest.add([math.hypot(a, b) for a, b in x.tolist()])
    digest.add([math.acos(max(-1.0, min(1.0, v / 12.0))) for v in x[:, 1].tolist()])
    return digest.hexdigest()


def actions(rng, scale=3.5):
    return {agent: rng.uniform(-scale, scale, 2).astype(np.float32) for agent in ("a", "b")}


# Resets that place the agents: against walls, in a corner, at one spot, with headings given.
PLACED = [{"positions": {"a": (9.7, 9.7), "b": (-9.7, -9.7)}, "velocities": {"a": (1.5, 1.3), "b": (-2.0, 0.0)}},
          {"positions": {"a": (-0.7, 0.0), "b": (0.7, 0.0)}, "velocities": {"a": (-1.9, 0.1)}},
          {"positions": {"a": (0.0, 8.0), "b": (0.0, 8.0)}, "headings": {"a": (0.0, -3.0)}},
          {"positions": {"a": (5.25, -1.0)}, "velocities": {"a": (-2.0, 0.0), "b": (0.3, -0.4)},
           "headings": {"b": (1.0, 1.0)}}]


def record_parallel(digest: Digest) -> None:
    for k, (name, config) in enumerate(CONFIGS.items()):
        env = duel_v0.parallel_env(config=config)
        rng = np.random.default_rng(k)
        digest.add(name)
        digest.add(env.reset(seed=10 + k))
        digest.add(env.state())
        resets = 0
        for _ in range(1500):
            if not env.agents:
                resets += 1
                digest.add(env.reset(options=PLACED[resets % 5] if resets % 5 < len(PLACED) else None))
                digest.add(env.last_outcome)
            digest.add(env.step(actions(rng)))
            digest.add(env.state())
            digest.add(list(env.agents))
        env.close()


def record_aec(digest: Digest) -> None:
    env = duel_v0.env(config=TRIGGER_HAPPY)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(1200):
        observation, reward, termination, truncation, info = env.last()
        digest.add((env.agent_selection, observation, reward, termination, truncation, info))
        if termination or truncation:
            env.step(None)
            if not env.agents:
                env.reset()
        else:
            env.step(rng.uniform(-3.0, 3.0, 2).astype(np.float32))
    env.close()


def record_ego(digest: Digest) -> None:
    chase = make_policy("chase")
    for seat in ("a", "b"):
        env = EgoEnv(opponent=lambda obs: chase(obs[None])[0], seat=seat, max_cycles=200)
        digest.add(env.reset(seed=4))
        rng = np.random.default_rng(5)
        for _ in range(800):
            out = env.step(rng.uniform(-2.5, 2.5, 2).astype(np.float32))
            digest.add(out)
            if out[2] or out[3]:
                digest.add(env.reset())


def record_vector(digest: Digest) -> None:
    for k, (name, config) in enumerate(CONFIGS.items()):
        seed = 20 + k if k % 2 else [7 * k + 3 * i for i in range(6)]
        vec = DuelVectorEnv(6, config=config, seed=seed)
        rng = np.random.default_rng(k)
        digest.add(name)
        digest.add(vec.reset())
        for t in range(700):
            digest.add(vec.step(rng.uniform(-3.5, 3.5, (6, 2, 2)).astype(np.float32)))
            if t == 350:
                saved = vec.arena_state(slice(2, 5))
                digest.add([saved[key] for key in ("positions", "velocities", "headings", "steps")])
        vec.set_arena_state(slice(2, 5), saved)
        digest.add(vec.step(np.zeros((6, 2, 2))))
        digest.add(vec.reset(seed=99))


def record_match(digest: Digest) -> None:
    for name_a, name_b in [("chase", "flank"), ("bouncing", "random"), ("flank", "stationary")]:
        result = play_episodes(make_policy(name_a, 1), make_policy(name_b, 2), 24, seed=5, config=TRIGGER_HAPPY,
                               gamma=0.99)
        digest.add([result.outcome, result.length, result.discounted_return])


RECORDERS = {"parallel": record_parallel, "aec": record_aec, "ego": record_ego, "vector": record_vector,
             "match": record_match}


@pytest.mark.parametrize("name", list(RECORDERS))
def test_outputs_match_the_recording(name):
    if canary() != CANARY:
        pytest.skip(f"this machine's exp / hypot / acos differ from the recording machine's (canary {canary()})")
    digest = Digest()
    RECORDERS[name](digest)
    assert digest.hexdigest() == DIGESTS[name]


if __name__ == "__main__":
    print("canary", canary())
    for name, record in RECORDERS.items():
        digest = Digest()
        record(digest)
        print(name, digest.hexdigest())
