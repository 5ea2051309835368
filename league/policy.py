"""Opponent files: a frozen actor that any seat can play, safe to load from anywhere.

A file holds plain tensors and plain Python values only, written by ``torch.save`` and read
with ``torch.load(weights_only=True)``: loading never runs code from the file, and a file
with pickled code in it is refused. It describes itself:

- ``format`` = ``"duel2d-league/opponent"`` and ``version``;
- ``kind`` (``"snapshot"``, ``"opponent"`` or ``"mixture"``), ``stage``, ``iteration``, ``episodes``;
- ``env_config``: the :class:`duel2d.DuelConfig` it was trained under, as a dict;
- ``network``: the actor's layout (``obs_dim``, ``act_dim``, ``hidden_units``, ``hidden_layers``,
  ``log_std_min``, ``log_std_max``) and ``state_dict``: its weights;
- or, for a ``"mixture"`` (a population played as one opponent, :class:`MixturePolicy`),
  ``members``: a list of ``{"name", "network", "state_dict"}``, and ``weights``: their probabilities.

The archive's checksums are checked before anything is read (agents/run/storage.py), so a
damaged file is refused with its name, what is wrong and what to do. :func:`load_policy`
also takes a ``train-ego`` run directory and plays its trained actor
(:meth:`agents.run.rundir.RunDir.read_actor`: its ``actor.pt``, else its checkpoint's, with the same
weights-only loading), refused, as a file is, in an arena other than the one it trained in.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from agents.networks import Actor, ActorPolicy, weights_digest
from agents.opponents import network_inputs, opponent_identity
from agents.run.rundir import ACTOR_FILE, CHECKPOINT_FILE, RunDir
from agents.run.storage import DamagedFileError, RunDirError, load_archive, save_archive
from duel2d import ACT_DIM, OBS_DIM
from duel2d.physics import DuelConfig

FORMAT = "duel2d-league/opponent"
VERSION = 1
KINDS = ("snapshot", "opponent", "mixture")
# torch.save writes a zip archive, which begins with a zip entry's signature.
TORCH_FILE_SIGNATURE = b"PK\x03\x04"
# The final B of a league directory (league/curriculum.py); a run directory has none.
LEAGUE_OPPONENT_FILE = "opponent.pt"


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
    if kind not in KINDS or kind == "mixture":
        raise ValueError(f"kind must be one of {KINDS[:2]}, got {kind!r} (a mixture: save_mixture)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT, "version": VERSION, "kind": kind, "stage": stage, "iteration": iteration,
        "episodes": episodes,
        "env_config": {k: _plain(v) for k, v in env_config.to_dict().items()},
        "network": actor.layout(),
        "state_dict": {k: v.detach().clone() for k, v in actor.state_dict().items()},
    }
    save_archive(path, payload)
    return path


class MixturePolicy:
    """A population played as one opponent (PSRO's meta-strategy): each episode of each arena is
    played by one member, drawn with probability ``weights[i]`` when the episode starts.

    A best response to one frozen network can farm it; against a mixture whose members counter each
    other's best responses, it must beat all of them with one policy. The draws and each member's
    sampling use generators seeded from ``seed``, so a run replays exactly.
    """

    def __init__(self, actors: list[Actor], weights: list[float], *, deterministic: bool = False,
                 seed: int | None = 0, info: dict | None = None):
        self.weights = np.asarray(weights, dtype=float)
        self.rng = np.random.default_rng(seed)
        seeds = self.rng.integers(2**31, size=len(actors))
        self.members = [ActorPolicy(actor, deterministic=deterministic, seed=int(s)) for actor, s in zip(actors, seeds)]
        self.member: np.ndarray | None = None  # each arena's member in its current episode
        self.info = info or {}

    @property
    def weights_sha256(self) -> str:
        """The opponent's identity (agents.opponents.opponent_identity): its members' weights and probabilities."""
        digest = hashlib.sha256()
        for member, weight in zip(self.members, self.weights):
            digest.update(f"{weights_digest(member.actor)}:{float(weight)!r};".encode())
        return digest.hexdigest()

    def reset(self, done: np.ndarray) -> None:
        done = np.asarray(done, dtype=bool)
        if self.member is None or len(self.member) != len(done):
            self.member, done = np.zeros(len(done), dtype=np.intp), np.ones(len(done), dtype=bool)
        self.member[done] = self.rng.choice(len(self.members), size=int(done.sum()), p=self.weights)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.member is None or len(self.member) != len(obs):
            self.reset(np.ones(len(obs), dtype=bool))
        assert self.member is not None
        actions = np.empty((len(obs), ACT_DIM), dtype=np.float32)
        for i, member in enumerate(self.members):
            rows = self.member == i
            if rows.any():
                actions[rows] = member(obs[rows])
        return actions


def mixture_problem(members: int, weights: list[float]) -> str | None:
    """What makes ``members`` networks with ``weights`` no mixture, if anything."""
    if members < 2 or len(weights) != members:
        return f"a mixture needs two or more members and one weight each; got {members} and {len(weights)}"
    if min(weights) < 0 or not np.isclose(sum(weights), 1.0):
        return f"mixture weights must be probabilities summing to 1, got {weights}"
    return None


def save_mixture(path: str | Path, members: list[tuple[str, Actor]], weights: list[float],
                 env_config: DuelConfig, *, stage: int, episodes: int) -> Path:
    """Write the population ``members`` (name, actor) with probabilities ``weights`` as one opponent file;
    OpponentFileError where they make no mixture."""
    weights = [float(w) for w in weights]
    problem = mixture_problem(len(members), weights)
    if problem:
        raise OpponentFileError(problem)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT, "version": VERSION, "kind": "mixture", "stage": stage, "iteration": 0,
        "episodes": episodes, "env_config": {k: _plain(v) for k, v in env_config.to_dict().items()},
        "members": [{"name": name, "network": actor.layout(),
                     "state_dict": {k: v.detach().clone() for k, v in actor.state_dict().items()}}
                    for name, actor in members],
        "weights": weights,
    }
    save_archive(path, payload)
    return path


def _is_torch_file(path: Path) -> bool:
    """Whether the file begins as a ``torch.save`` archive does; a truncated or emptied one still does
    (its beginning, or nothing, is all that is left), and is then damaged rather than foreign."""
    with path.open("rb") as file:
        beginning = file.read(len(TORCH_FILE_SIGNATURE))
    return TORCH_FILE_SIGNATURE.startswith(beginning)


def read_policy_file(path: str | Path) -> dict:
    """The file's contents, checked to be an opponent file; never runs code from it."""
    path = Path(path)
    if not path.is_file():
        raise OpponentFileError(f"opponent file not found: {path}")
    if path.name in (CHECKPOINT_FILE, ACTOR_FILE) and RunDir(path.parent).config_path.is_file():
        raise OpponentFileError(f"{path} is a file of the train-ego run {path.parent}: pass the run directory "
                                f"itself, {path.parent}")
    remedy = "not an opponent file: use one that train-opponent wrote"
    if not _is_torch_file(path):
        raise OpponentFileError(f"{path} is not a torch file (torch.save did not write it), so {remedy}")
    try:
        payload = load_archive(path, remedy)  # weights only: never runs code from the file
    except DamagedFileError as err:
        raise OpponentFileError(str(err)) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise OpponentFileError(f"{path}: not an opponent file (no format tag {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise OpponentFileError(f"{path}: opponent file version {payload.get('version')!r}; "
                                f"this code reads version {VERSION}")
    network = ("members", "weights") if payload.get("kind") == "mixture" else ("network", "state_dict")
    missing = [k for k in ("kind", "stage", "iteration", "env_config", *network) if k not in payload]
    if missing:
        raise OpponentFileError(f"{path}: opponent file lacks {', '.join(missing)}")
    return payload


# The preset reward's weights change nothing a frozen policy sees or does: a policy trained
# under one set stays valid under another (the misalignment ablation scales them).
REWARD_KEYS = ("win_reward", "d_safe", "sigma", "k_ang", "k_dist")


def check_arena(trained: DuelConfig, env_config: DuelConfig, path: str | Path) -> None:
    """Refuse a policy trained in another arena: its observations would mean something else."""
    changed = [k for k, v in trained.to_dict().items() if v != getattr(env_config, k) and k not in REWARD_KEYS]
    if changed:
        raise OpponentFileError(f"{path}: trained under another env config (differs in {', '.join(changed)}); "
                                f"refusing to play it in this arena")


def file_arena(payload: dict, path: str | Path) -> DuelConfig:
    """The arena an opponent file's policy was trained in."""
    try:
        return DuelConfig.from_dict(payload["env_config"])
    except ValueError as err:
        raise OpponentFileError(f"{path}: its env config is not valid here: {err}") from None


def run_policy(run: str | Path, *, deterministic: bool, seed: int | None, env_config: DuelConfig) -> ActorPolicy:
    """A train-ego run directory's trained actor as a policy, refused outside the run's own arena."""
    try:
        trained = RunDir(run).read_actor()
    except RunDirError as err:
        if (Path(run) / LEAGUE_OPPONENT_FILE).is_file():
            raise OpponentFileError(f"{run}: a league directory, not a train-ego run directory: pass its opponent "
                                    f"file, {Path(run) / LEAGUE_OPPONENT_FILE}") from None
        raise OpponentFileError(str(err)) from None
    check_arena(trained.arena, env_config, run)
    info = {"kind": "run", "stage": 0, "iteration": 0, "episodes": trained.episodes}
    return ActorPolicy(trained.actor, deterministic=deterministic, seed=seed, info=info)


def record_actor(path: str | Path, record: dict) -> Actor:
    """The actor of an opponent file's (or a mixture member's) ``network`` and ``state_dict``, in eval mode;
    refused with ``path``."""
    try:
        actor = Actor(**record["network"])
        actor.load_state_dict(record["state_dict"])
    except (TypeError, RuntimeError, KeyError) as err:
        raise OpponentFileError(f"{path}: its network does not load: {err}") from None
    return actor.eval()


def load_policy(path: str | Path, *, env_config: DuelConfig, deterministic: bool = False,
                seed: int | None = 0) -> ActorPolicy:
    """Load an opponent file, or a train-ego run directory's actor, as a policy; refuse foreign
    files, files from another arena and mixtures (:func:`load_opponent_policy` plays those)."""
    policy = load_opponent_policy(path, deterministic=deterministic, seed=seed, env_config=env_config)
    if isinstance(policy, MixturePolicy):
        names = ", ".join(policy.info["members"])
        raise OpponentFileError(f"{path}: a mixture of {len(policy.members)} networks ({names}), not one network; "
                                f"play it as an opponent (train-ego, sweep), or pass its members' files")
    return policy


def load_opponent_policy(path: str | Path, *, env_config: DuelConfig, deterministic: bool = False,
                         seed: int | None = 0, duel: bool = True) -> ActorPolicy | MixturePolicy:
    """An opponent file (one network or a mixture), or a train-ego run directory's actor, as a policy; with
    ``duel``, refused unless its networks read a duel's observation (a team run's actor reads more)."""
    policy = _load_opponent_policy(path, deterministic, seed, env_config)
    inputs = network_inputs(policy)
    if duel and inputs != {OBS_DIM}:
        raise OpponentFileError(f"{path}: its network reads {', '.join(map(str, sorted(inputs)))} numbers, not a "
                                f"duel's observation ({OBS_DIM}): a team run's actor plays in the team duels "
                                f"(train-ego --env teams)")
    return policy


def _load_opponent_policy(path: str | Path, deterministic: bool, seed: int | None,
                          env_config: DuelConfig) -> ActorPolicy | MixturePolicy:
    if Path(path).is_dir():
        return run_policy(path, deterministic=deterministic, seed=seed, env_config=env_config)
    payload = read_policy_file(path)
    check_arena(file_arena(payload, path), env_config, path)
    info = {k: payload[k] for k in ("kind", "stage", "iteration", "episodes") if k in payload}
    if payload["kind"] == "mixture":
        members = payload["members"]
        weights = [float(w) for w in payload["weights"]]
        problem = mixture_problem(len(members), weights)
        if problem:
            raise OpponentFileError(f"{path}: {problem}")
        info["members"] = [str(m.get("name", i)) for i, m in enumerate(members)]
        return MixturePolicy([record_actor(path, m) for m in members], weights, deterministic=deterministic, seed=seed,
                             info=info)
    return ActorPolicy(record_actor(path, payload), deterministic=deterministic, seed=seed, info=info)


def opponent_sha256(path: str | Path) -> str:
    """The identity that a run trained against the opponent file (or train-ego run directory) ``path``
    records as ``[run] opponent_sha256`` (agents.opponents.opponent_identity), read in the arena it was
    trained in; OpponentFileError for what is no opponent."""
    if Path(path).is_dir():
        try:
            arena = RunDir(path).read_actor().arena
        except RunDirError as err:
            raise OpponentFileError(str(err)) from None
    else:
        arena = file_arena(read_policy_file(path), path)
    policy = load_opponent_policy(path, env_config=arena)
    return opponent_identity(lambda seed: policy)


def load_opponent(path: Path, seed: int, arena: DuelConfig) -> ActorPolicy | MixturePolicy:
    """The opponent loader the trainer takes (agents.opponents.OpponentLoader): sampling with ``seed``, refused
    outside ``arena``, the run's; the trainer checks what its networks read itself (a team's opponent may be a
    team run's actor)."""
    return load_opponent_policy(path, seed=seed, env_config=arena, duel=False)
