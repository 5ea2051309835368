"""Opponent files: a frozen actor that any seat can play, safe to load from anywhere.

A file holds plain tensors and plain Python values only, written by ``torch.save`` and read
with ``torch.load(weights_only=True)``: loading never runs code from the file, and a file
with pickled code in it is refused. It describes itself:

- ``format`` = ``"duel2d-league/opponent"`` and ``version``;
- ``kind`` (``"snapshot"`` or ``"opponent"``), ``stage``, ``iteration``, ``episodes``;
- ``env_config``: the :class:`duel2d.DuelConfig` it was trained under, as a dict;
- ``network``: the actor's layout (``obs_dim``, ``act_dim``, ``hidden_units``, ``hidden_layers``,
  ``log_std_min``, ``log_std_max``) and ``state_dict``: its weights.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.networks import Actor, ActorPolicy
from agents.train import save_checkpoint
from duel2d.physics import DuelConfig

FORMAT = "duel2d-league/opponent"
VERSION = 1
KINDS = ("snapshot", "opponent")


class OpponentFileError(ValueError):
    """The file is not an opponent file, or does not fit this env."""


def _plain(value: Any) -> Any:
    """Tuples become lists so that the file holds only types ``weights_only`` loading accepts."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def save_policy(path: str | Path, actor: Actor, env_config: DuelConfig, *, kind: str, stage: int,
                iteration: int, episodes: int) -> Path:
    """Write ``actor`` as an opponent file, atomically (a crash never leaves half a file)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT, "version": VERSION, "kind": kind, "stage": stage, "iteration": iteration,
        "episodes": episodes,
        "env_config": {k: _plain(v) for k, v in env_config.to_dict().items()},
        "network": actor.layout(),
        "state_dict": {k: v.detach().clone() for k, v in actor.state_dict().items()},
    }
    save_checkpoint(path, payload)
    return path


def read_policy_file(path: str | Path) -> dict:
    """The file's contents, checked to be an opponent file; never runs code from it."""
    path = Path(path)
    if not path.is_file():
        raise OpponentFileError(f"opponent file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise OpponentFileError(f"{path}: not an opponent file (not an archive written by torch.save)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        raise OpponentFileError(f"{path}: refused: the file holds pickled objects other than tensors and plain "
                                f"values, which could run code ({str(err).splitlines()[0]})") from None
    except Exception as err:  # torch raises several types for files that are not torch files at all
        raise OpponentFileError(f"{path}: not an opponent file ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise OpponentFileError(f"{path}: not an opponent file (no format tag {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise OpponentFileError(f"{path}: opponent file version {payload.get('version')!r}; "
                                f"this code reads version {VERSION}")
    missing = [k for k in ("kind", "stage", "iteration", "env_config", "network", "state_dict") if k not in payload]
    if missing:
        raise OpponentFileError(f"{path}: opponent file lacks {', '.join(missing)}")
    return payload


def check_env_config(payload: dict, env_config: DuelConfig, path: str | Path) -> None:
    """Refuse a policy trained under another arena: its observations would mean something else."""
    try:
        trained = DuelConfig.from_dict(payload["env_config"])
    except ValueError as err:
        raise OpponentFileError(f"{path}: its env config is not valid here: {err}") from None
    if trained != env_config:
        changed = [k for k, v in trained.to_dict().items() if v != getattr(env_config, k)]
        raise OpponentFileError(f"{path}: trained under another env config (differs in {', '.join(changed)}); "
                                f"refusing to play it in this arena")


def load_policy(path: str | Path, *, deterministic: bool = False, seed: int | None = 0,
                env_config: DuelConfig | None = None) -> ActorPolicy:
    """Load an opponent file as a policy; refuse foreign files and files from another arena."""
    payload = read_policy_file(path)
    check_env_config(payload, env_config if env_config is not None else DuelConfig(), path)
    try:
        actor = Actor(**payload["network"])
        actor.load_state_dict(payload["state_dict"])
    except (TypeError, RuntimeError) as err:
        raise OpponentFileError(f"{path}: its network does not load: {err}") from None
    info = {k: payload[k] for k in ("kind", "stage", "iteration", "episodes") if k in payload}
    return ActorPolicy(actor.eval(), deterministic=deterministic, seed=seed, info=info)
