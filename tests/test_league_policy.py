"""Opponent files (league.policy): self-describing, safe to load, refused when foreign."""

import os

import numpy as np
import pytest
import torch

from agents.networks import Actor
from duel2d import DuelConfig, EgoEnv
from league.policy import OpponentFileError, load_policy, read_policy_file, save_policy

ARENA = DuelConfig()


def small_actor(seed: int = 0) -> Actor:
    torch.manual_seed(seed)
    return Actor(28, 2, hidden_units=16, hidden_layers=2)


@pytest.fixture
def opponent_file(tmp_path):
    actor = small_actor()
    path = save_policy(tmp_path / "snapshot_01.pt", actor, DuelConfig(), kind="snapshot", stage=3, iteration=1,
                       episodes=123)
    return path, actor


def test_file_describes_itself(opponent_file):
    path, _ = opponent_file
    payload = read_policy_file(path)
    assert (payload["kind"], payload["stage"], payload["iteration"], payload["episodes"]) == ("snapshot", 3, 1, 123)
    assert payload["network"]["hidden_units"] == 16 and payload["network"]["hidden_layers"] == 2
    assert DuelConfig.from_dict(payload["env_config"]) == DuelConfig()


def test_deterministic_policy_plays_the_saved_actors_mean(opponent_file):
    path, actor = opponent_file
    policy = load_policy(path, env_config=ARENA, deterministic=True)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 28)).astype(np.float32)
    with torch.no_grad():
        mean, _ = actor(torch.from_numpy(obs))
    np.testing.assert_allclose(policy(obs), mean.numpy(), rtol=0, atol=1e-6)
    assert policy(obs[0]).shape == (2,)  # a single observation gives a single action


def test_sampled_policy_replays_with_its_seed(opponent_file):
    path, _ = opponent_file
    obs = np.zeros((4, 28), dtype=np.float32)
    first, second, other = (load_policy(path, env_config=ARENA, seed=s) for s in (5, 5, 6))
    np.testing.assert_array_equal(first(obs), second(obs))
    assert not np.array_equal(first(obs), other(obs))


def test_loaded_policy_drives_the_gymnasium_view(opponent_file):
    path, _ = opponent_file
    env = EgoEnv(opponent=load_policy(path, env_config=ARENA, seed=0))
    env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.isfinite(reward)


class RunsCode:
    """Unpickling this would run a shell command."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_file_with_pickled_code_is_refused_and_nothing_runs(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": "duel2d-league/opponent", "payload": RunsCode(marker)}, path)
    with pytest.raises(OpponentFileError, match="refused"):
        load_policy(path, env_config=ARENA)
    assert not marker.exists()


def test_files_that_are_not_opponent_files_are_refused(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file at all")
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(3)}, plain)
    with pytest.raises(OpponentFileError, match="not an opponent file"):
        load_policy(garbage, env_config=ARENA)
    with pytest.raises(OpponentFileError, match="not an opponent file"):
        load_policy(plain, env_config=ARENA)
    with pytest.raises(OpponentFileError, match="not found"):
        load_policy(tmp_path / "missing.pt", env_config=ARENA)


def test_a_policy_from_another_arena_is_refused(tmp_path):
    path = save_policy(tmp_path / "other.pt", small_actor(), DuelConfig(eta=0.5), kind="opponent", stage=3,
                       iteration=15, episodes=1)
    with pytest.raises(OpponentFileError, match="eta"):
        load_policy(path, env_config=ARENA)
    assert load_policy(path, env_config=DuelConfig(eta=0.5)) is not None


def test_a_corrupt_network_is_refused(tmp_path, opponent_file):
    path, _ = opponent_file
    payload = read_policy_file(path)
    payload["network"]["hidden_units"] = 32  # the weights are 16 wide
    broken = tmp_path / "broken.pt"
    torch.save(payload, broken)
    with pytest.raises(OpponentFileError, match="does not load"):
        load_policy(broken, env_config=ARENA)
