"""A run's frozen opponent: built from its name (scripted) or file, and its identity.

A run names its opponent by a scripted policy's name (duel2d.scripted) or by an opponent
file. Opponent files belong to the layer above (league.policy), so their loader is passed in
(:data:`OpponentLoader`): agents never imports the layers built on it. The opponent's
identity, the sha256 of its network's weights, is what ``[run] opponent_sha256`` records, so
that a run is never resumed against another opponent.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import torch

from agents.methods import TrainError
from agents.networks import Actor, weights_digest
from agents.rollout import Policy
from duel2d import OBS_DIM
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED, make_policy

OpponentLoader = Callable[[Path, int, DuelConfig], Policy]  # (opponent file, sampling seed, the run's arena) -> policy


def opponent_factory(spec: str, duel_config: DuelConfig, load_file: OpponentLoader | None = None,
                     inputs: Mapping[int, str] | None = None) -> Callable[[int], Policy]:
    """``seed -> policy`` for a scripted name (duel2d.scripted) or, with ``load_file``, an opponent file.

    A missing file, one ``load_file`` refuses, or one whose networks read inputs of a size that
    ``inputs`` does not list (input size -> what reads it; default: the duel's observation) is a
    :class:`TrainError` now, before anything is written.
    """
    if spec in SCRIPTED:
        return lambda seed: make_policy(spec, seed, duel_config)
    path = Path(spec)
    if load_file is None:
        raise TrainError(f"opponent {spec!r}: not a scripted opponent ({', '.join(SCRIPTED)})")
    if not path.exists():
        raise TrainError(f"opponent {spec!r}: no such file (scripted opponents: {', '.join(SCRIPTED)})")

    def load(seed: int) -> Policy:
        try:
            return load_file(path, seed, duel_config)
        except ValueError as err:  # the loader's refusal names the file and the reason
            raise TrainError(str(err)) from None

    inputs = inputs or {OBS_DIM: "a duel's observation, docs/model.md §1.6"}
    found = network_inputs(load(0))
    if not found <= set(inputs):
        raise TrainError(f"opponent {spec!r}: its network reads {', '.join(map(str, sorted(found)))} numbers; "
                         "this run's opponent reads " + " or ".join(f"{d} ({what})" for d, what in inputs.items()))
    return load


def network_inputs(policy: Policy) -> set[int]:
    """The input sizes of a policy's networks (an actor's, or a mixture's members'); empty for a scripted one."""
    members = getattr(policy, "members", None)
    actors = [getattr(p, "actor", None) for p in (members if isinstance(members, list) else [policy])]
    return {actor.obs_dim for actor in actors if isinstance(actor, Actor)}


def opponent_identity(make_opponent: Callable[[int], Policy]) -> str:
    """What ``[run] opponent_sha256`` records: the sha256 of the opponent network's weights (a
    population's own ``weights_sha256``), or "" for an opponent without one (a scripted policy)."""
    policy = make_opponent(0)
    identity = getattr(policy, "weights_sha256", None)
    if isinstance(identity, str):
        return identity
    actor = getattr(policy, "actor", None)
    return weights_digest(actor) if isinstance(actor, torch.nn.Module) else ""
