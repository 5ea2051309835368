"""GIFs of a study's final policies (``duel2d-league gifs STUDY``): for each method, one seed's final
actor (its run's ``actor.pt``) in seat a against the study's opponent in seat b, a few episodes from
fixed env seeds, written to ``STUDY/gifs/<method>.gif``, which the report then links.

The opponent is the one every run of the study trained against (its ``config.toml``, which the
report's loader checks is a single one); it is found by the path the runs recorded, so run this
from where the sweep ran (the repository root for ``results/``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from agents.run.rundir import ACTOR_FILE, RunDir
from league.play import PlayResult, play
from study.studydir import GIF_DIR, Study, StudyError, check_comparable, load_study, opponents


def gif_path(study_root: Path, group: str) -> Path:
    return study_root / GIF_DIR / f"{group}.gif"


def write_gifs(root: str | Path, *, seed: int = 0, episodes: int = 2, env_seed: int = 0,
               on_gif: Callable[[str, PlayResult], None] | None = None) -> list[Path]:
    """Write ``STUDY/gifs/<method>.gif`` for every method whose run of ``seed`` has finished with its final
    actor: ``episodes`` episodes against the study's opponent, from env seeds ``env_seed`` on
    (league.play.play). StudyError for a study without such a run, or whose opponent file is not found."""
    study = load_study(root)
    check_comparable(study)
    opponent = study_opponent(study)
    runs = {g: r for g in study.groups if (r := study.finished(g).get(seed)) is not None
            and (r.path / ACTOR_FILE).is_file()}
    if not runs:
        raise StudyError(f"{study.root}: no finished run of seed {seed} with its final actor ({ACTOR_FILE})")
    written = []
    for group, run in runs.items():
        arena = RunDir(run.path).read_record().duel   # the arena the run trained in
        result = play(str(run.path), opponent, arena=arena, episodes=episodes, seed=env_seed,
                      gif=gif_path(study.root, group))
        assert result.gif is not None, "play writes the GIF it is given"
        written.append(result.gif)
        if on_gif is not None:
            on_gif(group, result)
    return written


def study_opponent(study: Study) -> str:
    """The opponent that the study's runs recorded: a scripted name or a file that exists here."""
    found = opponents(study) or {(str(study.meta.get("opponent", "")), None): []}
    name, _ = next(iter(found))
    if not name:
        raise StudyError(f"{study.root}: its runs do not record their opponent")
    if name.endswith(".pt") and not Path(name).is_file():
        raise StudyError(f"{study.root}: its opponent {name} is not found from here; run from where the sweep ran")
    return name
