"""The ego learners' configs: shared hyperparameters, one table per method, the run itself.

``configs/ego.toml`` mirrors these dataclasses one to one: its top-level keys are
:class:`TrainConfig` (SPEC §2.6, Table 1), and its tables ``[pbrs]``, ``[rnd]``,
``[vbrs]`` and ``[bsrs]`` are the method dataclasses defined beside each method
(``agents/pbrs.py`` and so on). A file that names an unknown key or table, or a
value of the wrong type or out of range, is refused with a :class:`ConfigError`
that names it. The resolved config a run writes (``<out>/config.toml``) holds the
shared keys, a ``[run]`` table (:class:`RunSpec`) and the table of its own method.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from duel2d.config import ConfigError, TomlConfig, param, read_toml

METHODS = ("ppo", "pbrs", "rnd", "vbrs", "vbrs-fixed", "bsrs")
ACTORS = ("ppo", "a2c")


@dataclass(frozen=True)
class TrainConfig(TomlConfig):
    """Hyperparameters every method shares (SPEC §2, §2.6 and §4)."""

    gamma: float = param(0.99, "discount factor", low=0.0, high=1.0)
    gae_lambda: float = param(0.95, "GAE lambda", low=0.0, high=1.0)
    actor_lr: float = param(3e-4, "actor learning rate (Adam)", low=0.0)
    critic_lr: float = param(1e-3, "learning rate of every critic and of RND's predictor (Adam)", low=0.0)
    actor: str = param("ppo", "actor update: PPO's clipped surrogate or A2C (one epoch, no clipping)",
                       choices=ACTORS)
    clip: float = param(0.2, "PPO clip range", low=0.0, low_open=True)
    ent_coef: float = param(0.005, "entropy coefficient", low=0.0)
    epochs: int = param(10, "epochs per iteration (PPO actor and every critic; A2C's actor takes 1)", low=1)
    minibatch: int = param(1024, "minibatch size, steps", low=1)
    num_envs: int = param(16, "parallel training arenas", low=1)
    num_steps: int = param(256, "rollout length per arena and iteration, steps", low=1)
    max_grad_norm: float = param(0.5, "gradient norm clip of every network", low=0.0, low_open=True)
    hidden_layers: int = param(5, "hidden layers of the actor and of every critic", low=1)
    hidden_units: int = param(128, "units per hidden layer", low=1)
    log_std_min: float = param(-5.0, "lower clamp of the actor's log-std")
    log_std_max: float = param(0.5, "upper clamp of the actor's log-std")
    eval_every: int = param(50, "evaluate each time the finished training episodes cross a multiple of this",
                            low=1)
    eval_episodes: int = param(50, "episodes per evaluation (one per evaluation arena)", low=1)
    eval_deterministic: bool = param(False, "evaluate the ego's sampled actions (false, SPEC §4) or its mean "
                                     "action (true: the greedy policy, never the study's primary figure)")
    eval_seed: int = param(1_000_000_000, "base seed of the evaluation arenas and opponents", low=0)
    torch_threads: int = param(1, "torch.set_num_threads for a run (1: fastest and deterministic here)",
                               low=1)

    def check(self) -> None:
        if self.log_std_min > self.log_std_max:
            raise ConfigError(f"log_std_min: {self.log_std_min} must not exceed log_std_max ({self.log_std_max})")
        if self.minibatch > self.num_envs * self.num_steps:
            raise ConfigError(f"minibatch: {self.minibatch} exceeds the rollout of "
                              f"num_envs * num_steps = {self.num_envs * self.num_steps} steps")


@dataclass(frozen=True)
class RunSpec(TomlConfig):
    """What one ``train-ego`` run trains: the ``[run]`` table of ``<out>/config.toml``."""

    method: str = param("vbrs", "learner", choices=METHODS)
    opponent: str = param("stationary", "frozen opponent in seat b: a scripted name or an opponent file")
    seed: int = param(0, "training seed", low=0)
    episodes: int = param(20_000, "training episodes", low=1)
    seat: str = param("a", "the learner's seat; the opponent takes the other (the league trains B in b)",
                      choices=("a", "b"))


def method_table(method: str) -> str | None:
    """The TOML table a method reads its own constants from (``vbrs-fixed`` shares ``[vbrs]``)."""
    return {"ppo": None, "vbrs-fixed": "vbrs"}.get(method, method)


def method_config_classes() -> dict[str, type[TomlConfig]]:
    """Table name -> config dataclass of that method."""
    from agents.bsrs import BSRSConfig
    from agents.pbrs import PBRSConfig
    from agents.rnd import RNDConfig
    from agents.vbrs import VBRSConfig
    return {"pbrs": PBRSConfig, "rnd": RNDConfig, "vbrs": VBRSConfig, "bsrs": BSRSConfig}


@dataclass(frozen=True)
class EgoConfig:
    """A whole ego config file: the shared keys and every method table."""

    train: TrainConfig
    methods: dict[str, TomlConfig]

    @classmethod
    def from_dict(cls, values: dict[str, Any], origin: str = "config") -> "EgoConfig":
        classes = method_config_classes()
        shared = {k: v for k, v in values.items() if not isinstance(v, dict)}
        # A run's resolved config.toml also holds [run]; as --config it is ignored (the CLI says what to run).
        tables = {k: v for k, v in values.items() if isinstance(v, dict) and k != "run"}
        unknown = sorted(set(tables) - set(classes))
        if unknown:
            raise ConfigError(f"{origin}: unknown table(s) {', '.join('[' + t + ']' for t in unknown)}; "
                              f"known tables: {', '.join('[' + t + ']' for t in classes)}")
        try:
            train = TrainConfig.from_dict(shared)
        except ConfigError as err:
            raise ConfigError(f"{origin}: {err}") from None
        methods = {}
        for name, klass in classes.items():
            try:
                methods[name] = klass.from_dict(tables.get(name, {}))
            except ConfigError as err:
                raise ConfigError(f"{origin}: [{name}] {err}") from None
        return cls(train, methods)

    @classmethod
    def from_toml(cls, path: str | Path | None) -> "EgoConfig":
        """Read ``path`` (every key optional); ``None`` gives the defaults (those of configs/ego.toml)."""
        if path is None:
            return cls.from_dict({}, "defaults")
        values = read_toml(Path(path))
        return cls.from_dict(values, str(path))

    def method_config(self, method: str) -> TomlConfig | None:
        table = method_table(method)
        return None if table is None else self.methods[table]


def resolved_toml(run: RunSpec, train: TrainConfig, method_cfg: TomlConfig | None) -> str:
    """The text of ``<out>/config.toml``: shared keys, then ``[run]``, then the method's table."""
    parts = ["# Resolved config of one train-ego run (agents/config.py).", train.to_toml(), "[run]", run.to_toml()]
    if method_cfg is not None:
        parts += [f"[{method_table(run.method)}]", method_cfg.to_toml()]
    return "\n".join(parts)


def read_resolved(path: Path) -> dict[str, Any]:
    """``<out>/config.toml`` as plain TOML values, for comparing a resumed run with its request."""
    return read_toml(path)


def differing_keys(stored: dict[str, Any], requested: dict[str, Any], prefix: str = "") -> list[str]:
    """Keys (``table.key``) whose values differ between two parsed TOML documents."""
    keys = []
    for key in sorted(set(stored) | set(requested)):
        a, b = stored.get(key), requested.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += differing_keys(a, b, f"{prefix}{key}.")
        elif a != b:
            keys.append(f"{prefix}{key} (stored {a!r}, requested {b!r})")
    return keys
