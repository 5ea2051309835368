"""league: the opponent curriculum of docs/model.md §3, its hardening rounds, the snapshot tournament and
duels between policies (the ``train-opponent``, ``tournament`` and ``play`` subcommands run them: study.cli)."""

from league.policy import load_policy

__all__ = ["load_policy"]
