"""league: the opponent curriculum of docs/model.md §3, the snapshot tournament and the command line."""

from league.policy import load_policy

__all__ = ["load_policy"]
