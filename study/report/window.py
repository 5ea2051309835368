"""The runs' length and the early and late windows that Table 4, the schedule table and the zoom figures share.

The paper looks at the first and the last 4,000 of its 20,000 episodes; shorter runs get the
same fraction, so that the tables and figures of any study speak of the same episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

from study.studydir import Study

PAPER_EPISODES, ZOOM_EPISODES = 20_000, 4_000


def run_length(study: Study) -> int:
    """The training episodes of the study's finished runs: the longest asked for, else the last evaluated."""
    targets = [r.target for g in study.groups for r in study.finished(g).values() if r.target]
    if targets:
        return max(targets)
    ends = [r.last_episode for g in study.groups for r in study.finished(g).values()]
    return max(ends, default=0)


@dataclass(frozen=True)
class Window:
    """The early and late windows of a study: Table 4's and the schedule table's first ``width``
    episodes, and the zoom figures on the first and the last ``width``."""

    width: float
    length: int          # the runs' length: the late window is (length - width, length]
    first_note: str = ""  # what the captions add for runs shorter than the paper's
    last_note: str = ""


def early_window(study: Study) -> Window:
    """The paper's 4,000 of 20,000 episodes; a fifth of the run for shorter runs, widened to two
    evaluation intervals (three points) if that is narrower, and never past the run's end."""
    length = run_length(study)
    if not length or length >= PAPER_EPISODES:
        return Window(float(ZOOM_EPISODES), length)
    fifth = length * ZOOM_EPISODES / PAPER_EPISODES
    width = fifth
    every = min((r.eval_every for g in study.groups for r in study.finished(g).values() if r.eval_every),
                default=0)   # 0: no run has two evaluation points
    widen = every > 0 and fifth < 2 * every
    head = (f" These runs have {length:,} episodes, shorter than the paper's {PAPER_EPISODES:,}, so the window "
            f"{'would be' if widen else 'is'} the same fraction of the run ({ZOOM_EPISODES:,}/{PAPER_EPISODES:,}): "
            f"its {{}} fifth, {fifth:,.0f} episodes")
    tail = "."
    if widen:
        width = float(min(2 * every, length))
        reach = "so that it holds three" if width == 2 * every else "the whole run"
        tail = (f", which hold a single evaluation point (one every {every:,} episodes); it is widened to "
                f"{width:,.0f} episodes, {reach}.")
    return Window(width, length, head.format("first") + tail, head.format("last") + tail)
