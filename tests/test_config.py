"""DuelConfig and configs/duel2d.toml (docs/model.md, preamble and §1): defaults, validation, round trips."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest

from duel2d import ConfigError, DuelConfig, DuelVectorEnv, EgoEnv, duel_v0

CONFIG_FILE = Path(__file__).resolve().parents[1] / "configs" / "duel2d.toml"


def test_defaults_are_the_spec_table():
    c = DuelConfig()
    assert c.arena == (-10.0, 10.0)
    assert c.obstacles == ((-5.0, -1.0, -2.0, 4.0), (1.0, 5.0, -4.0, 2.0))
    assert c.spawn_a == (-9.0, -6.0, -9.0, -6.0) and c.spawn_b == (6.0, 9.0, 6.0, 9.0)
    assert (c.agent_radius, c.dt, c.a_max, c.v_max, c.eta) == (0.2, 0.1, 2.0, 2.0, 0.8)
    assert (c.d_max, c.phi_max, c.max_cycles, c.heading_eps) == (3.0, 30.0, 300, 1e-3)
    assert (c.win_reward, c.d_safe, c.sigma, c.k_ang, c.k_dist) == (10.0, 3.5, 1.0, 0.02, 0.03)


def test_toml_file_equals_the_defaults():
    assert DuelConfig.from_toml(CONFIG_FILE) == DuelConfig()


def test_toml_file_names_every_key():
    with CONFIG_FILE.open("rb") as fh:
        keys = set(tomllib.load(fh))
    assert keys == {f.name for f in dataclasses.fields(DuelConfig)}


def test_to_toml_round_trips(tmp_path):
    for config in (DuelConfig(), DuelConfig(eta=0.5, max_cycles=17, obstacles=((-2.0, 2.0, -1.0, 1.0),),
                                            phi_max=45.0, d_max=4.25)):
        path = tmp_path / "c.toml"
        path.write_text(config.to_toml())
        assert DuelConfig.from_toml(path) == config
        assert tomllib.loads(config.to_toml())["max_cycles"] == config.max_cycles


def test_missing_keys_take_the_defaults(tmp_path):
    path = tmp_path / "partial.toml"
    path.write_text("eta = 0.5\nmax_cycles = 50\n")
    assert DuelConfig.from_toml(path) == dataclasses.replace(DuelConfig(), eta=0.5, max_cycles=50)


def test_int_is_accepted_for_a_float_key(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("v_max = 3\n")
    config = DuelConfig.from_toml(path)
    assert config.v_max == 3.0 and isinstance(config.v_max, float)


# (file line, the key the error must name)
BAD_FILES = [
    ("etta = 0.5", "etta"),                       # unknown key
    ("eta = \"high\"", "eta"),                    # wrong type
    ("max_cycles = 2.5", "max_cycles"),           # float for an int
    ("max_cycles = true", "max_cycles"),          # bool for an int
    ("eta = 2.0", "eta"),                         # out of (0, 1]
    ("eta = 0.0", "eta"),                         # the open lower bound
    ("dt = -0.1", "dt"),
    ("max_cycles = 0", "max_cycles"),
    ("phi_max = 200.0", "phi_max"),
    ("agent_radius = 0.0", "agent_radius"),
    ("sigma = 0.0", "sigma"),
    ("arena = [-10.0, 10.0, 5.0]", "arena"),      # wrong length
    ("arena = [-5.0, 10.0]", "arena"),            # not [-L, L]
    ("spawn_a = [-9.0, -6.0, -9.0]", "spawn_a"),
    ("spawn_a = [-9.0, -12.0, -9.0, -6.0]", "spawn_a"),
    ("spawn_b = [0.0, 3.0, 0.0, 3.0]", "spawn_b"),  # overlaps O2
    ("obstacles = [[1.0, 0.0, 0.0, 1.0]]", "obstacles"),
    ("obstacles = [[1.0, 12.0, 0.0, 1.0]]", "obstacles"),
    ("k_ang = -0.1", "k_ang"),
    ("v_max = 25.0", "v_max"),                    # v_max dt = 2.5 >= radius + half the thinnest (2.2)
]


@pytest.mark.parametrize("line,key", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_toml_is_refused_naming_the_key(tmp_path, line, key):
    path = tmp_path / "bad.toml"
    path.write_text(line + "\n")
    with pytest.raises(ConfigError, match=key) as err:
        DuelConfig.from_toml(path)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("overrides,key", [
    ({"eta": 2.0}, "eta"),
    ({"eta": "0.5"}, "eta"),
    ({"etta": 0.5}, "etta"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"max_cycles": 10.0}, "max_cycles"),
    ({"d_max": math.nan}, "d_max"),
    ({"d_max": math.inf}, "d_max"),
    ({"a_max": -1.0}, "a_max"),
])
def test_bad_keyword_overrides_are_refused_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key):
        duel_v0.parallel_env(**overrides)
    with pytest.raises(ConfigError, match=key):
        duel_v0.env(**overrides)
    with pytest.raises(ConfigError, match=key):
        DuelConfig().replace(**overrides)


def test_out_of_range_error_names_the_allowed_range():
    with pytest.raises(ConfigError, match=r"eta.*\(0\.0, 1\.0\]"):
        DuelConfig(eta=2.0)


def test_keyword_overrides_take_effect():
    env = duel_v0.parallel_env(max_cycles=7, eta=0.5)
    assert env.config.max_cycles == 7 and env.config.eta == 0.5
    assert env.config == dataclasses.replace(DuelConfig(), max_cycles=7, eta=0.5)
    ego = EgoEnv(max_cycles=9)
    assert ego.duel.config.max_cycles == 9


def test_eta_override_changes_the_bounce():
    env = duel_v0.parallel_env(eta=0.5)
    env.reset(seed=0, options={"positions": {"a": (9.75, 0.0), "b": (-9.0, 9.0)}, "velocities": {"a": (2.0, 0.0)}})
    env.step({"a": (0.0, 0.0), "b": (0.0, 0.0)})
    # eta (v - 2 (v.n) n) with n = (-1, 0): 0.5 * (-2, 0).
    assert env.world.velocities[0] == pytest.approx([-1.0, 0.0], abs=1e-9)


def test_config_and_overrides_combine():
    base = DuelConfig(max_cycles=11)
    env = duel_v0.parallel_env(config=base, eta=0.6)
    assert env.config.max_cycles == 11 and env.config.eta == 0.6
    assert DuelVectorEnv(2, config=base).config is base


def test_missing_and_invalid_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        DuelConfig.from_toml(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("eta = = 1\n")
    with pytest.raises(ConfigError, match="TOML"):
        DuelConfig.from_toml(bad)


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DuelConfig().eta = 0.5


def test_written_comments_give_a_range_only_where_there_is_one():
    from agents.config import TrainConfig
    from agents.methods import RunSpec

    text = TrainConfig().to_toml() + RunSpec().to_toml()
    comments = dict(zip(text.splitlines()[1::2], text.splitlines()[0::2]))
    assert comments["eval_deterministic = false"].endswith("primary figure)")   # a bool: no "(in [-inf, inf])"
    assert comments['opponent = "stationary"'].endswith("or an opponent file")
    assert comments["seed = 0"].endswith("(in [0, 4294967295])")
    assert comments['seat = "a"'].endswith("(one of 'a', 'b')")
    assert "[-inf, inf]" not in text
