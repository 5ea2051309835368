"""``duel2d-league crossplay`` end to end on a synthetic study of tiny actors.

The study: ``ppo`` and ``vbrs``, seeds 0 and 1, each run a small untrained actor in its
``actor.pt``; the ppo runs trained against the opponent file ``opp_a``, vbrs/seed00 against
the scripted ``chase``, vbrs/seed01 against ``opp_b``; ``rnd/seed00`` has no ``actor.pt``.
The field: ``opp_a``, ``opp_b`` and a league directory whose ``opponent.pt`` is a copy of its
``snapshot_01.pt``, plus the scripted policies. A few games per pairing keep it cheap.
"""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import numpy as np
import pytest
from studyfiles import tiny_actor, write_run

from agents.networks import ActorPolicy, weights_digest
from duel2d.match import play_episodes
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy
from league.policy import load_opponent_policy, load_policy, save_mixture, save_policy
from study import crossplay as crossplay_module
from study.cli import main
from study.crossplay import OPPONENT_STRIDE, Run, collect_field, mixture_members, sampling_seeds

EPISODES = 4
FILES = ("opp_a", "opp_b", "snapshot_01")   # the field's networks, in field order


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("crossplay")
    field = root / "field"
    league = field / "league"
    opponents = {name: tiny_actor(100 + i) for i, name in enumerate(FILES)}
    paths = {"opp_a": field / "opp_a.pt", "opp_b": field / "opp_b.pt", "snapshot_01": league / "snapshot_01.pt"}
    for name, path in paths.items():
        save_policy(path, opponents[name], DuelConfig(), kind="opponent", stage=3, iteration=1, episodes=1)
    save_policy(league / "opponent.pt", opponents["snapshot_01"], DuelConfig(), kind="opponent", stage=3,
                iteration=1, episodes=1)
    study = root / "study"
    sha = {name: weights_digest(actor) for name, actor in opponents.items()}
    trained = {("ppo", 0): ("opp_a", sha["opp_a"]), ("ppo", 1): ("opp_a", sha["opp_a"]),
               ("vbrs", 0): ("chase", ""), ("vbrs", 1): ("opp_b", sha["opp_b"])}
    actors = {}
    for i, ((group, seed), (opponent, digest)) in enumerate(trained.items()):
        actors[group, seed] = tiny_actor(i)
        write_run(study, group, seed, str(paths.get(opponent, opponent)), digest, actors[group, seed])
    write_run(study, "rnd", 0, "stationary", "", None)
    return {"root": root, "study": study, "field": [str(paths["opp_a"]), str(paths["opp_b"]), str(league)],
            "trained": trained, "actors": actors, "paths": paths}


def crossplay(setup, *extra: str, out: str = "out", field: list[str] | None = None) -> list[str]:
    field = setup["field"] if field is None else field
    return ["crossplay", str(setup["study"]), *(["--field", *field] if field else []), "--episodes", str(EPISODES),
            "--quiet", "--out", str(setup["root"] / out), *extra]


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def full(setup):
    """One run of the whole field, scripted policies included (module scope: no capsys, so stderr by hand)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(crossplay(setup))
    out = setup["root"] / "out"
    return {"rc": rc, "err": err.getvalue(), "rows": read_rows(out / "crossplay.csv"), "out": out,
            "text": (out / "CROSSPLAY.md").read_text()}


def pairings(rows) -> set[tuple[str, int, str]]:
    return {(r["group"], int(r["seed"]), r["opponent"]) for r in rows}


def test_every_run_meets_the_field_but_its_own_training_opponent(setup, full):
    assert full["rc"] == 0
    field = [*FILES, *SCRIPTED]
    expected = {(g, s, o) for (g, s), (trained, _) in setup["trained"].items() for o in field if o != trained}
    assert pairings(full["rows"]) == expected
    assert len(full["rows"]) == len(expected)   # one row per pairing
    assert "league/opponent.pt: the same network as `snapshot_01`, which plays once" in full["err"]
    text = full["text"]
    assert "| `ppo/seed00` | 7 | 28 | `opp_a` |" in text
    assert "| `vbrs/seed00` | 7 | 28 | `chase` |" in text
    assert "| `vbrs/seed01` | 7 | 28 | `opp_b` |" in text
    assert (full["out"] / "crossplay.png").stat().st_size > 0


def test_counts_sum_to_the_games(full):
    for row in full["rows"]:
        assert int(row["games"]) == EPISODES
        assert int(row["wins"]) + int(row["losses"]) + int(row["draws"]) == EPISODES
        assert min(int(row[k]) for k in ("wins", "losses", "draws")) >= 0


def md_table(text: str, heading: str) -> dict[str, list[str]]:
    section = text.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines() if line.startswith("| `")]
    return {cells[0].strip("`"): cells[1:] for cells in rows}


@pytest.mark.parametrize("column, heading", [("wins", "Field win rate"), ("losses", "Field loss rate")])
def test_method_means_are_those_of_the_csv(full, column, heading):
    per_run = {}
    for row in full["rows"]:
        got, games = per_run.get((row["group"], row["seed"]), (0, 0))
        per_run[row["group"], row["seed"]] = (got + int(row[column]), games + int(row["games"]))
    table = md_table(full["text"], heading)
    assert set(table) == {"ppo", "vbrs"}
    for group, cells in table.items():
        rates = [got / games for (g, _), (got, games) in per_run.items() if g == group]
        assert cells[0] == "2" and float(cells[1]) == pytest.approx(np.mean(rates), abs=5e-4)
    tests = md_table(full["text"], f"{heading}: each method against `ppo`")
    assert list(tests) == ["vbrs"] and tests["vbrs"][0] == "2"


def test_a_pairing_is_the_games_the_run_plays_alone(setup, full):
    """The documented seeds, and a batch of runs plays each run's games as alone."""
    j = FILES.index("opp_b")
    ours, theirs = sampling_seeds(0, j, 0)
    opponent = ActorPolicy(tiny_actor(100 + j), seed=theirs)
    result = play_episodes(ActorPolicy(setup["actors"]["ppo", 0], seed=ours), opponent, EPISODES,
                           OPPONENT_STRIDE * j)
    row, = [r for r in full["rows"] if (r["group"], r["seed"], r["opponent"]) == ("ppo", "0", "opp_b")]
    assert (int(row["wins"]), int(row["losses"])) == (int(np.sum(result.outcome == 1)),
                                                       int(np.sum(result.outcome == -1)))
    j = len(FILES) + SCRIPTED.index("random")
    ours, theirs = sampling_seeds(0, j, 1)
    result = play_episodes(ActorPolicy(setup["actors"]["vbrs", 1], seed=ours), make_policy("random", theirs),
                           EPISODES, OPPONENT_STRIDE * j)
    row, = [r for r in full["rows"] if (r["group"], r["seed"], r["opponent"]) == ("vbrs", "1", "random")]
    assert (int(row["wins"]), int(row["losses"])) == (int(np.sum(result.outcome == 1)),
                                                       int(np.sum(result.outcome == -1)))


def test_a_run_without_its_actor_is_named_and_skipped(full):
    assert "duel2d-league crossplay: skipped: rnd/seed00: no actor.pt" in full["err"]
    assert all(r["group"] != "rnd" for r in full["rows"])
    assert "- `rnd/seed00`: no actor.pt" in full["text"]


def test_no_scripted_and_the_same_command_twice(setup, full, capsys):
    command = crossplay(setup, "--no-scripted", out="files_only")
    assert main(command) == 0
    path = setup["root"] / "files_only" / "crossplay.csv"
    first = path.read_bytes()
    assert main(command) == 0
    assert path.read_bytes() == first
    rows = read_rows(path)
    assert {r["opponent"] for r in rows} == set(FILES)
    # the files keep their field index without the scripted policies after them: the same games
    assert rows == [r for r in full["rows"] if r["opponent"] in FILES]
    out = capsys.readouterr().out
    assert "3 opponents" in out and f"{len(rows)} pairings of them reused" in out   # the second time


def test_a_killed_crossplay_resumes_and_plays_only_what_is_missing(setup, full, monkeypatch, capsys):
    batches = {"played": 0, "interrupt_at": 3}   # one batch per field member
    real = crossplay_module.play_episodes

    def counted(*args, **kwargs):
        batches["played"] += 1
        if batches["played"] == batches["interrupt_at"]:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(crossplay_module, "play_episodes", counted)
    assert main(crossplay(setup, out="killed")) == 130
    assert "interrupted; rerun the same command to resume" in capsys.readouterr().err
    path = setup["root"] / "killed" / "crossplay.csv"
    first_two = [r for r in full["rows"] if r["opponent"] in ("opp_a", "opp_b")]
    assert pairings(read_rows(path)) == pairings(first_two)
    batches.update(played=0, interrupt_at=0)
    assert main(crossplay(setup, out="killed")) == 0
    assert read_rows(path) == full["rows"]
    assert (setup["root"] / "killed" / "CROSSPLAY.md").read_text() == full["text"]
    assert batches["played"] == len(FILES) + len(SCRIPTED) - 2     # the first two members were not played again
    assert f"{len(first_two)} pairings of them reused" in capsys.readouterr().out


def test_a_row_is_reused_only_for_the_same_games(setup, full, capsys):
    out = setup["root"] / "edited"
    out.mkdir()
    rows = [dict(r) for r in full["rows"]]
    rows[0]["wins"], rows[0]["actor_sha256"] = "99", "0" * 64          # another network's games
    rows[1]["wins"], rows[1]["field_seed"] = "99", "7"                  # games of another --seed
    with (out / "crossplay.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    assert main(crossplay(setup, out="edited")) == 0
    assert read_rows(out / "crossplay.csv") == full["rows"]
    assert f"{len(rows) - 2} pairings of them reused" in capsys.readouterr().out
    (out / "crossplay.csv").write_text("group,seed,opponent,games,wins,losses,draws\nppo,0,opp_b,4,4,0,0\n")
    assert main(crossplay(setup, out="edited")) == 0
    assert "not of this version's columns; every game is played again" in capsys.readouterr().err
    assert read_rows(out / "crossplay.csv") == full["rows"]


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("duel2d-league crossplay: error: ")
    return err


def test_bad_input_exits_2_with_one_line(setup, tmp_path, capsys):
    missing = tmp_path / "nowhere.pt"
    assert main(crossplay(setup, field=[str(missing)])) == 2
    assert str(missing) in one_line_error(capsys)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not an archive")
    assert main(crossplay(setup, field=[str(garbage)])) == 2
    assert str(garbage) in one_line_error(capsys)
    assert main(crossplay(setup, "--no-scripted", field=[])) == 2
    assert "the field is empty" in one_line_error(capsys)
    assert main(["crossplay", str(tmp_path), "--quiet"]) == 2
    assert "is not a study" in one_line_error(capsys)


def test_the_field_takes_run_directories_and_plays_a_network_once(setup, tmp_path):
    run = setup["study"] / "ppo" / "seed00"
    copy = save_policy(tmp_path / "copy.pt", setup["actors"]["ppo", 0], DuelConfig(), kind="opponent", stage=3,
                       iteration=1, episodes=1)
    field, notes = collect_field([str(run), str(setup["paths"]["opp_a"]), str(copy)], scripted=False)
    assert [m.name for m in field] == ["seed00", "opp_a"]
    assert field[0].digest == weights_digest(setup["actors"]["ppo", 0])
    assert notes == [f"{copy}: the same network as `seed00`, which plays once"]
    with pytest.raises(ValueError, match="no \\*.pt opponent files"):
        collect_field([str(setup["study"])], scripted=False)


def test_a_run_without_a_recorded_digest_is_spared_its_opponent_by_path(setup):
    field, _ = collect_field([str(setup["paths"]["opp_a"]), str(setup["paths"]["opp_b"])], scripted=True)
    by_name = {m.name: m for m in field}
    old = Run("ppo", 0, setup["actors"]["ppo", 0], str(setup["paths"]["opp_a"]), None)
    assert [m.name for m in field if old.spared(m)] == ["opp_a"]
    scripted = Run("ppo", 0, setup["actors"]["ppo", 0], "flank", "")
    assert [m.name for m in field if scripted.spared(m)] == ["flank"]
    renamed = Run("ppo", 0, setup["actors"]["ppo", 0], "elsewhere/b.pt", by_name["opp_b"].digest)
    assert [m.name for m in field if renamed.spared(m)] == ["opp_b"]


def test_a_run_against_a_mixture_is_spared_its_members(setup, tmp_path):
    paths = setup["paths"]
    members = [(name, load_policy(paths[name], env_config=DuelConfig()).actor) for name in ("opp_a", "opp_b")]
    mixture = save_mixture(tmp_path / "mix.pt", members, [0.5, 0.5], DuelConfig(), stage=4, episodes=0)
    identity = load_opponent_policy(mixture, env_config=DuelConfig()).weights_sha256  # type: ignore[union-attr]
    field, _ = collect_field([str(paths["opp_a"]), str(paths["opp_b"]), str(paths["snapshot_01"])], scripted=False)
    run = Run("ppo", 0, setup["actors"]["ppo", 0], str(mixture), identity, mixture_members(str(mixture), identity))
    assert [m.name for m in field if run.spared(m)] == ["opp_a", "opp_b"]
    assert mixture_members(str(mixture), "0" * 64) == frozenset()  # another identity: not this mixture
    assert mixture_members(str(tmp_path / "gone.pt"), identity) == frozenset()
