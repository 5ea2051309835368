"""league: the opponent curriculum of docs/model.md §3, the snapshot tournament, and their subcommands (train-opponent, tournament, play)."""

from league.policy import load_policy

__all__ = ["load_policy"]
