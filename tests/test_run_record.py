"""agents/run/record.py: a run's record, the one writer of its config.toml and, through RunDir, its one reader."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from agents.config import TeamTrainConfig, TrainConfig
from agents.methods import METHODS, EgoConfig, RunSpec, TrainError
from agents.networks import Actor
from agents.opponents import opponent_factory
from agents.run.provenance import append_segment
from agents.run.record import RunRecord
from agents.run.rundir import RunDir, save_actor
from agents.run.storage import DamagedFileError, RunDirError
from agents.train import train_cohort
from duel2d.physics import DuelConfig
from league.policy import load_opponent, save_policy
from tomlconfig import ConfigError

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = EgoConfig.from_toml(None)


def record(method: str, *, seed: int = 3, train: TrainConfig = DEFAULTS.train,
           duel: DuelConfig | None = None) -> RunRecord:
    spec = RunSpec(method=method, opponent="bouncing", seed=seed, episodes=120, seat="b")
    return RunRecord(spec, train, DEFAULTS.method_config(method), duel if duel is not None else DuelConfig())


@pytest.mark.parametrize("method", list(METHODS))
def test_a_record_reads_back_from_its_own_text(method):
    for original in (record(method), record(method, duel=DuelConfig(eta=0.5, max_cycles=90)),
                     record(method, train=TeamTrainConfig(team_size=3))):
        text = original.to_toml()
        assert RunRecord.from_dict(tomllib.loads(text), "config.toml") == original
        assert ("[env]" in text) == (original.duel != DuelConfig())   # the default arena is not written out


def test_every_published_run_reads_as_the_record_it_holds():
    """Each committed config.toml, of every version, reads as a record whose text parses to the same TOML."""
    paths = sorted(ROOT.glob("results/**/config.toml"))
    assert len(paths) > 100
    for path in paths:
        parsed = tomllib.loads(path.read_text())
        assert tomllib.loads(RunRecord.from_dict(parsed, str(path)).to_toml()) == parsed, path


def test_what_is_not_a_run_record_is_refused_with_its_name():
    with pytest.raises(ConfigError, match=r"here\.toml: no \[run\] table"):
        RunRecord.from_dict({"gamma": 0.9}, "here.toml")
    with pytest.raises(ConfigError, match="seed"):
        RunRecord.from_dict({"run": {"method": "ppo", "seed": -1}}, "here.toml")
    with pytest.raises(ConfigError, match="reads VBRSConfig, not none"):
        RunRecord(record("vbrs").spec, DEFAULTS.train, None, DuelConfig())
    with pytest.raises(ConfigError, match="reads no table"):
        RunRecord(record("ppo").spec, DEFAULTS.train, DEFAULTS.method_config("vbrs"), DuelConfig())


def test_a_run_directory_reads_its_record_or_says_why_not(tmp_path):
    out = RunDir(tmp_path / "run")
    with pytest.raises(RunDirError, match="no config.toml"):
        out.read_record()
    out.path.mkdir()
    wanted = record("rnd", duel=DuelConfig(max_cycles=90))
    out.config_path.write_text(wanted.to_toml())
    assert out.read_record() == wanted
    out.config_path.write_text(wanted.to_toml().replace("max_cycles = 90", "max_cycles = -4"))
    with pytest.raises(DamagedFileError, match="max_cycles"):
        out.read_record()


def test_a_cohort_of_two_configs_or_arenas_is_refused(tmp_path):
    outs = [tmp_path / "a", tmp_path / "b"]
    for other in (record("ppo", seed=4, train=DEFAULTS.train.replace(gamma=0.9)),
                  record("ppo", seed=4, duel=DuelConfig(eta=0.5))):
        with pytest.raises(TrainError, match="one config and arena"):
            train_cohort([record("ppo"), other], outs, quiet=True)
    assert not any(out.exists() for out in outs)


def test_an_opponent_file_is_checked_against_the_runs_own_arena(tmp_path):
    """The trainer's loader refuses an opponent file from another arena than the run's, not than the default."""
    slippery = DuelConfig(eta=0.5)
    path = save_policy(tmp_path / "opponent.pt", Actor.from_config(DEFAULTS.train), slippery, kind="opponent",
                       stage=3, iteration=0, episodes=0)
    opponent_factory(str(path), slippery, load_file=load_opponent)(0)
    with pytest.raises(TrainError, match="eta"):
        opponent_factory(str(path), DuelConfig(), load_file=load_opponent)


def test_every_published_provenance_reads_as_segments_and_writes_back_the_same(tmp_path):
    """Each committed provenance.toml reads as typed segments that append_segment writes back byte for byte."""
    paths = sorted(ROOT.glob("results/**/provenance.toml"))
    assert len(paths) > 100
    for path in paths:
        *earlier, last = RunDir(path.parent).read_provenance()
        copy = tmp_path / "run"
        copy.mkdir(exist_ok=True)
        (copy / path.name).unlink(missing_ok=True)
        for segment in earlier:
            append_segment(copy, segment)
        append_segment(copy, last)
        assert (copy / path.name).read_text().split("\n", 1)[1] == path.read_text().split("\n", 1)[1], path


def test_a_provenance_that_is_not_one_is_damage(tmp_path):
    out = RunDir(tmp_path)
    out.provenance_path.write_text("[[segment]]\nfrom_iteration = 0\nfrom_episode = 0\ncpu = 3\ngpu = 'x'\n")
    with pytest.raises(DamagedFileError, match="unknown key gpu; cpu: wrong type"):
        out.read_provenance()
    out.provenance_path.write_text("[[segment]]\nfrom_episode = 0\n")
    with pytest.raises(DamagedFileError, match="no from_iteration"):
        out.read_provenance()


def test_a_damaged_provenance_is_named_by_the_record_but_does_not_keep_the_actor_from_playing(tmp_path):
    out = RunDir(tmp_path)
    wanted = record("ppo")
    out.config_path.write_text(wanted.to_toml())
    save_actor(out.actor_path, Actor.from_config(DEFAULTS.train), episodes=120)
    out.provenance_path.write_text("[[segment]]\nfrom_episode = 0\n")
    assert out.read_actor().episodes == 120 and out.read_actor().arena == wanted.duel
    with pytest.raises(DamagedFileError, match="no from_iteration"):
        out.read_record()
