"""The command line lives in study/cli/: its options made from config fields, and libraries that parse nothing."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest

from agents.config import TrainConfig
from agents.methods import SEED_MAX, RunSpec
from duel2d.physics import DuelConfig
from league.config import CurriculumConfig
from league.harden import HardeningConfig
from league.play import PlayError, play
from league.tournament import round_robin
from study.cli import build_parser
from study.cli.options import config_option

ROOT = Path(__file__).resolve().parents[1]


def subparser(name: str) -> argparse.ArgumentParser:
    action = next(a for a in build_parser()._actions if a.dest == "command")
    return action.choices[name]


def option(parser: argparse.ArgumentParser, flag: str) -> argparse.Action:
    return next(a for a in parser._actions if flag in a.option_strings)


def test_no_library_module_parses_arguments():
    offenders = []
    for package in ("duel2d", "agents", "league", "study"):
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT).as_posix()
            if relative.startswith("study/cli/"):
                continue
            tree = ast.parse(path.read_text())
            imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
            imported |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
            if any(name == "argparse" or name.startswith("study.cli") for name in imported):
                offenders.append(relative)
    assert offenders == []


def test_options_of_config_fields_take_their_defaults_and_docs_from_the_configs():
    train_ego = subparser("train-ego")
    assert option(train_ego, "--episodes").default == RunSpec().episodes
    assert option(train_ego, "--seed").default == RunSpec().seed
    assert f"0 to {SEED_MAX}" in option(train_ego, "--seed").help
    assert option(train_ego, "--actor").default is None  # the config's 'actor' unless given
    assert f"built in {TrainConfig().actor}" in option(train_ego, "--actor").help
    assert tuple(option(train_ego, "--method").choices) == RunSpec.__dataclass_fields__["method"].metadata["choices"]
    train_opponent = subparser("train-opponent")
    assert f"built in {CurriculumConfig().iterations}" in option(train_opponent, "--iterations").help
    assert f"built in {HardeningConfig().rounds}" in option(train_opponent, "--rounds").help
    defaults = CurriculumConfig()
    assert (f"built in {defaults.stage1_episodes} {defaults.stage2_episodes} {defaults.selfplay_episodes}"
            in option(train_opponent, "--stage-episodes").help)
    assert option(subparser("sweep"), "--precision").choices == ("fp32", "bf16")


def test_a_config_option_checks_the_fields_range(capsys):
    parser = argparse.ArgumentParser()
    config_option(parser, HardeningConfig, "exploiters")
    assert parser.parse_args([]).exploiters == HardeningConfig().exploiters
    with pytest.raises(SystemExit):
        parser.parse_args(["--exploiters", "0"])
    assert "--exploiters: must be at least 1, got 0" in capsys.readouterr().err


def test_the_library_functions_refuse_bad_counts_themselves():
    with pytest.raises(PlayError, match="at least 1"):
        play("chase", "random", arena=DuelConfig(), episodes=0, seed=0)
    with pytest.raises(PlayError, match="32 bits"):
        play("chase", "random", arena=DuelConfig(), episodes=1, seed=SEED_MAX + 1)
    with pytest.raises(PlayError, match="unknown policy"):
        play("chase", "no-such-policy", arena=DuelConfig(), episodes=1, seed=0)
    with pytest.raises(ValueError, match="at least 1"):
        round_robin({}, 0, 0, DuelConfig())


def test_play_tallies_seat_a(capsys):
    seen = []
    result = play("flank", "stationary", arena=DuelConfig(), episodes=2, seed=1,
                  on_episode=lambda *episode: seen.append(episode))
    assert result.tally["win"] == 2 and result.gif is None
    assert [episode for episode, _, _ in seen] == [0, 1] and all(outcome == "win" for _, outcome, _ in seen)


def test_train_opponent_help_names_every_hardening_key_where_configs_league_toml_differs():
    """--help quotes configs/league.toml's [hardening] values that differ from the built-in ones
    (study.cli.league.LEAGUE_TOML_HARDENING): a wheel user has no such file to read them from."""
    import tomllib

    from study.cli.league import LEAGUE_TOML_HARDENING
    table = tomllib.loads((ROOT / "configs" / "league.toml").read_text())["hardening"]
    built_in = HardeningConfig()
    differing = {key: value for key, value in table.items()
                 if not isinstance(value, dict) and getattr(built_in, key) != value}
    assert differing == LEAGUE_TOML_HARDENING
