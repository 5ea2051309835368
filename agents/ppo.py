"""PPO, the baseline of docs/model.md §2.1: the preset reward r, one critic V, GAE.

The critic is fitted to r with the masked TD target and feeds GAE (agents/learner.py);
the actor is PPO's clipped surrogate or A2C (agents/actor.py). PPO has no constants
beyond the shared ones (``configs/ego.toml``'s top level), so it has no table.
"""

from __future__ import annotations

from agents.learner import Learner, Stats
from agents.rollout import Rollout


class PPO(Learner[None]):
    def update(self, batch: Rollout) -> Stats:
        # The reward is the preset r itself: V on r, GAE over delta_t, actor update.
        return self.policy_step(batch, batch.rewards)
