"""What every ego learner has: an actor, the critic that feeds it, their optimisers.

All methods share one actor update (docs/model.md §2.6, swappable, §2.5) and differ only in the
reward that the actor's critic is fitted to (docs/model.md §2). :meth:`Learner.policy_step`
is that shared end of every method's update, applied to the method's reward:

1. V(s_t), V(s_{t+1}) from the critic *before* its update (detached);
2. advantages by GAE over delta_t = reward_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t),
   truncated at each trajectory's end (agents/gae.py);
3. the critic's masked-TD fit to the same reward (agents/critic.py);
4. the actor update on those advantages (agents/actor.py).

Every method is constructed the same way, ``Method(hp, cfg, generator, duel_config)``
(its own table of configs/ego.toml as ``cfg``, None for a method without one), so that
the registry in agents/methods.py builds any of them.
"""

from __future__ import annotations

from typing import Any

import torch

from agents.actor import ACTOR_UPDATES
from agents.config import TrainConfig
from agents.critic import td_update, values
from agents.gae import explained_variance, gae
from agents.networks import Actor, Critic
from agents.optim import adam
from agents.rollout import Rollout
from duel2d import ACT_DIM, OBS_DIM
from duel2d.config import TomlConfig
from duel2d.physics import DuelConfig


class Learner:
    """Base of every method; a method implements :meth:`update` on top of :meth:`policy_step`."""

    def __init__(self, hp: TrainConfig, cfg: TomlConfig | None, generator: torch.Generator,
                 duel_config: DuelConfig):
        self.hp, self.cfg, self.generator = hp, cfg, generator
        self.actor = Actor(OBS_DIM, ACT_DIM, hp.hidden_units, hp.hidden_layers, hp.log_std_min, hp.log_std_max)
        self.critic = self.new_critic()
        self.actor_opt = adam(self.actor, hp.actor_lr)
        self.critic_opt = adam(self.critic, hp.critic_lr)
        self.actor_update = ACTOR_UPDATES[hp.actor]
        self.last: dict[str, torch.Tensor] = {}  # tensors of the last update, for tests and diagnostics

    def new_critic(self) -> Critic:
        return Critic(OBS_DIM, self.hp.hidden_units, self.hp.hidden_layers)

    def update(self, batch: Rollout) -> dict[str, float]:
        raise NotImplementedError

    def policy_step(self, batch: Rollout, reward: torch.Tensor,
                    critic_values: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict[str, float]:
        """Steps 1-4 above for ``reward`` [T, N]; ``critic_values`` are (V(s), V(s')) if already known."""
        hp, flat = self.hp, batch.flat
        v, v_next = critic_values if critic_values is not None else values(self.critic, batch)
        advantages = gae(reward, v, v_next, batch.terminated, batch.dones, hp.gamma, hp.gae_lambda)
        stats = {"critic_ev": explained_variance(v, advantages + v)}
        stats["critic_loss"] = td_update(self.critic, self.critic_opt, flat(batch.obs), flat(reward),
                                         flat(batch.next_obs), flat(batch.terminated), hp, self.generator)
        stats.update(self.actor_update(self.actor, self.actor_opt, flat(batch.obs), flat(batch.actions),
                                       flat(batch.logprobs), flat(advantages), hp, self.generator))
        self.last = {"reward": reward, "advantages": advantages, "values": v, "next_values": v_next}
        stats["reward_mean"] = float(reward.mean())
        return stats

    # --- checkpoints -------------------------------------------------------------------

    def components(self) -> dict[str, Any]:
        """Modules and optimisers by name; subclasses add theirs."""
        return {"actor": self.actor, "critic": self.critic, "actor_opt": self.actor_opt,
                "critic_opt": self.critic_opt}

    def extra_state(self) -> dict[str, Any]:
        """Method state beyond modules and optimisers (VBRS's beta schedule, RND's normalisers)."""
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"components": {k: c.state_dict() for k, c in self.components().items()},
                "extra": self.extra_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, component in self.components().items():
            component.load_state_dict(state["components"][name])
        self.load_extra_state(state["extra"])
