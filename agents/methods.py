"""The ego learners by name (SPEC §2): ppo, pbrs, rnd, vbrs, vbrs-fixed, bsrs."""

from __future__ import annotations

import torch

from agents.bsrs import BSRS
from agents.config import TrainConfig
from agents.learner import Learner
from agents.pbrs import PBRS
from agents.ppo import PPO
from agents.rnd import RND
from agents.vbrs import VBRS
from duel2d.config import TomlConfig
from duel2d.physics import DuelConfig

OBS_DIM, ACT_DIM = 28, 2  # SPEC §1.6


def make_learner(method: str, hp: TrainConfig, method_cfg: TomlConfig | None, generator: torch.Generator,
                 duel_config: DuelConfig | None = None) -> Learner:
    """A fresh learner; its networks are initialised from torch's global RNG."""
    if method == "ppo":
        return PPO(OBS_DIM, ACT_DIM, hp, generator)
    if method == "pbrs":
        return PBRS(OBS_DIM, ACT_DIM, hp, method_cfg, generator, duel_config or DuelConfig())
    if method == "rnd":
        return RND(OBS_DIM, ACT_DIM, hp, method_cfg, generator)
    if method in ("vbrs", "vbrs-fixed"):
        return VBRS(OBS_DIM, ACT_DIM, hp, method_cfg, generator, fixed=method == "vbrs-fixed")
    if method == "bsrs":
        return BSRS(OBS_DIM, ACT_DIM, hp, method_cfg, generator)
    raise ValueError(f"unknown method {method!r}")
