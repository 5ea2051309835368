"""Synthetic study directories for the study tests: tiny untrained actors and finished runs' files."""

from __future__ import annotations

from pathlib import Path

import torch

from agents.networks import Actor
from agents.run.rundir import EVAL_COLUMNS, save_actor


def tiny_actor(seed: int) -> Actor:
    torch.manual_seed(seed)
    return Actor(28, 2, 16, 2)


def write_run(root: Path, group: str, seed: int, opponent: str, sha: str, actor: Actor | None) -> Path:
    """A finished run: two evaluation points (episodes 0 and 50 of 50), its config and, if given, its actor."""
    run = root / group / f"seed{seed:02d}"
    run.mkdir(parents=True)
    (run / "config.toml").write_text(f'eval_every = 50\n[run]\nmethod = "{group}"\nseed = {seed}\nepisodes = 50\n'
                                     f'opponent = "{opponent}"\nopponent_sha256 = "{sha}"\n')
    rows = [",".join(EVAL_COLUMNS)] + [f"{episode},0,0.0,0.0,1.0,0.0,0.0" for episode in (0, 50)]
    (run / "eval.csv").write_text("\n".join(rows) + "\n")
    if actor is not None:
        save_actor(run / "actor.pt", actor, episodes=50)
    return run


