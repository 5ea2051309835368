"""Outcome: the integer code of how an episode of duel_v0 ended, from one seat's view.

It is the form duel_v0's infos give the world's one encoding of an ending, a seat's signed result
(+1 win, -1 loss, 0 draw, :mod:`duel2d.world`), which DuelVectorEnv, MatchResult and the learners keep.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """``infos[agent]["outcome"]`` of duel_v0: NONE (0) on every step while the episode runs
    (and in reset's infos), then WIN (1), LOSS (2) or DRAW (3) on its last step.

    The env stores plain ints (so every info value is a number TorchRL, Tianshou and
    numpy take as is); ``Outcome(code)`` names one. ``label`` is the readable form used by
    ``DuelEnv.last_outcome``: "win", "lose", "draw" (and "none").
    """

    NONE = 0
    WIN = 1
    LOSS = 2
    DRAW = 3

    @classmethod
    def of_result(cls, result: int) -> Outcome:
        """The code of a finished episode's signed result from one seat's view, +1 win, -1 loss, 0 draw:
        the encoding the world, DuelVectorEnv and the learners keep (this code is duel_v0's infos')."""
        return _OF_RESULT[result]

    @property
    def label(self) -> str:
        return _LABELS[self]

    @property
    def opposite(self) -> Outcome:
        """The other seat's view of the same ending: WIN <-> LOSS; DRAW and NONE stay."""
        return _OPPOSITES.get(self, self)


_LABELS = {Outcome.NONE: "none", Outcome.WIN: "win", Outcome.LOSS: "lose", Outcome.DRAW: "draw"}
_OF_RESULT = {1: Outcome.WIN, -1: Outcome.LOSS, 0: Outcome.DRAW}
_OPPOSITES = {Outcome.WIN: Outcome.LOSS, Outcome.LOSS: Outcome.WIN}
